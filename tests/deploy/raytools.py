"""Helpers for the Ray integration tests: free ports, scraping, and a `ray start --head --block` head."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http_get(url: str, token: str | None = None, timeout: float = 5.0) -> tuple[int, str]:
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"} if token else {})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            return resp.status, resp.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode(errors="replace")


def wait_for(predicate, timeout: float, what: str, step: float = 0.5):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f}s waiting for {what}")
        time.sleep(step)


def reachable(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex((host, port)) == 0


class RayHead:
    """`ray start --head --block` on 127.0.0.1 with its own temp dir and token; stopped by its pid.

    With --block the `ray start` process owns the node: SIGTERM makes it stop every process it
    started, so nothing else on the machine (other clusters) is touched.
    """

    def __init__(self, num_cpus: int = 2, resources: str | None = None) -> None:
        # A short temp dir of its own: Ray's socket paths live under it and AF_UNIX allows ~107 bytes.
        self.tmp = Path(tempfile.mkdtemp(prefix="szray", dir="/tmp"))
        self.port = free_port()
        self.token = secrets.token_hex(32)
        self.address = f"127.0.0.1:{self.port}"
        self.env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": self.token,
                    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
        self.env.pop("RAY_ADDRESS", None)
        cmd = [str(BIN / "ray"), "start", "--head", "--block", "--node-ip-address=127.0.0.1",
               f"--port={self.port}", "--dashboard-host=127.0.0.1", f"--dashboard-port={free_port()}",
               f"--num-cpus={num_cpus}", f"--temp-dir={self.tmp}", "--disable-usage-stats"]
        if resources:
            cmd.append(f"--resources={resources}")
        self.log = open(self.tmp / "head.log", "w")
        self.proc = subprocess.Popen(cmd, env=self.env, stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        wait_for(lambda: reachable("127.0.0.1", self.port) or self._dead(), 60, "the Ray head's GCS")
        if self.proc.poll() is not None:
            raise RuntimeError(f"ray start failed: {(self.tmp / 'head.log').read_text()[-2000:]}")

    def _dead(self) -> bool:
        return self.proc.poll() is not None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        self.log.close()
        shutil.rmtree(self.tmp, ignore_errors=True)

    def leftover_pids(self) -> list[int]:
        """Processes of this head still alive (should be none after stop()).

        Every process the head starts inherits its environment, and this head's token is unique, so
        it finds them even after Ray renamed them (ray::DashboardAgent, ...).
        """
        marker = f"RAY_AUTH_TOKEN={self.token}".encode()
        pids = []
        for proc in Path("/proc").iterdir():
            if not proc.name.isdigit() or int(proc.name) == os.getpid():
                continue
            try:
                if marker in (proc / "environ").read_bytes():
                    pids.append(int(proc.name))
            except OSError:
                continue
        return pids
