"""Fixtures for the world-core tests: the path to the real data (skipped when absent), and the sensing path
(``kernel``: each test that takes it runs on the numpy path and on the compiled kernels)."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


@pytest.fixture
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip("../shared/data is absent")
    return DATA


@pytest.fixture(params=["numpy", "numba"])
def kernel(request):
    """Runs the test with the world's sensing on the numpy path, then on the numba kernels (which must load:
    numba is a dependency; shared/world/kernels.py)."""
    from shared.world import kernels

    with kernels.forced(request.param) as k:
        assert (k is None) == (request.param == "numpy")
        yield request.param
