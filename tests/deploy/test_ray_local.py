"""A real local cluster from deploy.ray_init.connect: loopback only, token auth on, metrics exported."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import urllib.parse
from pathlib import Path

import pytest
import yaml

from deploy.metrics import Metrics
from deploy.ray_init import connect, find_token, shutdown

from .raytools import free_port, http_get, reachable, wait_for

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def cluster():
    if ray.is_initialized():
        ray.shutdown()
    before = os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
    # The mode set after `import ray` (as a previous cluster in this process leaves it): connect must
    # refresh Ray's cached config, or the driver would not present the token to its own GCS.
    os.environ["RAY_AUTH_MODE"] = "token"
    # Port 0: several engineers' clusters share this machine; the default 8265 is tested in test_ray_init.
    info = connect(num_cpus=2, dashboard_port=0, _system_config={"metrics_report_interval_ms": 500})
    yield info
    shutdown()
    assert os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER") == before


def test_local_cluster_listens_on_loopback_only(cluster):
    from ray._private.services import node_ip_address_from_perspective

    host, port = cluster.address.rsplit(":", 1)
    assert cluster.started_local and host == "127.0.0.1" and cluster.node_ip_address == "127.0.0.1"
    assert reachable("127.0.0.1", int(port))
    routable = node_ip_address_from_perspective()
    if routable.startswith("127."):
        pytest.skip("this machine has no routable address to probe")
    assert not reachable(routable, int(port)), f"GCS answers on {routable}:{port}"
    dash_port = int(cluster.dashboard_url.rsplit(":", 1)[1])
    assert cluster.dashboard_url.startswith("http://127.0.0.1:")
    assert not reachable(routable, dash_port)


def test_token_auth_is_on_for_the_dashboard(cluster):
    assert cluster.auth_mode == "token" and os.environ["RAY_AUTH_MODE"] == "token"
    token = find_token()
    assert token
    status, _ = http_get(f"{cluster.dashboard_url}/api/version")
    assert status == 401
    status, body = http_get(f"{cluster.dashboard_url}/api/version", token)
    assert status == 200 and ray.__version__ in body
    assert http_get(f"{cluster.dashboard_url}/api/version", "not-the-token")[0] == 403


def test_connect_again_returns_the_same_connection(cluster):
    assert connect() is cluster


def test_metrics_recorded_in_an_actor_reach_the_prometheus_endpoint(cluster):
    @ray.remote(num_cpus=0)
    class Worker:
        def step(self, frames):
            m = Metrics("rollout_worker", "rollout_worker_7")
            m.inc("frames", frames)
            m.set("loss", 0.125, term="map")
            return m.snapshot()

    w = Worker.options(name="rollout_worker_7").remote()
    assert ray.get(w.step.remote(11)) == {"frames": 11.0, "loss{term=map}": 0.125}
    url = f"http://127.0.0.1:{cluster.metrics_export_port}/metrics"
    pattern = re.compile(r'^ray_slamuzero_frames(?:_total)?\{[^}]*actor="rollout_worker_7"[^}]*\} (\S+)$',
                         re.M)

    def scraped():
        status, text = http_get(url)
        return status == 200 and pattern.search(text)

    match = wait_for(scraped, 30, "ray_slamuzero_frames on the metrics endpoint")
    assert float(match.group(1)) == 11.0
    _, text = http_get(url)
    assert re.search(r'ray_slamuzero_loss\{[^}]*role="rollout_worker"[^}]*term="map"[^}]*\} 0\.125', text)
    ray.kill(w)


ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(shutil.which("prometheus") is None, reason="prometheus is not installed")
def test_prometheus_scrapes_a_project_metric_through_rays_service_discovery(cluster, tmp_path):
    """Debian's prometheus with deploy/cluster/prometheus.yml (SD path pointed at this session)."""
    config = yaml.safe_load((ROOT / "deploy" / "cluster" / "prometheus.yml").read_text())
    job = config["scrape_configs"][0]
    assert job["file_sd_configs"][0]["files"] == ["/tmp/ray/prom_metrics_service_discovery.json"]
    job["file_sd_configs"][0]["files"] = [cluster.prometheus_sd_file]
    config["global"]["scrape_interval"] = "1s"
    (tmp_path / "prometheus.yml").write_text(yaml.safe_dump(config))
    wait_for(lambda: Path(cluster.prometheus_sd_file).exists(), 30, "Ray's service-discovery file")

    @ray.remote(num_cpus=0)
    class Learner:
        def step(self):
            Metrics("learner").inc("learner_steps", 3)

    learner = Learner.options(name="learner_probe").remote()
    ray.get(learner.step.remote())
    port = free_port()
    log = open(tmp_path / "prometheus.log", "w")
    proc = subprocess.Popen(
        ["prometheus", f"--config.file={tmp_path / 'prometheus.yml'}",
         f"--storage.tsdb.path={tmp_path / 'data'}", f"--web.listen-address=127.0.0.1:{port}"],
        stdout=log, stderr=subprocess.STDOUT,
    )
    try:
        query = urllib.parse.quote('{__name__=~"ray_slamuzero_learner_steps(_total)?",actor="learner"}')

        def result():
            if proc.poll() is not None:
                raise AssertionError((tmp_path / "prometheus.log").read_text()[-2000:])
            try:
                status, body = http_get(f"http://127.0.0.1:{port}/api/v1/query?query={query}")
            except OSError:
                return None
            data = json.loads(body) if status == 200 else {}
            return data.get("data", {}).get("result")

        found = wait_for(result, 60, "Prometheus to scrape ray_slamuzero_learner_steps")
        assert float(found[0]["value"][1]) == 3.0
        assert found[0]["metric"]["role"] == "learner"
    finally:
        proc.terminate()
        proc.wait(20)
        log.close()
        ray.kill(learner)
