"""Tests of the scale-out files: Ray connection, metrics, containers, clusters, monitoring."""
