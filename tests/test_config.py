"""The config machinery: typed loading, unknown keys rejected by name, overrides, docs on every field."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass
from typing import Literal

import pytest

from shared.config import (
    ConfigError,
    apply_overrides,
    field_doc,
    from_dict,
    load_yaml,
    to_dict,
    undocumented_fields,
)


@dataclass(frozen=True)
class Inner:
    capacity: int = field_doc(10, "Items kept.")
    alpha: float = field_doc(0.6, "Priority exponent.")
    backend: Literal["memory", "redis"] = field_doc("memory", "Where items live.")

    def __post_init__(self) -> None:
        if self.capacity <= 0:
            raise ConfigError(f"capacity must be positive, got {self.capacity}")


@dataclass(frozen=True)
class Outer:
    name: str = field_doc("run", "Run name.")
    sizes: tuple[int, ...] = field_doc((1, 2), "Some sizes.")
    inner: Inner = field_doc(Inner(), "The inner section.")
    seed: int | None = field_doc(None, "Optional seed.")


def test_defaults_and_nested_values():
    cfg = from_dict(Outer, {"inner": {"capacity": 5, "alpha": 1}, "sizes": [3, 4, 5]})
    assert cfg.inner.capacity == 5
    assert cfg.inner.alpha == 1.0 and isinstance(cfg.inner.alpha, float)
    assert cfg.sizes == (3, 4, 5)
    assert cfg.name == "run" and cfg.seed is None
    with pytest.raises(FrozenInstanceError):
        cfg.name = "x"  # type: ignore[misc]


def test_unknown_key_is_named_with_its_path():
    with pytest.raises(ConfigError, match=r"unknown config key 'inner\.capasity'"):
        from_dict(Outer, {"inner": {"capasity": 5}})
    with pytest.raises(ConfigError, match=r"unknown config key 'nmae'"):
        from_dict(Outer, {"nmae": "x"})


@pytest.mark.parametrize(
    "data, match",
    [
        ({"inner": {"capacity": "many"}}, r"inner\.capacity: expected an integer"),
        ({"inner": {"capacity": True}}, r"inner\.capacity: expected an integer"),
        ({"inner": {"backend": "disk"}}, r"inner\.backend: 'disk' is not one of"),
        ({"sizes": [1, "a"]}, r"sizes\[1\]: expected an integer"),
        ({"inner": {"capacity": -1}}, r"capacity must be positive"),
        ({"inner": 3}, r"inner: expected a mapping"),
    ],
)
def test_bad_values_are_named(data, match):
    with pytest.raises(ConfigError, match=match):
        from_dict(Outer, data)


def test_overrides_parse_yaml_values_and_reject_bad_forms():
    data = apply_overrides({"inner": {"capacity": 5}}, ["inner.capacity=7", "inner.alpha=0.5", "name=abc"])
    cfg = from_dict(Outer, data)
    assert (cfg.inner.capacity, cfg.inner.alpha, cfg.name) == (7, 0.5, "abc")
    with pytest.raises(ConfigError, match="key.sub=value"):
        apply_overrides({}, ["inner.capacity"])
    with pytest.raises(ConfigError, match="empty key"):
        apply_overrides({}, ["inner..capacity=3"])
    with pytest.raises(ConfigError, match="not a section"):
        apply_overrides({"name": "x"}, ["name.sub=3"])
    with pytest.raises(ConfigError, match=r"unknown config key 'inner\.nope'"):
        from_dict(Outer, apply_overrides({}, ["inner.nope=1"]))


def test_load_yaml_names_the_file(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("inner:\n  capacity: 3\n")
    assert load_yaml(Outer, path, ["seed=4"]).seed == 4
    path.write_text("inner: [unclosed\n")
    with pytest.raises(ConfigError, match="run.yaml: invalid YAML"):
        load_yaml(Outer, path)
    path.write_text("inner:\n  bogus: 1\n")
    with pytest.raises(ConfigError, match=r"run.yaml: unknown config key 'inner\.bogus'"):
        load_yaml(Outer, path)
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_yaml(Outer, tmp_path / "missing.yaml")


def test_round_trip_and_docs():
    cfg = from_dict(Outer, {"inner": {"capacity": 9}})
    assert from_dict(Outer, to_dict(cfg)) == cfg
    assert undocumented_fields(Outer) == []


def test_require_at_least_names_the_field():
    from shared.config import require_at_least

    require_at_least(Inner(capacity=3), "replay.", 1, "capacity")
    with pytest.raises(ConfigError, match=r"replay\.alpha: must be >= 1, got 0\.6"):
        require_at_least(Inner(capacity=3), "replay.", 1, "capacity", "alpha")
