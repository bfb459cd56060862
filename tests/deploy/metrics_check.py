"""Checks of what Ray's metrics endpoint serves: the catalogue's names, Prometheus via the SD file, the
Grafana queries. Used by the tests with a real local cluster (test_ray_local.py, test_metrics_export.py)."""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import threading
import time
import urllib.parse
from collections.abc import Iterator
from pathlib import Path

import yaml

from deploy.metrics import CATALOGUE, ROLLOUT_PHASES, Metrics

from .raytools import free_port, http_get, wait_for

ROOT = Path(__file__).resolve().parents[2]
DASHBOARDS = sorted((ROOT / "deploy" / "grafana" / "dashboards").glob("*.json"))
# A value for each extra tag, so that every label a dashboard query filters on has a series.
TAG_VALUES = {"term": ["total", "map"], "phase": list(ROLLOUT_PHASES), "side": ["insert", "sample"],
              "figure": ["slam_iou_explored", "dr_iou_explored", "slam_pose_err_m", "pose_err_m"]}
ROLE_OF = {"rollout_worker": "rollout_worker_7", "learner": "learner", "replay_shard": "replay_shard_3",
           "evaluator": "evaluator"}


def exported_names(spec) -> set[str]:
    """The names Prometheus should see for a catalogue metric (Ray's ``ray_`` namespace, no unit)."""
    base = "ray_" + spec.full_name
    if spec.kind == "counter":
        return {base + "_total"}
    if spec.kind == "histogram":
        return {base + "_bucket", base + "_sum", base + "_count"}
    return {base}


def expected_names() -> set[str]:
    return set().union(*(exported_names(s) for s in CATALOGUE.values()))


def record_all(m: Metrics, k: int) -> None:
    """Records every catalogue metric once (round ``k``: counters grow, gauges change)."""
    for spec in CATALOGUE.values():
        for tags in _tag_sets(spec):
            if spec.kind == "counter":
                m.inc(spec.name, 1.0 + k, **tags)
            elif spec.kind == "gauge":
                m.set(spec.name, 0.5 + k, **tags)
            else:
                m.observe(spec.name, spec.boundaries[len(spec.boundaries) // 2], **tags)


def _tag_sets(spec) -> list[dict[str, str]]:
    sets: list[dict[str, str]] = [{}]
    for key in spec.tags:
        sets = [{**s, key: v} for s in sets for v in TAG_VALUES[key]]
    return sets


class Recorder:
    """An actor body that records the whole catalogue as each role, in a thread, every ``every_s``."""

    def __init__(self, every_s: float = 0.5) -> None:
        self.metrics = [Metrics(role, actor) for role, actor in ROLE_OF.items()]
        self.rounds = 0
        self._stop = threading.Event()

        def loop() -> None:
            while not self._stop.is_set():
                for m in self.metrics:
                    record_all(m, self.rounds)
                self.rounds += 1
                self._stop.wait(every_s)

        threading.Thread(target=loop, daemon=True).start()

    def count(self) -> int:
        return self.rounds

    def stop(self) -> int:
        self._stop.set()
        return self.rounds


def scrape(url: str) -> dict[str, list[str]]:
    """``{metric name: [sample lines]}`` of the ``ray_slamuzero_*`` samples on an endpoint."""
    status, text = http_get(url)
    assert status == 200, f"{url}: HTTP {status}"
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        m = re.match(r"(ray_slamuzero_[A-Za-z0-9_:]*)[{ ]", line)
        if m:
            out.setdefault(m.group(1), []).append(line)
    return out


def dashboard_queries() -> list[tuple[str, str, str]]:
    """``(dashboard file, panel title, PromQL)`` for every target of every panel (rows included)."""
    out = []
    for path in DASHBOARDS:
        stack = list(json.loads(path.read_text())["panels"])
        while stack:
            panel = stack.pop(0)
            stack += panel.get("panels", [])
            for target in panel.get("targets", []):
                out.append((path.name, panel.get("title", "?"), target["expr"]))
    return out


def prometheus_query(port: int, query: str) -> list[dict]:
    status, body = http_get(f"http://127.0.0.1:{port}/api/v1/query?query={urllib.parse.quote(query)}")
    data = json.loads(body) if status == 200 else {}
    assert status == 200 and data.get("status") == "success", f"{query}: HTTP {status} {body[:300]}"
    return data["data"]["result"]


@contextlib.contextmanager
def prometheus(sd_file: str, tmp_path: Path, scrape_s: str = "1s") -> Iterator[int]:
    """Debian's prometheus with deploy/cluster/prometheus.yml, its SD path pointed at ``sd_file``."""
    config = yaml.safe_load((ROOT / "deploy" / "cluster" / "prometheus.yml").read_text())
    job = config["scrape_configs"][0]
    assert job["file_sd_configs"][0]["files"] == ["/tmp/ray/prom_metrics_service_discovery.json"]
    job["file_sd_configs"][0]["files"] = [sd_file]
    config["global"]["scrape_interval"] = scrape_s
    (tmp_path / "prometheus.yml").write_text(yaml.safe_dump(config))
    wait_for(lambda: Path(sd_file).exists(), 30, "Ray's service-discovery file")
    port = free_port()
    log_path = tmp_path / "prometheus.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            ["prometheus", f"--config.file={tmp_path / 'prometheus.yml'}",
             f"--storage.tsdb.path={tmp_path / 'data'}", f"--web.listen-address=127.0.0.1:{port}"],
            stdout=log, stderr=subprocess.STDOUT,
        )
        try:
            def up():
                if proc.poll() is not None:
                    raise AssertionError(log_path.read_text()[-2000:])
                try:
                    return http_get(f"http://127.0.0.1:{port}/-/ready")[0] == 200
                except OSError:
                    return False

            wait_for(up, 60, "Prometheus to start")
            yield port
        finally:
            proc.terminate()
            proc.wait(20)


def wait_for_queries(port: int, queries: list[tuple[str, str, str]], timeout: float = 90.0) -> dict[str, list]:
    """Waits until every query returns at least one series with a number; fails naming those that do not."""
    pending = {q for _, _, q in queries}
    results: dict[str, list] = {}
    deadline = time.monotonic() + timeout
    while pending and time.monotonic() < deadline:
        for q in sorted(pending):
            found = [r for r in prometheus_query(port, q) if r["value"][1] not in ("NaN", "+Inf", "-Inf")]
            if found:
                results[q] = found
                pending.discard(q)
        if pending:
            time.sleep(1.0)
    assert not pending, "dashboard queries without data: " + "; ".join(
        f"{f} / {t}: {q}" for f, t, q in queries if q in pending
    )
    return results
