"""Suite-wide hooks.

Ray's and torch's native threads can crash (SIGSEGV) while CPython finalises the interpreter after the
last test, even though every test passed and ``ray.shutdown()`` ran: we saw it once in three full runs
(exit 139 after "N passed"). The suite's result is pytest's exit status, so after pytest has reported,
the process exits with that status directly instead of going through interpreter finalisation.
Failures inside tests and teardowns are unaffected: they are all reported before this hook runs.
"""

from __future__ import annotations

import os
import sys


def pytest_sessionfinish(session, exitstatus):  # noqa: ARG001 - pytest hook signature
    try:
        import ray

        if ray.is_initialized():
            ray.shutdown()
    except Exception:  # pragma: no cover - Ray absent or already gone
        pass


def pytest_unconfigure(config):
    if os.environ.get("SLAMUZERO_TEST_NORMAL_EXIT"):
        return  # opt out, e.g. to debug finalisation crashes
    status = getattr(config, "_slamuzero_exitstatus", None)
    if status is None:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(status))


def pytest_sessionstart(session):
    session.config._slamuzero_exitstatus = None


def pytest_terminal_summary(terminalreporter, exitstatus, config):  # noqa: ARG001 - pytest hook signature
    config._slamuzero_exitstatus = int(exitstatus)
