from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def smoke_overrides(tmp_path):
    """configs/smoke.yaml made smaller still for tests: short episodes, few steps, run dir in tmp."""
    return [
        f"run.run_dir={tmp_path / 'run'}",
        "world.max_steps=60",
        "actors.decisions_per_call=2",
        "run.report_every_s=0.5",
    ]
