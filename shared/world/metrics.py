"""Exploration metrics following Active Neural SLAM's protocol.

coverage ratio = |explored ∩ explorable| / |explorable| (explorable = free space reachable from the start);
covered m² = |explored ∩ explorable| * cell area. Both are recorded every ``interval`` steps over the
``horizon`` (T = 1000, points at 0, 25, ..., T). AUC is the trapezoid area under the ratio curve over
[0, T], normalised by T, so it lies in [0, 1]; an episode that ends early holds its last value.

    tracker = CoverageTracker(explorable_m2=80.0)
    tracker.update(steps, coverage, covered_m2)         # after the reset (steps=0) and after every step
    tracker.summary(collisions, path_length)
"""

from __future__ import annotations

import numpy as np


class CoverageTracker:
    def __init__(self, explorable_m2: float, interval: int = 25, horizon: int = 1000):
        self.explorable_m2 = explorable_m2
        self.interval = interval
        self.horizon = horizon
        self.steps: list[int] = []
        self.ratio: list[float] = []
        self.m2: list[float] = []
        self.steps_to_90: int | None = None
        self.last = (0, 0.0, 0.0)

    def update(self, step: int, coverage: float, covered_m2: float) -> None:
        self.last = (step, coverage, covered_m2)
        if self.steps_to_90 is None and coverage >= 0.9:
            self.steps_to_90 = step
        if step % self.interval == 0 and step <= self.horizon:
            self.steps.append(step)
            self.ratio.append(coverage)
            self.m2.append(covered_m2)

    def curve(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(steps, ratio, m2) at every interval up to the horizon, holding the last value after the end."""
        grid = np.arange(0, self.horizon + 1, self.interval)
        steps, ratio, m2 = list(self.steps), list(self.ratio), list(self.m2)
        _, cov, area = self.last
        for s in grid[len(steps):]:
            steps.append(int(s))
            ratio.append(cov)
            m2.append(area)
        return np.asarray(steps), np.asarray(ratio), np.asarray(m2)

    def summary(self, collisions: int = 0, path_length: float = 0.0) -> dict:
        steps, ratio, m2 = self.curve()
        auc = float(np.trapezoid(ratio, steps) / max(steps[-1], 1))
        return {
            "steps": steps.tolist(),
            "coverage_curve": ratio.tolist(),
            "covered_m2_curve": m2.tolist(),
            "final_coverage": float(self.last[1]),
            "final_covered_m2": float(self.last[2]),
            "explorable_m2": float(self.explorable_m2),
            "auc": auc,
            "steps_to_90": self.steps_to_90,
            "episode_steps": int(self.last[0]),
            "collisions": int(collisions),
            "path_length": float(path_length),
        }
