"""The tiny deterministic model of the mctx reference cases (``../shared/mcts/README.md``).

    next_emb     = tanh(emb @ W_emb + A_emb[action])
    prior_logits = next_emb @ W_logits
    value        = tanh(next_emb @ w_value)
    reward       = tanh(next_emb @ w_reward)
    discount     = 0.997

Used by the checker, the benchmark and the tests; float32 throughout.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from shared.search.types import RootFnOutput

F32 = np.float32
WEIGHT_KEYS = ("W_emb", "A_emb", "W_logits", "w_value", "w_reward")


@dataclass(frozen=True)
class ToyModel:
    W_emb: np.ndarray  # [D, D]
    A_emb: np.ndarray  # [A, D]
    W_logits: np.ndarray  # [D, A]
    w_value: np.ndarray  # [D]
    w_reward: np.ndarray  # [D]
    discount: float = 0.997

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> ToyModel:
        missing = [k for k in WEIGHT_KEYS if k not in arrays]
        if missing:
            raise KeyError(f"toy model arrays lack {', '.join(missing)}")
        return cls(**{k: np.asarray(arrays[k], F32) for k in WEIGHT_KEYS})

    @classmethod
    def random(cls, num_actions: int, dim: int = 16, seed: int = 0) -> ToyModel:
        rng = np.random.default_rng(seed)
        s = 1.0 / np.sqrt(dim)
        return cls(
            W_emb=(rng.standard_normal((dim, dim)) * s).astype(F32),
            A_emb=(rng.standard_normal((num_actions, dim)) * 0.5).astype(F32),
            W_logits=(rng.standard_normal((dim, num_actions)) * s).astype(F32),
            w_value=(rng.standard_normal(dim) * s).astype(F32),
            w_reward=(rng.standard_normal(dim) * s).astype(F32),
        )

    @property
    def num_actions(self) -> int:
        return self.A_emb.shape[0]

    def root(self, embedding: np.ndarray) -> RootFnOutput:
        emb = np.asarray(embedding, F32)
        return RootFnOutput(
            prior_logits=emb @ self.W_logits, value=np.tanh(emb @ self.w_value), embedding=emb
        )

    def __call__(self, embedding: np.ndarray, action: np.ndarray):
        nxt = np.tanh(embedding @ self.W_emb + self.A_emb[action])
        reward = np.tanh(nxt @ self.w_reward)
        discount = np.full(len(action), self.discount, F32)
        return reward, discount, nxt @ self.W_logits, np.tanh(nxt @ self.w_value), nxt


__all__ = ["ToyModel"]
