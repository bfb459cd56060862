"""The edge: the Ray builder, the CLI, containers and cluster files."""
