"""Project-level promises: the README's commands are what CI runs, and every config field is documented."""

from __future__ import annotations

import dataclasses
import importlib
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
    "shared.search.config",
    "shared.networks.config",
    "learner.config",
    "replay.config",
    "actors.config",
    "deploy.config",
]


@pytest.mark.parametrize("module_name", CONFIG_MODULES)
def test_every_config_field_has_a_doc(module_name):
    module = importlib.import_module(module_name)
    classes = [
        obj
        for obj in vars(module).values()
        if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == module_name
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
