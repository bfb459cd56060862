"""Reusable test helpers (import from tests.support)."""
