import json
from fractions import Fraction

import numpy as np
import pytest
import torch

from learner.checkpoint import (
    CheckpointError,
    list_checkpoints,
    load_checkpoint,
    load_latest,
    resolve_checkpoint,
    save_checkpoint,
)


def _state(step: int) -> dict:
    return {
        "trainer": {"w": torch.arange(4.0) * step, "np": np.full(3, step, np.float32)},
        "version": step // 2,
        "config": {"run": {"seed": 1}, "names": ["a", "b"]},
    }


def test_round_trip_and_pruning(tmp_path):
    for step in (10, 20, 30):
        save_checkpoint(tmp_path, _state(step), step, keep=2)
    paths = list_checkpoints(tmp_path)
    assert [p.name for p in paths] == ["ckpt-000000020.pt", "ckpt-000000030.pt"]
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == [
        "ckpt-000000020.json",
        "ckpt-000000020.pt",
        "ckpt-000000030.json",
        "ckpt-000000030.pt",
    ]
    state = load_checkpoint(paths[-1])
    assert state["step"] == 30 and state["version"] == 15
    assert torch.equal(state["trainer"]["w"], torch.arange(4.0) * 30)
    # numpy arrays are stored as tensors so that weights_only loading accepts them
    assert torch.equal(state["trainer"]["np"], torch.full((3,), 30.0))
    assert state["config"] == {"run": {"seed": 1}, "names": ["a", "b"]}
    assert resolve_checkpoint(tmp_path) == paths[-1]


def test_truncated_checkpoint_is_named_and_older_one_loads(tmp_path):
    save_checkpoint(tmp_path, _state(1), 1)
    newest = save_checkpoint(tmp_path, _state(2), 2)
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"ckpt-000000002\.pt: truncated checkpoint"):
        load_checkpoint(newest)
    state, path = load_latest(tmp_path)
    assert path.name == "ckpt-000000001.pt" and state["step"] == 1


def test_corrupt_bytes_detected(tmp_path):
    path = save_checkpoint(tmp_path, _state(3), 3)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupt checkpoint"):
        load_checkpoint(path)
    # without a manifest, torch's own archive check still gives a named error for a truncated file
    path.with_suffix(".json").unlink()
    path.write_bytes(bytes(data[:100]))
    with pytest.raises(CheckpointError, match=r"ckpt-000000003\.pt: not a loadable checkpoint"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="every checkpoint is damaged"):
        load_latest(tmp_path)


def test_pickled_objects_are_refused(tmp_path):
    path = tmp_path / "checkpoints" / "ckpt-000000005.pt"
    path.parent.mkdir(parents=True)
    torch.save({"format": 1, "obj": Fraction(1, 3)}, path)  # any pickled class
    with pytest.raises(CheckpointError, match="not a loadable checkpoint"):
        load_checkpoint(path)


def test_missing_and_manifest_errors(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoints"):
        load_latest(tmp_path)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        resolve_checkpoint(tmp_path / "nope.pt")
    path = save_checkpoint(tmp_path, _state(4), 4)
    path.with_suffix(".json").write_text("{not json")
    with pytest.raises(CheckpointError, match="manifest"):
        load_checkpoint(path)
    path.with_suffix(".json").write_text(json.dumps({"bytes": 1}))
    with pytest.raises(CheckpointError, match="manifest"):
        load_checkpoint(path)


def test_torn_checkpoint_writes_of_a_killed_learner_are_removed(tmp_path):
    """A learner killed mid-write leaves .ckpt-*.tmp<pid>; the next save or restore removes it, never a
    finished checkpoint, and never a file whose writer is still alive."""
    import os

    from learner.checkpoint import list_checkpoints, remove_torn_writes, save_checkpoint

    save_checkpoint(tmp_path, {"x": 1}, 5)
    d = tmp_path / "checkpoints"
    dead = d / ".ckpt-000000010.pt.tmp999999"  # no such process
    alive = d / f".ckpt-000000010.pt.tmp{os.getppid()}"
    dead.write_bytes(b"torn")
    alive.write_bytes(b"in progress")
    assert remove_torn_writes(tmp_path) == [dead]
    assert alive.exists() and [p.name for p in list_checkpoints(tmp_path)] == ["ckpt-000000005.pt"]


def test_saves_from_threads_of_one_learner_never_delete_each_other_s_writes(tmp_path):
    """The learner actor runs methods in threads (train's periodic checkpoint beside a driver's save or close):
    one save's torn-write cleanup once removed another's temporary file in flight (FileNotFoundError in CI)."""
    import threading

    state = {"w": torch.zeros(20_000), "step": 0}
    errors: list[BaseException] = []

    def writer(k: int) -> None:
        try:
            for i in range(15):
                save_checkpoint(tmp_path, state, step=i % 3 + 10 * (k % 2), keep=2)
        except BaseException as exc:  # noqa: BLE001 (the test reports whatever a thread raised)
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    state_back, path = load_latest(tmp_path)
    assert torch.equal(state_back["w"], state["w"])
    assert not list((tmp_path / "checkpoints").glob(".ckpt-*.tmp*"))
