"""ReplayClient's prioritized sampling of whole (or cropped) segments, merged over all shards.

:class:`ClientSampling` is a mixin of :class:`replay.client.ReplayClient` (which holds the state). A request
is split across shards in proportion to their total mass (sum of p^alpha), so the merged batch follows
P(i) = p_i^alpha / sum over all shards; ``importance_weights`` turns that global P(i) and the global item
count N into IS weights. Windows cut by the shards are replay/client_windows.py.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from .batch import SampleBatch, ShardSample, segment_ids, split_keys
from .config import ReplayConfig
from .shard_set import Call, ShardSet, split_counts
from .windows import concat_windows, split_windows

T = TypeVar("T")


def importance_weights(probabilities: np.ndarray, count: int, beta: float) -> np.ndarray:
    """(N P(i))^-beta divided by the batch maximum (so the least likely item gets weight 1)."""
    w = np.power(np.maximum(count * probabilities, 1e-300), -beta)
    return (w / w.max()).astype(np.float32)


class ClientSampling:
    """``sample`` and ``sample_and_build``, and the shard totals every split starts from."""

    shards: ShardSet
    cfg: ReplayConfig
    num_shards: int
    _masses: np.ndarray  # [S] sum of p^alpha per shard, as last reported
    _counts: np.ndarray  # [S] sampleable items per shard, as last reported
    _fresh: bool  # the totals were asked for at least once

    def _refresh(self) -> None:
        totals = self.shards.call([(j, "totals", (), {}) for j in range(self.num_shards)])
        self._masses = np.array([t[0] for t in totals], np.float64)
        self._counts = np.array([t[1] for t in totals], np.int64)
        self._fresh = True

    def sample(
        self,
        batch_size: int,
        timeout: float | None = -1.0,
        crop: int | None = None,
        learner_step: int | None = None,
    ) -> SampleBatch:
        """Draws ``batch_size`` items over all shards and decodes each distinct segment once.

        ``crop = K + n + 1`` asks the shards for window crops instead of whole segments (replay/windows.py):
        the batch then holds one small segment per item with its window starting at step 0.
        ``learner_step`` sets the IS exponent (``cfg.beta_at``; None: ``cfg.beta``).
        """
        if not self._fresh:
            self._refresh()
        counts = split_counts(batch_size, self._masses)
        kwargs: dict[str, Any] = {"timeout": timeout} if crop is None else {"timeout": timeout, "crop": crop}
        calls: list[Call] = [
            (j, "sample", (int(n),), kwargs) if n > 0 else (j, "totals", (), {}) for j, n in enumerate(counts)
        ]
        results = self.shards.call(calls)
        parts: list[tuple[int, ShardSample]] = []
        count = 0
        for j, res in enumerate(results):
            if isinstance(res, ShardSample):
                self._masses[j] = res.total
                count += res.count
                parts.append((j, res))
            else:
                self._masses[j], c = res
                count += c
        return self._merge(parts, batch_size, count, crop, self.cfg.beta_at(learner_step))

    def _merge(
        self, parts: list[tuple[int, ShardSample]], batch_size: int, count: int, crop: int | None, beta: float
    ) -> SampleBatch:
        segments: list[dict[str, Any]] = []
        seg_keys, index, steps, keys, probs = [], [], [], [], []
        if crop is not None:
            segments = split_windows(concat_windows([s.windows for _, s in parts]))
        for _, s in parts:
            n = s.keys.shape[0]
            index.append(s.segment_index + len(segments))
            segments.extend(s.segments)
            if s.segments:
                first = np.zeros(len(s.segments), np.int64)
                first[s.segment_index] = split_keys(s.keys)[1]
                seg_keys.append(segment_ids(s.shard_id, first))
            steps.append(s.steps)
            keys.append(s.keys)
            # P(i) = share of the batch sent to this shard * probability within the shard.
            probs.append((n / batch_size) * s.masses / s.total)
        probabilities = np.concatenate(probs)
        all_keys = np.concatenate(keys)
        if crop is not None:  # one crop per item, each starting at its window
            return SampleBatch(
                segments=segments,
                segment_index=np.arange(len(all_keys), dtype=np.int64),
                steps=np.zeros(len(all_keys), np.int64),
                keys=all_keys,
                weights=importance_weights(probabilities, count, beta),
                probabilities=probabilities,
                segment_keys=all_keys >> 8,
                crop=crop,
            )
        return SampleBatch(
            segments=segments,
            segment_index=np.concatenate(index),
            steps=np.concatenate(steps),
            keys=all_keys,
            weights=importance_weights(probabilities, count, beta),
            probabilities=probabilities,
            segment_keys=np.concatenate(seg_keys) if seg_keys else np.zeros(0, np.int64),
        )

    def sample_and_build(
        self, batch_size: int, build: Callable[..., T], *args: Any, crop: int | None = None, **kwargs: Any
    ) -> tuple[T, SampleBatch]:
        """Samples and calls ``build(batch.item_segments(), batch.steps, *args, **kwargs)`` here.

        ``build`` is e.g. ``learner.targets.make_windows``; the SampleBatch comes back for its keys and
        weights. This builds windows in the caller; :meth:`sample_windows` has the shards do it.
        """
        batch = self.sample(batch_size, crop=crop)
        return build(batch.item_segments(), batch.steps, *args, **kwargs), batch
