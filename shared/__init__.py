"""Code shared by every component: config, world, search, networks, segment codec and types."""
