"""A short real run (configs/smoke.yaml, smaller still) on a local cluster with the real actor classes:
every actor's own metrics on Ray's endpoint under its name, the Grafana queries on them, and the Ray
dashboard in a real browser (token prompt, Actors tab)."""

from __future__ import annotations

import re
import shutil
import tempfile
import threading
import time

import pytest

from . import metrics_check as mc
from .raytools import wait_for

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.ray

WORKERS = ["rollout_worker_0", "rollout_worker_1"]
SHARDS = ["replay_shard_0", "replay_shard_1"]
ACTORS = ["learner", *WORKERS, *SHARDS, "evaluator"]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """A RaySystem trained until the learner published a few versions and episodes finished; it goes on
    running (a thread keeps driving it, so rates stay positive) for the tests of this module, then closes."""
    from deploy.config import load_train_config
    from deploy.ray_init import connect, shutdown
    from deploy.remote import RaySystem

    if ray.is_initialized():
        ray.shutdown()
    info = connect(num_cpus=4, dashboard_port=0, _system_config={"metrics_report_interval_ms": 500})
    run_dir = tmp_path_factory.mktemp("run")
    cfg = load_train_config(mc.ROOT / "configs" / "smoke.yaml", [
        f"run.run_dir={run_dir}", "world.max_steps=40", "actors.decisions_per_call=2", "run.report_every_s=0.5",
        # evaluation while training: one short held-out episode every 5 learner steps
        "run.eval_every_steps=5", "run.eval_episodes=1", "run.eval_steps=40", "run.eval_envs=1",
    ])
    system = RaySystem(cfg, run_dir)
    try:
        system.start()
        events, t0 = [], time.monotonic()
        while not (
            max([e.data["learner_step"] for e in events if e.kind == "learner"] or [0]) >= 10
            and all(any(e.kind == "worker" and e.data["worker_id"] == i and e.data["episodes"] for e in events)
                    for i in range(2))
            and any(e.kind == "eval" for e in events)
        ):
            assert time.monotonic() - t0 < 150, f"run too slow: {[e.kind for e in events][-20:]}"
            events += system.poll(0.5)
        stop = threading.Event()
        driver = threading.Thread(target=lambda: [system.poll(0.5) for _ in iter(stop.is_set, True)], daemon=True)
        driver.start()
        yield info, system, events
        stop.set()
        driver.join(30)
    finally:
        system.close({})
        shutdown()


def _series(samples: dict[str, list[str]], name: str, actor: str) -> list[str]:
    return [line for line in samples.get(name, []) if f'actor="{actor}"' in line]


def test_each_actor_reports_its_own_metrics_under_its_name(smoke_run):
    info, system, events = smoke_run
    url = f"http://127.0.0.1:{info.metrics_export_port}/metrics"
    want = {
        "learner": ["ray_slamuzero_learner_steps_total", "ray_slamuzero_loss", "ray_slamuzero_grad_norm",
                    "ray_slamuzero_learning_rate", "ray_slamuzero_data_wait_fraction",
                    "ray_slamuzero_publish_seconds_count", "ray_slamuzero_weight_version"],
        **{w: ["ray_slamuzero_frames_total", "ray_slamuzero_decisions_total", "ray_slamuzero_episodes_total",
               "ray_slamuzero_coverage", "ray_slamuzero_episode_coverage_bucket",
               "ray_slamuzero_rollout_seconds_total", "ray_slamuzero_weight_version_lag",
               "ray_slamuzero_frames_per_second"] for w in WORKERS},
        **{s: ["ray_slamuzero_replay_size", "ray_slamuzero_replay_inserts_total", "ray_slamuzero_replay_samples_total",
               "ray_slamuzero_replay_bytes"] for s in SHARDS},
        "evaluator": ["ray_slamuzero_eval_coverage", "ray_slamuzero_eval_auc"],
    }

    def complete():
        samples = mc.scrape(url)
        missing = [(a, n) for a, names in want.items() for n in names if not _series(samples, n, a)]
        return samples if not missing else None

    samples = wait_for(complete, 45, "every actor's metrics on Ray's endpoint")
    role = {"learner": "learner", "evaluator": "evaluator", **{w: "rollout_worker" for w in WORKERS},
            **{s: "replay_shard" for s in SHARDS}}
    for actor, names in want.items():
        for n in names:
            assert all(f'role="{role[actor]}"' in line for line in _series(samples, n, actor)), (actor, n)
    # the numbers are the actors' own: a worker's frames are what its run() calls returned (at least
    # those the driver has seen; the actor may have recorded a round more)
    # (Ray exports every few seconds, so the endpoint may lag the driver by a report: wait for it)
    for i, w in enumerate(WORKERS):
        seen = sum(e.data["frames"] for e in events if e.kind == "worker" and e.data["worker_id"] == i)
        assert seen > 0

        def caught_up(w=w, seen=seen):
            lines = _series(mc.scrape(url), "ray_slamuzero_frames_total", w)
            return len(lines) == 1 and float(lines[0].rsplit(" ", 1)[1]) >= seen

        wait_for(caught_up, 30, f"{w}'s frames counter to reach the {seen} frames its rounds returned")
    terms = {re.search(r'term="([^"]+)"', x).group(1) for x in _series(samples, "ray_slamuzero_loss", "learner")}
    assert {"total", "map", "value", "policy", "reward"} <= terms
    for s in SHARDS:
        (line,) = _series(samples, "ray_slamuzero_replay_inserts_total", s)
        assert float(line.rsplit(" ", 1)[1]) > 0


