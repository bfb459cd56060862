"""Search settings as a frozen config, and the dispatcher the actors call.

cfg = from_dict(SearchConfig, {"policy": "gumbel", "num_simulations": 30})
out = run_search(cfg, root, recurrent_fn, invalid_actions, rng)     # -> PolicyOutput
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from shared.config import ConfigError, field_doc
from shared.search.policies import gumbel_muzero_policy, muzero_policy
from shared.search.qtransforms import QTransform, make_qtransform
from shared.search.types import PolicyOutput, RecurrentFn, RootFnOutput


@dataclass(frozen=True)
class SearchConfig:
    policy: Literal["muzero", "gumbel"] = field_doc("muzero", "Search policy: MuZero pUCT or Gumbel MuZero.")
    num_simulations: int = field_doc(30, "Simulations (batched model calls) per search.")
    max_depth: int | None = field_doc(None, "Maximum tree depth in edges; null = num_simulations.")
    dirichlet_fraction: float = field_doc(0.25, "MuZero: weight of Dirichlet noise in the root prior.")
    dirichlet_alpha: float = field_doc(0.3, "MuZero: Dirichlet concentration.")
    pb_c_init: float = field_doc(1.25, "MuZero pUCT constant c1.")
    pb_c_base: float = field_doc(19652.0, "MuZero pUCT constant c2.")
    qtransform: Literal["auto", "parent_and_siblings", "min_max", "mix_value"] = field_doc(
        "auto", "Q normalisation; auto = parent_and_siblings for muzero, mix_value for gumbel."
    )
    qtransform_min_value: float = field_doc(-1.0, "min_max: lower bound of Q.")
    qtransform_max_value: float = field_doc(1.0, "min_max: upper bound of Q.")
    value_scale: float = field_doc(0.1, "mix_value: scale of completed Q.")
    maxvisit_init: float = field_doc(50.0, "mix_value: offset added to the max visit count.")
    max_num_considered_actions: int = field_doc(16, "Gumbel: root candidates for sequential halving.")
    gumbel_scale: float = field_doc(1.0, "Gumbel: scale of the root Gumbel noise (0 = deterministic).")
    temperature: float = field_doc(1.0, "MuZero: action sampling temperature over visit counts (0 = argmax).")
    temperature_schedule: tuple[tuple[int, float], ...] = field_doc(
        (), "Optional [[from_step, temperature], ...] by learner step, ascending; overrides temperature."
    )
    leaf_value_weight: float = field_doc(
        1.0,
        "Weight w of a new node's own value v(s'); the rest, 1 - w, is its parent's (shrunk) value. "
        "1 = mctx; 0 = the children of a node are ranked by reward alone (for a value head that is noisy "
        "across actions). The root's search value, a value target where the targets come from the search, "
        "is then built from the shrunk values too.",
    )
    simulations_schedule: tuple[tuple[int, int], ...] = field_doc(
        (),
        "Optional [[from_step, simulations], ...] by learner step, ascending: the rollout workers' simulations "
        "(fewer while the model is weak); evaluation keeps num_simulations.",
    )

    def __post_init__(self) -> None:
        if self.num_simulations < 1:
            raise ConfigError(f"num_simulations: must be >= 1, got {self.num_simulations}")
        if self.max_depth is not None and self.max_depth < 1:
            raise ConfigError(f"max_depth: must be >= 1 or null, got {self.max_depth}")
        if not 0.0 <= self.dirichlet_fraction <= 1.0:
            raise ConfigError(f"dirichlet_fraction: must be in [0, 1], got {self.dirichlet_fraction}")
        if self.dirichlet_alpha <= 0:
            raise ConfigError(f"dirichlet_alpha: must be > 0, got {self.dirichlet_alpha}")
        if self.pb_c_init < 0:
            raise ConfigError(f"pb_c_init: must be >= 0, got {self.pb_c_init}")
        if self.pb_c_base <= 0:
            raise ConfigError(f"pb_c_base: must be > 0, got {self.pb_c_base}")
        if not self.qtransform_max_value > self.qtransform_min_value:
            raise ConfigError(
                f"qtransform_max_value: {self.qtransform_max_value} must exceed "
                f"qtransform_min_value {self.qtransform_min_value}"
            )
        if self.value_scale <= 0:
            raise ConfigError(f"value_scale: must be > 0, got {self.value_scale}")
        if self.maxvisit_init < 0:
            raise ConfigError(f"maxvisit_init: must be >= 0, got {self.maxvisit_init}")
        if self.max_num_considered_actions < 1:
            raise ConfigError(
                f"max_num_considered_actions: must be >= 1, got {self.max_num_considered_actions}"
            )
        if self.gumbel_scale < 0:
            raise ConfigError(f"gumbel_scale: must be >= 0, got {self.gumbel_scale}")
        if not 0.0 <= self.leaf_value_weight <= 1.0:
            raise ConfigError(f"leaf_value_weight: must be in [0, 1], got {self.leaf_value_weight}")
        if self.temperature < 0:
            raise ConfigError(f"temperature: must be >= 0, got {self.temperature}")
        steps = [s for s, _ in self.temperature_schedule]
        if steps != sorted(steps) or len(set(steps)) != len(steps):
            raise ConfigError(f"temperature_schedule: steps must be strictly ascending, got {steps}")
        if any(t < 0 for _, t in self.temperature_schedule):
            raise ConfigError("temperature_schedule: temperatures must be >= 0")
        steps = [s for s, _ in self.simulations_schedule]
        if steps != sorted(steps) or len(set(steps)) != len(steps):
            raise ConfigError(f"simulations_schedule: steps must be strictly ascending, got {steps}")
        if any(int(n) != n or n < 1 for _, n in self.simulations_schedule):
            raise ConfigError("simulations_schedule: simulations must be integers >= 1")

    def make_qtransform(self) -> QTransform:
        name = self.qtransform
        if name == "auto":
            name = "parent_and_siblings" if self.policy == "muzero" else "mix_value"
        return make_qtransform(
            name, self.qtransform_min_value, self.qtransform_max_value, self.value_scale, self.maxvisit_init
        )

    def temperature_at(self, step: int) -> float:
        """The acting temperature at learner ``step``: the last schedule entry with from_step <= step."""
        temp = self.temperature
        for from_step, t in self.temperature_schedule:
            if step >= from_step:
                temp = t
        return temp


    def simulations_at(self, step: int) -> int:
        """Simulations at learner ``step``: the last schedule entry with from_step <= step, else num_simulations."""
        sims = self.num_simulations
        for from_step, n in self.simulations_schedule:
            if step >= from_step:
                sims = int(n)
        return sims


def run_search(
    cfg: SearchConfig,
    root: RootFnOutput,
    recurrent_fn: RecurrentFn,
    invalid_actions: Any,
    rng: np.random.Generator,
    temperature: float | None = None,
) -> PolicyOutput:
    """Runs ``cfg.policy`` with the config's settings; ``temperature`` overrides ``cfg.temperature``."""
    if cfg.policy == "muzero":
        return muzero_policy(
            root,
            recurrent_fn,
            cfg.num_simulations,
            rng,
            invalid_actions,
            cfg.max_depth,
            qtransform=cfg.make_qtransform(),
            dirichlet_fraction=cfg.dirichlet_fraction,
            dirichlet_alpha=cfg.dirichlet_alpha,
            pb_c_init=cfg.pb_c_init,
            pb_c_base=cfg.pb_c_base,
            temperature=cfg.temperature if temperature is None else temperature,
            leaf_value_weight=cfg.leaf_value_weight,
        )
    return gumbel_muzero_policy(
        root,
        recurrent_fn,
        cfg.num_simulations,
        rng,
        invalid_actions,
        cfg.max_depth,
        qtransform=cfg.make_qtransform(),
        max_num_considered_actions=cfg.max_num_considered_actions,
        gumbel_scale=cfg.gumbel_scale,
        leaf_value_weight=cfg.leaf_value_weight,
    )


__all__ = ["SearchConfig", "run_search"]
