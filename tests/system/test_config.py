import pytest

from deploy.config import TrainConfig, load_train_config
from shared.config import ConfigError, undocumented_fields

from .conftest import REPO


@pytest.mark.parametrize("name", ["smoke", "local", "paper"])
def test_shipped_configs_load(name):
    cfg = load_train_config(REPO / "configs" / f"{name}.yaml")
    layout = cfg.layout()
    assert layout.num_actions == cfg.goal.grid**2 == cfg.model.num_actions
    assert layout.tail >= cfg.learner.unroll_steps + cfg.learner.td_steps
    m = cfg.model.observation.map_size
    assert dict((n, s) for n, s, _ in layout.obs_shapes)["prev_map"] == (2, m, m)


def test_overrides_and_errors_name_the_key():
    cfg = load_train_config(
        REPO / "configs" / "smoke.yaml", ["actors.num_workers=3", "run.learner.publish_every=7"]
    )
    assert cfg.actors.num_workers == 3 and cfg.run.learner.publish_every == 7
    with pytest.raises(ConfigError, match=r"unknown config key 'actors\.num_wrokers'"):
        load_train_config(REPO / "configs" / "smoke.yaml", ["actors.num_wrokers=3"])
    with pytest.raises(ConfigError, match=r"actors\.num_workers"):
        load_train_config(REPO / "configs" / "smoke.yaml", ["actors.num_workers=0"])
    with pytest.raises(ConfigError, match=r"run\.learner\.device"):
        load_train_config(None, ["run.learner.device=tpu"])
    with pytest.raises(ConfigError, match=r"replay\.num_shards"):
        load_train_config(None, ["replay.num_shards=zero"])
    with pytest.raises(ConfigError, match=r"model\.num_actions"):
        load_train_config(None, ["goal.grid=4"])  # model still has 64 actions
    with pytest.raises(ConfigError, match=r"actors\.planning_map"):
        load_train_config(None, ["model.kind=muzero", "actors.planning_map=slam"])


def test_every_field_documented():
    assert undocumented_fields(TrainConfig) == []
