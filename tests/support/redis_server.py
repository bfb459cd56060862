"""A real redis-server for tests: free port, temp dir, optional AOF and password, always stopped.

    from tests.support.redis_server import RedisServer, redis_server   # the fixture

    def test_x(redis_server):                        # function-scoped fixture, AOF + fsync always
        client = redis_server.client()

    with RedisServer(tmp_path, appendonly=True, password="s3cret") as srv:
        srv.kill()                                   # SIGKILL (power-cut style)
        srv.start()                                  # same port and dir: the AOF is replayed

Tests using it should be marked ``@pytest.mark.redis``; without redis-server on PATH they skip.
"""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RedisServer:
    """One redis-server process bound to 127.0.0.1 with its data in ``directory``."""

    def __init__(
        self,
        directory: str | Path | None = None,
        *,
        port: int | None = None,
        appendonly: bool = True,
        appendfsync: str = "always",
        password: str | None = None,
        executable: str = "redis-server",
    ):
        exe = shutil.which(executable)
        if exe is None:
            raise FileNotFoundError(f"{executable} is not on PATH")
        self.executable = exe
        self._tmp = None if directory is not None else tempfile.TemporaryDirectory(prefix="redis-test-")
        self.directory = Path(directory if directory is not None else self._tmp.name)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.port = port or free_port()
        self.host = "127.0.0.1"
        self.appendonly = appendonly
        self.appendfsync = appendfsync
        self.password = password
        self.proc: subprocess.Popen | None = None

    def _args(self) -> list[str]:
        args = [
            self.executable,
            "--bind",
            self.host,
            "--port",
            str(self.port),
            "--dir",
            str(self.directory),
            "--save",
            "",
            "--appendonly",
            "yes" if self.appendonly else "no",
            "--appendfsync",
            self.appendfsync,
            "--daemonize",
            "no",
            "--logfile",
            str(self.directory / "redis.log"),
            "--protected-mode",
            "yes",
        ]
        if self.password:
            args += ["--requirepass", self.password]
        return args

    def start(self, timeout_s: float = 10.0) -> RedisServer:
        if self.proc is not None and self.proc.poll() is None:
            return self
        self.proc = subprocess.Popen(self._args(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + timeout_s
        import redis

        while True:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                log = self.directory / "redis.log"
                raise RuntimeError(
                    f"redis-server exited with {self.proc.returncode}: {err} {log.read_text() if log.exists() else ''}"
                )
            try:
                if self.client(socket_timeout=1.0).ping():
                    return self
            except redis.BusyLoadingError:
                pass
            except redis.ConnectionError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise TimeoutError(f"redis-server on port {self.port} did not answer within {timeout_s} s")
            time.sleep(0.02)

    def client(self, **kwargs):
        import redis

        return redis.Redis(host=self.host, port=self.port, password=self.password, **kwargs)

    def kill(self) -> None:
        """SIGKILL: no shutdown save, like a crash; the AOF (fsync always) keeps acknowledged writes."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)
        self._close_pipes()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._close_pipes()

    def _close_pipes(self) -> None:
        if self.proc is not None and self.proc.stderr is not None:
            self.proc.stderr.close()

    def close(self) -> None:
        self.stop()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> RedisServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def require_redis() -> None:
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")


@pytest.fixture
def redis_server(tmp_path) -> Iterator[RedisServer]:
    """A fresh redis-server (AOF, appendfsync always) on a free port, stopped after the test."""
    require_redis()
    with RedisServer(tmp_path / "redis") as server:
        yield server
