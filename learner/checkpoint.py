"""Atomic, verified learner checkpoints that are loaded without unpickling arbitrary objects.

A checkpoint is ``ckpt-<step:09d>.pt`` (``torch.save`` of a dict of tensors, numbers, strings, lists
and dicts) plus a sidecar ``ckpt-<step:09d>.json`` with its size and SHA-256. Both are written to a
temporary name, fsynced and moved into place with ``os.replace``, the payload first, so a crash at any
moment leaves either the old set or the new one. Loading checks size and hash before ``torch.load(...,
weights_only=True)``: a truncated or corrupt file raises :class:`CheckpointError` naming the file, and
:func:`load_latest` falls back to the older checkpoint (the last ``keep`` are kept)::

    path = save_checkpoint(run_dir, state, step=1200, keep=2)
    state, path = load_latest(run_dir)        # newest one that verifies
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import re
import threading
from pathlib import Path
from typing import Any

import numpy as np
import torch

from shared.process import pid_alive

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1
_NAME = re.compile(r"^ckpt-(\d{9})\.pt$")
# One writer at a time per process: the learner actor runs its methods in threads (train's periodic checkpoint
# next to a driver's save or close), and a temporary file is named by the process only, so the torn-write
# cleanup of one save would delete another thread's write in flight (seen once in CI: FileNotFoundError).
_LOCK = threading.RLock()


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, truncated, corrupt or of an unknown format; the message names it."""


def _to_torch(obj: Any) -> Any:
    """numpy arrays become tensors so that ``weights_only`` loading accepts the payload."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: _to_torch(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_torch(v) for v in obj)
    return obj


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def checkpoint_path(run_dir: str | Path, step: int) -> Path:
    return Path(run_dir) / "checkpoints" / f"ckpt-{step:09d}.pt"


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Checkpoint payloads in ``run_dir/checkpoints``, oldest first."""
    d = Path(run_dir) / "checkpoints"
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if _NAME.match(p.name))


def save_checkpoint(run_dir: str | Path, state: dict[str, Any], step: int, keep: int = 2) -> Path:
    """Writes ``state`` as the checkpoint of ``step`` atomically; prunes all but the newest ``keep``."""
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    path = checkpoint_path(run_dir, step)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "step": int(step), **_to_torch(state)}, buf)
    data = buf.getvalue()
    meta = {
        "format": CHECKPOINT_FORMAT,
        "step": int(step),
        "bytes": len(data),
        "sha256": hashlib.sha256(data).hexdigest(),
    }
    with _LOCK:
        _write_atomic(path, data)
        _write_atomic(path.with_suffix(".json"), json.dumps(meta).encode())
        for old in list_checkpoints(run_dir)[:-keep]:
            old.unlink(missing_ok=True)
            old.with_suffix(".json").unlink(missing_ok=True)
        remove_torn_writes(run_dir)
    return path


def remove_torn_writes(run_dir: str | Path) -> list[Path]:
    """Deletes temporary files of writes that a killed learner never finished (``.ckpt-*.tmp<pid>``) — never a
    finished checkpoint — unless their writer is still alive; returns what it removed."""
    d = Path(run_dir) / "checkpoints"
    removed: list[Path] = []
    if not d.is_dir():
        return removed
    with _LOCK:  # this process's own temporary files are then never in flight
        for p in d.glob(".ckpt-*.tmp*"):
            pid = p.name.rsplit(".tmp", 1)[-1]
            if pid.isdigit() and int(pid) != os.getpid() and pid_alive(int(pid)):
                continue  # another learner is writing it right now
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
    """Loads and verifies one checkpoint; raises :class:`CheckpointError` naming the file on any problem."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint: {exc.strerror or exc}") from exc
    side = path.with_suffix(".json")
    if side.exists():
        try:
            meta = json.loads(side.read_text())
            size, digest = int(meta["bytes"]), str(meta["sha256"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CheckpointError(f"{side}: unreadable checkpoint manifest: {exc}") from exc
        if len(data) != size:
            raise CheckpointError(f"{path}: truncated checkpoint ({len(data)} of {size} bytes)")
        if hashlib.sha256(data).hexdigest() != digest:
            raise CheckpointError(f"{path}: corrupt checkpoint (SHA-256 does not match {side.name})")
    try:
        state = torch.load(io.BytesIO(data), map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises RuntimeError/UnpicklingError/EOFError for damaged archives
        raise CheckpointError(f"{path}: not a loadable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: unknown checkpoint format {getattr(state, 'get', lambda k: None)('format')!r}"
        )
    return state


def resolve_checkpoint(path_or_run_dir: str | Path) -> Path:
    """A checkpoint file as given, or the newest checkpoint of a run directory."""
    p = Path(path_or_run_dir)
    if p.is_dir():
        found = list_checkpoints(p)
        if not found:
            raise CheckpointError(f"{p}: no checkpoints in {p / 'checkpoints'}")
        return found[-1]
    if not p.exists():
        raise CheckpointError(f"{p}: no such checkpoint file or run directory")
    return p


def load_latest(run_dir: str | Path, map_location: str = "cpu") -> tuple[dict[str, Any], Path]:
    """The newest checkpoint of ``run_dir`` that verifies, skipping (and logging) damaged newer ones."""
    found = list_checkpoints(run_dir)
    if not found:
        raise CheckpointError(f"{run_dir}: no checkpoints in {Path(run_dir) / 'checkpoints'}")
    errors = []
    for path in reversed(found):
        try:
            return load_checkpoint(path, map_location), path
        except CheckpointError as exc:
            log.error("skipping damaged checkpoint: %s", exc)
            errors.append(str(exc))
    raise CheckpointError(f"{run_dir}: every checkpoint is damaged: " + "; ".join(errors))
