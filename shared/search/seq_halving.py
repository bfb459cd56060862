"""Sequential Halving's schedule of considered visit counts (Karnin et al. 2013, as used by mctx).

At simulation ``s`` the root may only visit children whose visit count equals ``table[m, s]``, where
``m`` is the number of considered actions of that row.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np


def considered_visits(num_considered: int, num_simulations: int) -> list[int]:
    """The visit count a child must have to be eligible at each simulation, for ``num_considered`` arms.

    Phases halve the arms (never below 2); each phase gives every remaining arm
    ``max(1, floor(S / (ceil(log2 m) * arms)))`` extra visits, in arm order.
    """
    if num_considered <= 1:
        return list(range(num_simulations))
    rounds = int(math.ceil(math.log2(num_considered)))
    out: list[int] = []
    visits = [0] * num_considered
    arms = num_considered
    while len(out) < num_simulations:
        extra = max(1, int(num_simulations / (rounds * arms)))
        for _ in range(extra):
            out.extend(visits[:arms])
            for i in range(arms):
                visits[i] += 1
        arms = max(2, arms // 2)
    return out[:num_simulations]


@lru_cache(maxsize=64)
def considered_visits_table(max_num_considered: int, num_simulations: int) -> np.ndarray:
    """``[max_num_considered + 1, num_simulations]`` float32: row ``m`` is :func:`considered_visits` (m, S).

    Cached (building it is a Python loop); the returned array is read-only.
    """
    table = np.zeros((max_num_considered + 1, max(num_simulations, 1)), np.float32)
    for m in range(max_num_considered + 1):
        table[m, :num_simulations] = considered_visits(m, num_simulations)
    table.flags.writeable = False
    return table


__all__ = ["considered_visits", "considered_visits_table"]
