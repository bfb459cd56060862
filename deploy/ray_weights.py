"""The learner's weights as a rollout worker (or the evaluator, or a reanalyse actor) sees them under Ray.

:class:`RayVariableSource` asks the learner actor for ``(version, ObjectRef)`` and fetches the object only
when the version changed. While the learner is away (dead, restarting, slow, or its weight object lost with
its old process) it keeps acting with the weights it has and asks again with a backoff; only a source
without any weights yet waits (``first_wait_s``). An error the learner's own code raised is not "away": it
propagates. Used by deploy/ray_actors.py and deploy/ray_reanalyse.py.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import ray

log = logging.getLogger(__name__)

FIRST_WEIGHTS_WAIT_S = 300.0  # a new worker waits this long for its first weights (a learner restarting)
ASK_TIMEOUT_S = 5.0  # a learner that does not answer get_variables within this is treated as away
FETCH_TIMEOUT_S = 60.0  # fetching one weight object
MAX_ASK_BACKOFF_S = 10.0


def _learner_away(exc: BaseException) -> bool:
    """The learner is dead, restarting or slow, or its weight object died with it (not: its code raised)."""
    away = (ray.exceptions.RayActorError, ray.exceptions.ObjectLostError, ray.exceptions.GetTimeoutError)
    return isinstance(exc, away) and not isinstance(exc, ray.exceptions.RayTaskError)


class RayVariableSource:
    """The learner's weights as seen from a worker: fetched by ObjectRef only when the version changes.

    While the learner is away the worker acts with the weights it has and asks again after a backoff
    (0.5 s doubling to 10 s); only a worker without any weights yet waits (up to ``first_wait_s``).
    """

    def __init__(
        self,
        learner: Any,
        first_wait_s: float = FIRST_WEIGHTS_WAIT_S,
        get: Callable[..., Any] = ray.get,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.learner = learner
        self.first_wait_s = first_wait_s
        self._get, self._clock, self._sleep = get, clock, sleep
        self._version: int | None = None
        self._weights: Any = None
        self._ask_at, self._delay = 0.0, 0.5
        self.learner_away = 0  # asks that found the learner away

    def _fetch(self) -> None:
        version, ref = self._get(self.learner.get_variables.remote(), timeout=ASK_TIMEOUT_S)
        if version != self._version:
            self._weights = self._get(ref, timeout=FETCH_TIMEOUT_S) if isinstance(ref, ray.ObjectRef) else ref
            self._version = version

    def _away(self, exc: BaseException) -> None:
        self.learner_away += 1
        self._ask_at = self._clock() + self._delay
        log.warning("learner unavailable (%s); acting with weight version %s, asking again in %.1f s",
                    type(exc).__name__, self._version, self._delay)
        self._delay = min(2 * self._delay, MAX_ASK_BACKOFF_S)

    def get_variables(self) -> tuple[int, Any]:
        deadline = self._clock() + self.first_wait_s
        while True:
            if self._version is not None and self._clock() < self._ask_at:
                return self._version, self._weights  # the learner was away a moment ago
            try:
                self._fetch()
                self._delay = 0.5
                return self._version, self._weights
            except Exception as exc:
                if not _learner_away(exc):
                    raise
                self._away(exc)
                if self._version is not None:
                    return self._version, self._weights
                if self._clock() >= deadline:
                    raise
                self._sleep(max(0.0, self._ask_at - self._clock()))

    def published_version(self) -> int | None:
        """The learner's newest version, for the lag metric (None while the learner is unreachable)."""
        try:
            return int(ray.get(self.learner.get_variables.remote(), timeout=5)[0])
        except ray.exceptions.RayError:  # restarting or gone: the worker's own calls will say so
            return None
