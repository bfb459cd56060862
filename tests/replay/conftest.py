"""Fixtures of the replay tests: the real redis-server from tests/support."""

from tests.support.redis_server import redis_server  # noqa: F401
