"""Adapters from the real networks and search to the agent's small interfaces (actors/agent.py).

model = TorchPolicyModel(model_cfg, discount=0.99)      # CPU copy of the networks
model.set_weights(numpy_state_dict)                      # from the learner, by version
search = ConfiguredSearch(search_cfg)                    # shared/search's run_search, eval-aware
agent = SearchAgent(model, search, model_cfg.num_actions, rng)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from .agent import RootOutput, SearchResult


def weights_to_torch(weights: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {
        k: torch.from_numpy(np.array(v, copy=True)) if isinstance(v, np.ndarray) else v
        for k, v in weights.items()
    }


class TorchPolicyModel:
    """The networks in inference mode on one device (CPU for rollout workers)."""

    def __init__(self, model_cfg: Any, discount: float, device: str = "cpu") -> None:
        from shared.networks.model import build_model
        from shared.networks.search_adapter import make_recurrent_fn

        self.cfg = model_cfg
        self.device = torch.device(device)
        self.net = build_model(model_cfg).to(self.device).eval()
        self.spec = self.net.spec
        self._recurrent = make_recurrent_fn(self.net, discount)

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        state = weights_to_torch(weights)
        missing, unexpected = self.net.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(
                f"weights do not fit the model: missing {missing[:3]}, unexpected {unexpected[:3]}"
            )

    def initial(self, obs: list[dict[str, np.ndarray]]) -> RootOutput:
        from shared.networks.observation import collate
        from shared.networks.search_adapter import root_inference

        from .slam_carry import root_carry

        root = root_inference(self.net, collate(obs, self.spec, self.device))
        return RootOutput(root.value, root.prior_logits, root.embedding, root.map_prob, root_carry(root))

    def recurrent_fn(self) -> Callable:
        return self._recurrent


class ConfiguredSearch:
    """``run_search`` with the run's SearchConfig; greedy calls drop the exploration noise and take the
    most visited action (MuZero, temperature 0) or the noiseless Gumbel winner."""

    def __init__(self, cfg: Any, steps_per_version: int = 1) -> None:
        self.base_cfg, self.steps_per_version = cfg, steps_per_version
        self.policy = cfg.policy
        self._use(cfg)

    def _use(self, cfg: Any) -> None:
        self.cfg = cfg
        noise_off = {}
        for name in ("dirichlet_fraction", "gumbel_scale"):
            if hasattr(cfg, name):
                noise_off[name] = 0.0
        self.greedy_cfg = dataclasses.replace(cfg, **noise_off)

    def at_version(self, version: int) -> None:
        """Follows ``search.simulations_schedule`` for weights of ``version`` (learner step version * W)."""
        at = getattr(self.base_cfg, "simulations_at", None)
        sims = at(version * self.steps_per_version) if at is not None else self.base_cfg.num_simulations
        if sims != self.cfg.num_simulations:
            self._use(dataclasses.replace(self.base_cfg, num_simulations=sims))

    def __call__(
        self,
        root: RootOutput,
        recurrent_fn: Callable,
        invalid_actions: np.ndarray,
        rng: np.random.Generator,
        greedy: bool,
        temperature: float = 1.0,
    ) -> SearchResult:
        from shared.search import RootFnOutput, run_search

        cfg = self.greedy_cfg if greedy else self.cfg
        out = run_search(
            cfg,
            RootFnOutput(root.prior_logits, root.value, root.embedding),
            recurrent_fn,
            invalid_actions,
            rng,
            temperature=0.0 if greedy else temperature,
        )
        return SearchResult(
            np.asarray(out.action),
            np.asarray(out.action_weights, np.float32),
            np.asarray(out.summary.visit_counts),
            np.asarray(out.summary.value, np.float32),
        )
