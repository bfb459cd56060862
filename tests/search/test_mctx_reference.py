"""The search reproduces mctx v0.0.71 on ../shared/mcts/mctx_cases.npz, row for row."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.search import check_file, main
from tests.search.helpers import CASES_FILE

pytestmark = pytest.mark.skipif(not CASES_FILE.is_file(), reason="../shared/mcts/mctx_cases.npz absent")


@pytest.fixture(scope="module")
def report():
    rep, ok = check_file(CASES_FILE)
    return rep, ok


def test_all_sixteen_cases_present(report):
    rep, _ = report
    names = {
        f"{c}{m}_sims{s}"
        for c in ("muzero", "muzero_pbc25", "muzero_minmax", "gumbel")
        for m in ("", "_masked")
        for s in (30, 64)
    }
    assert set(rep["cases"]) == names


@pytest.mark.parametrize("metric", ["rows_equal_fraction", "actions_equal_fraction"])
def test_visit_counts_and_actions_exact(report, metric):
    rep, _ = report
    for name, entry in rep["cases"].items():
        if metric in entry:
            assert entry[metric] == 1.0, (name, entry)
    assert all("actions_equal_fraction" in e for n, e in rep["cases"].items() if n.startswith("gumbel"))


def test_weights_and_values_within_tolerance(report):
    rep, ok = report
    for name, entry in rep["cases"].items():
        assert entry["max_abs_weight_diff"] <= 1e-5, name
        assert entry["max_abs_value_diff"] <= 1e-4, name
        assert entry["max_abs_qvalue_diff"] <= 1e-4, name
    assert ok and rep["ok"]


def test_checker_exits_nonzero_on_a_mismatch(tmp_path, capsys):
    data = dict(np.load(CASES_FILE))
    counts = data["muzero_sims30_visit_counts"].copy()
    counts[3, [0, 1]] += [1, -1]  # same total, different distribution in one row
    data["muzero_sims30_visit_counts"] = counts
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    assert main(["check", str(bad)]) == 1
    out = capsys.readouterr().out
    assert '"rows_equal_fraction": 0.9375' in out
    assert main(["check", str(CASES_FILE)]) == 0


def test_checker_names_missing_arrays(tmp_path):
    bad = tmp_path / "partial.npz"
    np.savez(bad, W_emb=np.zeros((2, 2), np.float32))
    with pytest.raises(SystemExit, match="missing arrays"):
        check_file(bad)
    assert main(["check", str(tmp_path / "nope.npz")]) == 2
