"""ActorsConfig: how many rollout workers, what they run on, and how they act."""

from __future__ import annotations

from dataclasses import dataclass

from shared.config import ConfigError, field_doc, require_at_least


@dataclass(frozen=True)
class ActorsConfig:
    num_workers: int = field_doc(2, "Rollout worker actors (named rollout_worker_0 .. N-1).")
    envs_per_worker: int = field_doc(4, "Goal-mode environments per worker, searched as one batch.")
    plans: str = field_doc(
        "procedural:train", "Floor-plan source for training episodes (see shared/world/sources.py)."
    )
    decisions_per_call: int = field_doc(8, "Decisions per env in one run() call (the driver's unit of work).")
    weight_update_every: int = field_doc(
        16, "Pull newer weights every M decisions (0 = only at episode ends)."
    )
    update_at_episode_end: bool = field_doc(True, "Also pull newer weights whenever an episode ends.")
    segment_length: int = field_doc(16, "Core decisions per replay segment (windows start in the core).")
    segment_tail: int = field_doc(
        0, "Decisions of targets after the core (0 = learner K + n, exact targets)."
    )
    push_batch: int = field_doc(4, "Segments buffered before one insert_many to the replay.")
    planning_map: str = field_doc(
        "agent",
        "Map the FMM planner plans on: agent (the world's own agent map) or slam (the decoded estimate).",
    )
    torch_threads: int = field_doc(
        1, "torch intra-op threads per worker (1 keeps workers from fighting for cores)."
    )
    num_cpus: float = field_doc(1.0, "Ray CPUs reserved per rollout worker actor.")
    num_gpus: float = field_doc(
        0.0, "Ray GPUs per rollout worker actor; > 0 runs the worker's inference (and search model) on that GPU."
    )
    resources: dict[str, float] = field_doc({}, "Extra Ray custom resources per rollout worker actor.")
    max_restarts: int = field_doc(3, "Ray restarts of a dead rollout worker actor (-1 = unlimited).")
    seed: int = field_doc(0, "Base seed; worker i uses seed + 1000 * i.")
    goal_cooldown: int = field_doc(
        10, "Decisions a goal stays masked after an interval that taught the agent's own map nothing (0 = off)."
    )
    min_map_gain_cells: int = field_doc(
        50, "An interval that adds fewer cells than this to the agent's own map counts as no progress."
    )

    def __post_init__(self) -> None:
        require_at_least(
            self, "actors.", 1,
            "num_workers", "envs_per_worker", "decisions_per_call", "push_batch", "torch_threads", "segment_length",
        )
        if self.segment_length > 256:
            raise ConfigError(
                f"actors.segment_length: at most 256 (replay item keys), got {self.segment_length}"
            )
        if self.goal_cooldown < 0 or self.min_map_gain_cells < 0:
            raise ConfigError("actors.goal_cooldown and actors.min_map_gain_cells: must be >= 0")
        if self.segment_tail < 0:
            raise ConfigError(f"actors.segment_tail: must be >= 0, got {self.segment_tail}")
        if self.weight_update_every < 0:
            raise ConfigError(f"actors.weight_update_every: must be >= 0, got {self.weight_update_every}")
        if self.planning_map not in ("agent", "slam"):
            raise ConfigError(f"actors.planning_map: expected agent or slam, got {self.planning_map!r}")
        if self.num_cpus < 0 or self.num_gpus < 0 or self.max_restarts < -1:
            raise ConfigError("actors: num_cpus, num_gpus must be >= 0 and max_restarts >= -1")
