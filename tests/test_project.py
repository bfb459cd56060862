"""Project-level promises: the README's commands are what CI runs, and every config field is documented."""

from __future__ import annotations

import dataclasses
import importlib
import json
import re
from pathlib import Path

import pytest

from shared.config import undocumented_fields

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```(?:bash|sh)\n(.*?)```", text, flags=re.S)
    return [line.strip() for block in blocks for line in block.splitlines() if line.strip()]


def test_ci_runs_exactly_the_readme_commands():
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    commands = _readme_commands()
    setup = next(c for c in commands if c.startswith("python3 -m venv"))
    test = next(c for c in commands if "pytest" in c)
    assert setup in ci, "the README's set-up command is not what .ci/run runs"
    assert test in ci, "the README's test command is not what .ci/run runs"


CONFIG_MODULES = [
    "shared.world.config",
    "shared.world.goal_config",
    "shared.world.planner_config",
    "shared.world.goal_gain",
    "actors.branch_value",
    "shared.world.baselines",
    "shared.world.lowlevel",
    "shared.world.lowlevel_baselines",
    "shared.world.procedural",
    "shared.search.config",
    "shared.networks.config",
    "shared.networks.ppo_net",
    "learner.config",
    "learner.reanalyse_config",
    "learner.worker",
    "learner.ppo.config",
    "replay.config",
    "actors.config",
    "deploy.config",
    "deploy.commands.baseline",
]


def test_every_module_with_a_config_class_is_checked_for_docs():
    found = set()
    for package in ("shared", "learner", "replay", "actors", "deploy"):
        for path in (ROOT / package).rglob("*.py"):
            if re.search(r"^class \w+Config\b", path.read_text(), re.MULTILINE):
                found.add(".".join(path.relative_to(ROOT).with_suffix("").parts))
    assert sorted(found - set(CONFIG_MODULES)) == []


@pytest.mark.parametrize("module_name", CONFIG_MODULES)
def test_every_config_field_has_a_doc(module_name):
    module = importlib.import_module(module_name)
    classes = [
        obj
        for obj in vars(module).values()
        if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == module_name
        and obj.__name__.endswith("Config")  # (plain records such as PlanStep live beside some configs)
    ]
    assert classes, f"{module_name} defines no config dataclass"
    missing = [name for cls in classes for name in undocumented_fields(cls)]
    assert missing == []
    for cls in classes:
        assert cls.__dataclass_params__.frozen, f"{cls.__name__} must be frozen"


def test_ray_is_pinned_to_the_version_the_cluster_files_name():
    # A clean install once took a newer Ray patch release than the images: the pin prevents that.
    import tomllib

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (ray_dep,) = [d for d in deps if re.match(r"ray\b", d)]
    pinned = re.fullmatch(r"ray\[default\]==([0-9.]+)", ray_dep)
    assert pinned, f"ray must be pinned exactly, got {ray_dep!r}"
    for f in ("deploy/kuberay/raycluster.yaml", "deploy/kuberay/rayjob.yaml"):
        assert re.search(rf'rayVersion: "?{re.escape(pinned.group(1))}"?\s', (ROOT / f).read_text()), f


def _lock_tool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("lock_tool", ROOT / "requirements" / "lock.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_locks_agree_with_pyproject_and_this_environment_was_installed_from_them():
    """Every direct dependency (and each extra's) is locked at a version pyproject accepts, nothing CUDA is
    locked, and what slamuzero[dev] needs here is installed at exactly the locked versions. Fails after a
    pyproject change until `bash requirements/refresh.sh` and a reinstall."""
    lock = _lock_tool()
    assert lock.problems() == []
    main = lock.read_lock(lock.MAIN_LOCK)
    from packaging.version import Version

    assert main["torch"] == "2.13.0+cpu"
    assert Version(main["opentelemetry-exporter-prometheus"]) >= Version("0.46b0")  # no unit in metric names
    assert {"jax", "mctx"} <= set(lock.read_lock(lock.BENCH_LOCK))


def test_the_lock_check_catches_drift(tmp_path, monkeypatch):
    lock = _lock_tool()
    main, bench = lock.read_lock(lock.MAIN_LOCK), lock.read_lock(lock.BENCH_LOCK)
    assert lock.direct_problems({k: v for k, v in main.items() if k != "tqdm"}, bench) == [
        "tqdm>=4.66 is not in lock.txt"
    ]
    old_ray = {**main, "ray": "2.59.0"}
    assert lock.direct_problems(old_ray, bench) == [
        "lock.txt has ray==2.59.0, which does not satisfy pyproject's ray[default]==2.60.0"
    ]
    assert "a CUDA package" in " ".join(lock.direct_problems({**main, "nvidia-cublas": "13.1"}, bench))
    assert "not the CPU build" in " ".join(lock.direct_problems({**main, "torch": "2.13.0"}, bench))
    # a package the environment needs but the lock lacks, and one installed at another version
    closure = lock.closure_problems({k: v for k, v in main.items() if k != "pyarrow"})
    assert "pyarrow>=15 is not in lock.txt" in closure
    assert any("is installed but lock.txt pins 0.0.1" in p for p in lock.closure_problems({**main, "six": "0.0.1"}))
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"install": [
        {"metadata": {"name": "slamuzero", "version": "0.1.0"}},
        {"metadata": {"name": "Six", "version": "1.0"}},
        {"metadata": {"name": "brand_new", "version": "2.0"}},
    ]}))
    assert lock.compare(report, [lock.MAIN_LOCK]) == [
        "the resolution needs brand-new==2.0, which the locks do not name",
        f"the resolution picked six==1.0, the locks pin {main['six']}",
    ]


# Model presets that a train config of the same name repeats (its model: and learner: sections).
PAIRED_PRESETS = sorted(
    p.stem for p in (ROOT / "configs" / "model").glob("*.yaml") if (ROOT / "configs" / p.name).exists()
)


@pytest.mark.parametrize("preset", PAIRED_PRESETS)
def test_a_train_config_and_the_model_preset_of_its_name_agree(preset):
    """configs/paper.yaml and configs/model/paper.yaml once drifted apart (learner.min_lr_ratio)."""
    from deploy.config import load_train_config
    from learner.config import load_preset

    cfg = load_train_config(ROOT / "configs" / f"{preset}.yaml")
    model, learner = load_preset(preset)
    assert cfg.model == model
    assert cfg.learner == learner
    assert "paper" in PAIRED_PRESETS
