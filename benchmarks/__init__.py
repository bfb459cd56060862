"""Benchmarks of the hot paths; each module prints one JSON object (``python -m benchmarks.<name>``)."""
