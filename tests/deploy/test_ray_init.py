"""deploy.ray_init without a cluster: token lookup, auth mode for joining, loopback handling, bad input."""

from __future__ import annotations

import os

import pytest

from deploy import ray_init
from deploy.ray_init import RayConnectError, RayInfo, connect, find_token, is_loopback

AUTH_VARS = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")


@pytest.fixture
def clean_auth(monkeypatch, tmp_path):
    for var in AUTH_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(ray_init, "_refresh_ray_auth_config", lambda: None)
    return tmp_path


@pytest.fixture(autouse=True)
def _auth_env_restored():
    """Puts RAY_AUTH_MODE back as it was: the code under test sets it, and a mode left behind makes a
    later cluster in this process start with a driver whose cached config disagrees."""
    before = os.environ.get("RAY_AUTH_MODE")
    yield
    if before is None:
        os.environ.pop("RAY_AUTH_MODE", None)
    else:
        os.environ["RAY_AUTH_MODE"] = before


def test_token_sources_follow_rays_order(clean_auth, monkeypatch):
    assert find_token() is None
    (clean_auth / ".ray").mkdir()
    (clean_auth / ".ray" / "auth_token").write_text("home-token\n")
    assert find_token() == "home-token"
    other = clean_auth / "tok"
    other.write_text("path-token")
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(other))
    assert find_token() == "path-token"
    monkeypatch.setenv("RAY_AUTH_TOKEN", " env-token ")
    assert find_token() == "env-token"


def test_joining_turns_token_auth_on_only_when_a_token_exists(clean_auth, monkeypatch):
    assert ray_init._auth_for_join() == "disabled"
    assert "RAY_AUTH_MODE" not in os.environ
    monkeypatch.setenv("RAY_AUTH_TOKEN", "t0k3n")
    assert ray_init._auth_for_join() == "token"
    assert os.environ["RAY_AUTH_MODE"] == "token"
    # Not monkeypatch.setenv: it would record (and restore) the "token" our code just set.
    os.environ["RAY_AUTH_MODE"] = "disabled"  # an explicit opt-out is respected
    assert ray_init._auth_for_join() == "disabled"


def test_local_auth_is_token_unless_explicitly_disabled(clean_auth, monkeypatch, caplog):
    assert ray_init._auth_for_local() == "token"
    os.environ["RAY_AUTH_MODE"] = "disabled"  # _auth_env_restored removes it afterwards
    assert ray_init._auth_for_local() == "disabled"
    assert "token auth is OFF" in caplog.text


@pytest.mark.parametrize(
    "host,expected",
    [("127.0.0.1", True), ("127.0.1.1", True), ("localhost", True), ("::1", True), ("[::1]", True),
     ("10.0.0.5", False), ("0.0.0.0", False), ("ray-head", False)],
)
def test_is_loopback(host, expected):
    assert is_loopback(host) is expected


def test_split_host():
    assert ray_init._split_host("127.0.0.1:6379") == "127.0.0.1"
    assert ray_init._split_host("ray://head:10001") == "head"
    assert ray_init._split_host("[::1]:6379") == "::1"


def test_loopback_switch_is_undone(monkeypatch):
    from ray._private import ray_constants

    monkeypatch.delenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", raising=False)
    before = ray_constants.ENABLE_RAY_CLUSTER
    ray_init._keep_loopback()
    ray_init._keep_loopback()  # idempotent: the first saved state is what comes back
    assert os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] == "0"
    assert ray_constants.ENABLE_RAY_CLUSTER is False
    ray_init._restore_loopback()
    assert "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER" not in os.environ
    assert ray_constants.ENABLE_RAY_CLUSTER is before


def test_bad_join_arguments_fail_before_touching_ray(monkeypatch):
    import ray

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda *a, **k: pytest.fail("ray.init must not be called"))
    with pytest.raises(RayConnectError, match="cannot be set when joining 10.0.0.5:6379"):
        connect("10.0.0.5:6379", num_cpus=4)
    with pytest.raises(RayConnectError, match="must be host:port"):
        connect("headnode")
    with pytest.raises(RayConnectError, match="num_cpus must be >= 1"):
        connect(num_cpus=0)
    monkeypatch.setenv("SLAMUZERO_METRICS_EXPORT_PORT", "eighty")
    with pytest.raises(RayConnectError, match="SLAMUZERO_METRICS_EXPORT_PORT='eighty'"):
        connect()


def test_local_start_passes_loopback_and_metrics_port_to_ray(monkeypatch, clean_auth):
    import ray

    seen = {}

    class Ctx:
        dashboard_url = "127.0.0.1:8266"
        address_info = {"address": "127.0.0.1:41000", "node_ip_address": "127.0.0.1",
                        "session_dir": "/tmp/ray/session_x", "metrics_export_port": 9100}

    def fake_init(**kw):
        seen.update(kw)
        return Ctx()

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", fake_init)
    monkeypatch.setattr(ray_init, "_keep_loopback", lambda: seen.setdefault("loopback", True))
    monkeypatch.setenv("SLAMUZERO_METRICS_EXPORT_PORT", "9100")
    info = connect(num_cpus=2, namespace="t")
    ray_init._current = None
    assert seen["address"] == "local" and seen["_node_ip_address"] == "127.0.0.1"
    assert seen["dashboard_host"] == "127.0.0.1" and seen["dashboard_port"] == 8265
    assert seen["_metrics_export_port"] == 9100 and seen["namespace"] == "t" and seen["loopback"]
    assert info == RayInfo("127.0.0.1:41000", "http://127.0.0.1:8266", True, "127.0.0.1",
                           "/tmp/ray/session_x", 9100, "token")
    assert info.prometheus_sd_file == "/tmp/ray/session_x/prom_metrics_service_discovery.json"


def test_auto_address_keeps_a_loopback_head_on_loopback(monkeypatch, clean_auth):
    import ray

    seen = {}

    def fake_init(**kw):
        seen.update(kw)
        raise ConnectionError("no cluster here")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", fake_init)
    monkeypatch.setattr(ray_init, "_keep_loopback", lambda: seen.setdefault("loopback", True))
    monkeypatch.setattr(ray_init, "_restore_loopback", lambda: None)
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:6379")
    with pytest.raises(RayConnectError, match="could not join the Ray cluster at auto: no cluster here"):
        connect("auto")
    assert seen == {"loopback": True, "address": "auto", "namespace": "slamuzero", "log_to_driver": True}
    seen.clear()
    monkeypatch.setenv("RAY_ADDRESS", "10.1.2.3:6379")
    with pytest.raises(RayConnectError):
        connect("auto")
    assert "loopback" not in seen and seen["address"] == "auto"
