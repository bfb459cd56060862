"""The system's core interfaces, in the style of Acme's ``core.py``.

Components are plain classes that satisfy these protocols; ``deploy/`` wraps them with
``ray.remote(**resources)(Cls)``. The calling loops::

    # a rollout worker (actors/)
    while not stop:
        actor.run(num_decisions)            # act in N envs, push segments to the replay
        actor.update()                      # maybe pull newer weights from the VariableSource

    # the learner worker (learner/)
    while not stop:
        metrics = learner.step()            # sample, train, update priorities, maybe publish
    version, weights = learner.get_variables()
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

Weights = dict[str, np.ndarray]
"""A versioned model state as a flat numpy dict (broadcasts ~5x faster through Ray than a torch state_dict)."""


@runtime_checkable
class VariableSource(Protocol):
    """Anything that serves the newest weights."""

    def get_variables(self) -> tuple[int, Weights]:
        """Returns ``(version, weights)``; version increases by one per publication, 0 = initial."""
        ...


@runtime_checkable
class Actor(Protocol):
    """Acts in environments and feeds the replay."""

    def run(self, num_decisions: int) -> dict[str, Any]:
        """Runs ``num_decisions`` decisions in every owned env; returns metrics (frames, episodes, coverage)."""
        ...

    def update(self, wait: bool = False) -> int:
        """Pulls newer weights from the variable source if due; returns the weight version in use."""
        ...


@runtime_checkable
class Learner(VariableSource, Protocol):
    """Consumes replay and produces weights."""

    def step(self) -> dict[str, float]:
        """One learner step (sample, train, update priorities, maybe publish/checkpoint); returns metrics."""
        ...

    def save(self) -> str:
        """Writes a checkpoint atomically and returns its path."""
        ...
