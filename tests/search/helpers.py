"""Shared fixtures for the search tests: the reference file and small models."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.search.toy_model import ToyModel

CASES_FILE = Path(__file__).resolve().parents[2] / ".." / "shared" / "mcts" / "mctx_cases.npz"


def random_root(model: ToyModel, batch: int, seed: int = 1):
    emb = np.random.default_rng(seed).standard_normal((batch, model.W_emb.shape[0])).astype(np.float32)
    return model.root(emb)


class Bandit:
    """One-step bandit: action a pays ``means[a]``, then the episode ends (discount 0, value 0)."""

    def __init__(self, means: np.ndarray):
        self.means = np.asarray(means, np.float32)
        self.calls = 0

    def __call__(self, embedding: np.ndarray, action: np.ndarray):
        self.calls += 1
        B, A = len(action), len(self.means)
        zeros = np.zeros(B, np.float32)
        return self.means[action], zeros, np.zeros((B, A), np.float32), zeros, embedding