# Queries that a 30-second run may leave empty for a reason, not a bug: a counter appears only once it
# grows (Ray rejects zero increments) and the worker's per-phase timings arrive with RolloutWorker.run()'s
# "timings" dict (mean search time needs its search_s).
# learner_slam: the smoke config senses in map mode, whose batches carry no per-frame true poses, so the learner
# has no slam/* figures (tests/deploy/test_metrics.py checks the recording itself).
MAY_BE_EMPTY_IN_A_SHORT_RUN = ("replay_wait_seconds", "replay_waits", "search_seconds", "collisions_total",
                               "planner_failures_total", "learner_slam")


@pytest.mark.skipif(shutil.which("prometheus") is None, reason="prometheus is not installed")
def test_dashboard_queries_answer_from_the_run(smoke_run, tmp_path):
    info, _, _ = smoke_run
    queries = mc.dashboard_queries()
    required = [q for q in queries if not any(k in q[2] for k in MAY_BE_EMPTY_IN_A_SHORT_RUN)]
    assert len(required) >= len(queries) - 8
    with mc.prometheus(info.prometheus_sd_file, tmp_path) as port:
        results = mc.wait_for_queries(port, required, timeout=60)
    by_actor = results['sum by (actor) (rate(ray_slamuzero_frames_total{role="rollout_worker"}[1m]))']
    assert sorted(r["metric"]["actor"] for r in by_actor) == WORKERS
    shards = results['max by (actor) (ray_slamuzero_replay_size{role="replay_shard"})']
    assert sorted(r["metric"]["actor"] for r in shards) == SHARDS


# -- the Ray dashboard in a real browser ----------------------------------------------------------------
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1400,1000"]


def _browser():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (it is in the dev extra)")
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if binary is None or driver is None:
        pytest.skip("Debian's chromium and chromium-driver are not installed (apt-get install -y chromium "
                    "chromium-driver)")
    opts = webdriver.ChromeOptions()
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tempfile.mkdtemp(prefix='szchrome')}")
    opts.binary_location = binary
    return webdriver.Chrome(service=Service(driver), options=opts)


@pytest.mark.browser
def test_dashboard_asks_for_the_token_and_lists_the_runs_actors(smoke_run, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    from deploy.ray_init import find_token

    info, _, _ = smoke_run
    browser = _browser()
    try:
        wait = WebDriverWait(browser, 60)
        browser.get(info.dashboard_url)
        wait.until(ec.text_to_be_present_in_element((By.TAG_NAME, "body"), "Authentication Token Required"))
        box = wait.until(ec.element_to_be_clickable((By.CSS_SELECTOR, "input[type=password]")))
        box.send_keys(find_token())
        browser.find_element(By.XPATH, "//button[normalize-space()='Submit' or normalize-space()='SUBMIT']").click()
        wait.until_not(ec.text_to_be_present_in_element((By.TAG_NAME, "body"), "Authentication Token Required"))
        wait.until(ec.element_to_be_clickable((By.LINK_TEXT, "Actors"))).click()
        body = lambda _: browser.find_element(By.TAG_NAME, "body").text  # noqa: E731
        wait.until(lambda d: all(name in body(d) for name in ACTORS))
        browser.save_screenshot(str(tmp_path / "actors.png"))
        text = body(browser)
        assert all(name in text for name in ACTORS)
        assert "ALIVE" in text
    finally:
        browser.quit()
