"""TrainConfig: the whole run in one YAML file (world, goal, model, search, learner, replay, actors, run; reanalyse
and goal_gain, both off by default).

    cfg = load_train_config("configs/local.yaml", ["actors.num_workers=8", "run.max_learner_steps=500"])
    layout = cfg.layout()          # the segment layout every component agrees on

Unknown keys and bad values raise :class:`shared.config.ConfigError` naming the dotted key, before
anything starts. Cross-section checks (the goal grid matches the model's actions, the segment tail
covers K + n, ...) live in :meth:`TrainConfig.__post_init__`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from actors.branch_value import BranchValueConfig
from actors.config import ActorsConfig
from learner.config import LearnerConfig
from learner.ppo.config import PPOConfig
from learner.reanalyse_config import ReanalyseConfig
from learner.worker import LearnerWorkerConfig
from replay.config import ReplayConfig
from shared.config import ConfigError, field_doc, load_yaml, to_dict
from shared.networks.config import ModelConfig
from shared.search.config import SearchConfig
from shared.types import SegmentLayout
from shared.world.config import WorldConfig
from shared.world.goal import GoalConfig
from shared.world.goal_gain import GoalGainConfig

# What may change between training and evaluation: how the trained network acts (search, goal rules, the
# planner: how paths are found on its map, and its walls) and the world's noise; never a size its weights fix.
EVAL_OVERRIDABLE = ("search.", "actors.goal_cooldown", "actors.min_map_gain_cells", "actors.planning_map",
                    "world.noise.", "goal.gain_estimate_map", "goal.stop_when_explored", "goal.planner.",
                    "goal.union_")


def check_eval_overrides(overrides: tuple[str, ...] | list[str], where: str) -> None:
    """ConfigError naming ``where`` and the item unless every item is ``key=value`` with an evaluation key."""
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise ConfigError(f"{where}: {item!r} is not of the form key.sub=value")
        key = item.split("=", 1)[0].strip()
        if not key.startswith(EVAL_OVERRIDABLE):
            raise ConfigError(f"{where}: {key}: not changeable at evaluation (only {', '.join(EVAL_OVERRIDABLE)})")


@dataclass(frozen=True)
class RunConfig:
    """The run as a whole: where it writes, when it stops, how often it reports."""

    name: str = field_doc("local", "Run name (shown in logs; the default run dir is runs/<name>).")
    run_dir: str = field_doc("", "Checkpoints, run log and plots go here ('' = runs/<name>).")
    seed: int = field_doc(0, "Seed of the learner's model initialisation and window sampling.")
    max_learner_steps: int = field_doc(0, "Stop after this many learner steps (0 = no limit).")
    max_frames: int = field_doc(0, "Stop after this many low-level frames over all workers (0 = no limit).")
    max_minutes: float = field_doc(0.0, "Stop after this many minutes of wall time (0 = no limit).")
    report_every_s: float = field_doc(5.0, "Seconds between progress lines and run-log rows.")
    learner_steps_per_call: int = field_doc(5, "Learner steps per driver call (the learner's unit of work).")
    learner: LearnerWorkerConfig = field_doc(
        LearnerWorkerConfig(), "The learner worker loop and its resources."
    )
    eval_every_steps: int = field_doc(
        0, "Evaluate the newest weights on held-out houses every this many learner steps (0 = off)."
    )
    eval_plans: str = field_doc("procedural:val", "Held-out plan source of the evaluations during training.")
    eval_episodes: int = field_doc(4, "Greedy episodes per evaluation (episode i: plan i, seed i).")
    eval_steps: int = field_doc(1000, "Low-level steps T of each evaluation episode.")
    eval_envs: int = field_doc(2, "Evaluation episodes played side by side in one batch.")
    eval_num_cpus: float = field_doc(0.5, "Ray CPUs reserved for the evaluator actor.")
    eval_overrides: tuple[str, ...] = field_doc(
        (), "key=value overrides for every evaluation of the trained agent (slamuzero eval, the benchmarks, the "
        "evaluations during training), not for training: only keys in deploy.config.EVAL_OVERRIDABLE; "
        "later command-line overrides win."
    )
    probe_every_steps: int = field_doc(
        0, "Run the value probe (actors/value_probe.py) on the newest weights every this many learner steps (0 = off)."
    )
    probe_episodes: int = field_doc(1, "Greedy episodes of each value probe (on run.eval_plans, episode i: plan i).")
    probe_steps: int = field_doc(300, "Low-level steps T of each value-probe episode.")
    probe_every_decision: int = field_doc(4, "The probe tries every goal on env copies at every k-th decision.")
    probe_horizon: int = field_doc(0, "Nearest-frontier decisions the probe adds after each goal (0 = one step).")
    probe_draws: int = field_doc(
        1, "Noise draws per goal's copy; >= 2 scores against their mean and logs rho_retest (the noise's ceiling)."
    )
    ray_num_cpus: int = field_doc(0, "CPUs of a locally started Ray cluster (0 = all of the machine).")
    dashboard: bool = field_doc(True, "Start Ray's dashboard with a local cluster (127.0.0.1).")
    dashboard_port: int = field_doc(8265, "Dashboard port of a local cluster.")

    def __post_init__(self) -> None:
        for name in ("max_learner_steps", "max_frames", "ray_num_cpus", "eval_every_steps", "probe_every_steps",
                     "probe_horizon"):
            if getattr(self, name) < 0:
                raise ConfigError(f"run.{name}: must be >= 0, got {getattr(self, name)}")
        if self.max_minutes < 0:
            raise ConfigError(f"run.max_minutes: must be >= 0, got {self.max_minutes}")
        if self.report_every_s <= 0:
            raise ConfigError(f"run.report_every_s: must be > 0, got {self.report_every_s}")
        if self.learner_steps_per_call < 1:
            raise ConfigError(f"run.learner_steps_per_call: must be >= 1, got {self.learner_steps_per_call}")
        for name in ("eval_episodes", "eval_steps", "eval_envs", "probe_episodes", "probe_steps",
                     "probe_every_decision", "probe_draws"):
            if getattr(self, name) < 1:
                raise ConfigError(f"run.{name}: must be >= 1, got {getattr(self, name)}")
        if self.eval_num_cpus < 0:
            raise ConfigError(f"run.eval_num_cpus: must be >= 0, got {self.eval_num_cpus}")
        check_eval_overrides(self.eval_overrides, "run.eval_overrides")
        if not 0 < self.dashboard_port < 65536:
            raise ConfigError(f"run.dashboard_port: {self.dashboard_port} is not a TCP port")
        if not self.name or "/" in self.name:
            raise ConfigError(f"run.name: {self.name!r} must be non-empty without '/'")

    def resolved_run_dir(self) -> Path:
        return Path(self.run_dir) if self.run_dir else Path("runs") / self.name


@dataclass(frozen=True)
class TrainConfig:
    algorithm: str = field_doc(
        "muzero", "Which algorithm trains: muzero (SLAMuZero or MuZero, by model.kind) or ppo (deploy/algorithms)."
    )
    world: WorldConfig = field_doc(WorldConfig(), "The exploration world (robot, sensors, map, noise, T).")
    goal: GoalConfig = field_doc(GoalConfig(), "Goal mode: the G x G action grid and the FMM planner.")
    model: ModelConfig = field_doc(ModelConfig(), "The networks (SLAMuZero or MuZero) and the observation.")
    search: SearchConfig = field_doc(SearchConfig(), "The batched tree search the rollout workers run.")
    learner: LearnerConfig = field_doc(LearnerConfig(), "The training step's math: optimizer, K, n, losses.")
    replay: ReplayConfig = field_doc(ReplayConfig(), "The sharded replay: storage, sampling, rate limiting.")
    actors: ActorsConfig = field_doc(ActorsConfig(), "Rollout workers: how many, their envs and resources.")
    run: RunConfig = field_doc(
        RunConfig(), "The run: directory, stopping condition, reporting, learner loop."
    )
    ppo: PPOConfig = field_doc(
        PPOConfig(), "algorithm: ppo only: the low-level env, the CNN-LSTM and PPO's update (docs/ppo.md)."
    )
    reanalyse: ReanalyseConfig = field_doc(
        ReanalyseConfig(), "Reanalyse: fresh targets for a fraction of each batch (learner/reanalyse_config.py)."
    )
    goal_gain: GoalGainConfig = field_doc(
        GoalGainConfig(), "The per-goal gain target aux/goal_gain recorded by the workers (shared/world/goal_gain.py)."
    )
    branch_value: BranchValueConfig = field_doc(
        BranchValueConfig(), "Counterfactual branches recorded by the workers: targets for v(s') across goals "
        "(actors/branch_value.py; off by default)."
    )

    def __post_init__(self) -> None:
        from .algorithms import get_algorithm

        try:
            algo = get_algorithm(self.algorithm)
        except KeyError as exc:
            raise ConfigError(str(exc.args[0])) from None
        algo.check_config(self)
        if self.run.probe_every_steps and not getattr(algo, "supports_value_probe", False):
            raise ConfigError(f"run.probe_every_steps: algorithm {self.algorithm!r} has no value probe (set it to 0)")
        if self.reanalyse.enabled and not getattr(algo, "supports_reanalyse", False):
            raise ConfigError(f"reanalyse.fraction: algorithm {self.algorithm!r} has no reanalysis (set it to 0)")

    def layout(self) -> SegmentLayout:
        """The segment layout of this run, as its algorithm defines it (MuZero: core length, tail >= K + n,
        actions, map size, observation)."""
        from .algorithms import get_algorithm

        return get_algorithm(self.algorithm).layout(self)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


def load_train_config(path: str | Path | None, overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """A TrainConfig from YAML plus ``key.sub=value`` overrides; ConfigError names the file and the key."""
    return load_yaml(TrainConfig, path, list(overrides))


def evaluation_config(cfg: TrainConfig, overrides: tuple[str, ...] | list[str] = ()) -> TrainConfig:
    """``cfg`` as its trained agent is evaluated: ``run.eval_overrides``, then ``overrides`` (they win)."""
    check_eval_overrides(list(overrides), "evaluation overrides")
    items = [*cfg.run.eval_overrides, *overrides]
    if not items:
        return cfg
    from shared.config import apply_overrides

    return config_from_dict(apply_overrides(cfg.to_dict(), items))


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuilds the config stored in a checkpoint."""
    from shared.config import from_dict

    return from_dict(TrainConfig, data)
