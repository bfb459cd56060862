"""The replay service: storage (memory or Redis), prioritized sampling, rate limiting, shards, client."""
