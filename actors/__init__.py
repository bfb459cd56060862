"""Rollout workers: environments in goal mode, batched search over them, segments to the replay."""
