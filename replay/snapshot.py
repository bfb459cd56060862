"""Replay snapshots on disk: verified, atomic, and never unpickled.

A snapshot is a directory, by convention ``<run>/checkpoints/replay-<step:09d>/`` next to the learner
checkpoint of the same step::

    replay.json                     the client's manifest: shard count, mode, each shard manifest's SHA-256
    shard-<j>.json                  a shard's manifest: config it was taken with, counters, sampler RNG,
                                    rate-limiter counts, and {file: {bytes, sha256}} of its other files
    shard-<j>.index.npz             the sampling index (slots, FIFO, priorities) or the on_policy queue;
                                    numpy arrays only, loaded with allow_pickle=False
    shard-<j>.chunk-<c:07d>.arrow   Arrow IPC file (seq int64, blob large_binary): the segment blobs with
                                    seq in [c * CHUNK, (c + 1) * CHUNK)

Every file is written to a temporary name, fsynced and renamed; the client builds the whole directory
under a temporary name and renames it last, so a crash leaves the previous snapshot or the new one.
Each JSON manifest carries the SHA-256 of its own body. Blobs never change once stored, so a chunk
whose seq range was complete in the previous snapshot is hard-linked instead of rewritten: a
snapshot costs the segments inserted since the last one plus the index. Every problem on reading
raises :class:`SnapshotError` naming the file::

    write_atomic(path, data)                 # -> sha256
    body = read_manifest(path)               # verified JSON body
    data = read_verified(path, entry)        # bytes whose size and hash match the manifest entry
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from shared.process import pid_alive

SNAPSHOT_FORMAT = 1
CHUNK = 64  # segments per blob file
_DIR = re.compile(r"^replay-(\d{9})$")
_SCHEMA = pa.schema([("seq", pa.int64()), ("blob", pa.large_binary())])


class SnapshotError(RuntimeError):
    """A replay snapshot is missing, damaged or does not match this replay; the message names the file."""


# -- files ---------------------------------------------------------------------------------------------
def fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes) -> str:
    """Writes ``data`` to ``path`` via a fsynced temporary file and a rename; returns its SHA-256."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return hashlib.sha256(data).hexdigest()


def read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise SnapshotError(f"{path}: cannot read replay snapshot file: {exc.strerror or exc}") from exc


def read_verified(path: Path, entry: Mapping[str, Any]) -> bytes:
    """The file's bytes, after checking size and SHA-256 against its manifest entry."""
    data = read_bytes(path)
    if len(data) != int(entry["bytes"]):
        raise SnapshotError(f"{path}: truncated replay snapshot file ({len(data)} of {entry['bytes']} bytes)")
    if hashlib.sha256(data).hexdigest() != entry["sha256"]:
        raise SnapshotError(f"{path}: corrupt replay snapshot file (SHA-256 does not match its manifest)")
    return data


def manifest_bytes(body: Mapping[str, Any]) -> bytes:
    """A self-verifying manifest: the body and the SHA-256 of its canonical JSON."""
    canon = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return json.dumps({"sha256": hashlib.sha256(canon.encode()).hexdigest(), "body": body}, sort_keys=True).encode()


def read_manifest(path: Path, sha256: str | None = None) -> dict[str, Any]:
    """The verified body of a manifest (and, with ``sha256``, the file's own hash must match)."""
    data = read_bytes(path)
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise SnapshotError(f"{path}: manifest does not match the SHA-256 recorded in replay.json")
    try:
        doc = json.loads(data)
        body, digest = doc["body"], doc["sha256"]
    except (ValueError, KeyError, TypeError) as exc:
        raise SnapshotError(f"{path}: unreadable replay snapshot manifest ({exc})") from exc
    canon = json.dumps(body, sort_keys=True, separators=(",", ":"))
    if hashlib.sha256(canon.encode()).hexdigest() != digest:
        raise SnapshotError(f"{path}: corrupt replay snapshot manifest (its SHA-256 does not match)")
    if body.get("format") != SNAPSHOT_FORMAT:
        raise SnapshotError(f"{path}: unknown replay snapshot format {body.get('format')!r}")
    return body


# -- contents ------------------------------------------------------------------------------------------
def chunk_bytes(seqs: Sequence[int], blobs: Sequence[bytes]) -> bytes:
    """One Arrow IPC file holding (seq, blob) rows."""
    table = pa.table({"seq": pa.array(seqs, pa.int64()), "blob": pa.array(blobs, pa.large_binary())}, schema=_SCHEMA)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_file(sink, _SCHEMA) as writer:
        writer.write_table(table)
    return sink.getvalue().to_pybytes()


def read_chunk(path: Path, data: bytes) -> dict[int, bytes]:
    try:
        table = pa.ipc.open_file(pa.BufferReader(data)).read_all()
        if not table.schema.equals(_SCHEMA):
            raise ValueError(f"schema {table.schema} != {_SCHEMA}")
        seqs = table.column("seq").to_pylist()
        blobs = table.column("blob").to_pylist()
    except (pa.ArrowException, ValueError) as exc:
        raise SnapshotError(f"{path}: not a replay blob chunk ({exc})") from exc
    return dict(zip(seqs, blobs))


def npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def read_npz(path: Path, data: bytes) -> dict[str, np.ndarray]:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError) as exc:
        raise SnapshotError(f"{path}: not a replay index (npz without pickles): {exc}") from exc


def chunk_name(shard_id: int, chunk: int) -> str:
    return f"shard-{shard_id}.chunk-{chunk:07d}.arrow"


def write_chunks(
    directory: Path,
    shard_id: int,
    blobs: Mapping[int, bytes],
    next_seq: int,
    previous: Mapping[str, dict[str, Any]],
) -> dict[str, dict[str, Any]]:
    """Writes (or hard-links from ``previous``) the chunks holding ``blobs``; returns {name: entry}.

    An entry is {bytes, sha256, complete, path}; ``complete`` chunks (every seq of the range already
    inserted) never change again, so the next snapshot links them.
    """
    by_chunk: dict[int, list[int]] = {}
    for seq in sorted(blobs):
        by_chunk.setdefault(seq // CHUNK, []).append(seq)
    out: dict[str, dict[str, Any]] = {}
    for c, seqs in by_chunk.items():
        name = chunk_name(shard_id, c)
        target = directory / name
        old = previous.get(name)
        if old is not None and old["complete"] and _link(Path(old["path"]), target, int(old["bytes"])):
            out[name] = {**old, "path": str(target)}
            continue
        sha = write_atomic(target, chunk_bytes(seqs, [blobs[s] for s in seqs]))
        out[name] = {
            "bytes": target.stat().st_size,
            "sha256": sha,
            "complete": (c + 1) * CHUNK <= next_seq,
            "path": str(target),
        }
    return out


def _link(source: Path, target: Path, nbytes: int) -> bool:
    """Hard-links an unchanged chunk of the previous snapshot (copies across file systems)."""
    try:
        if source.stat().st_size != nbytes:
            return False
        target.unlink(missing_ok=True)
        try:
            os.link(source, target)
        except OSError:
            shutil.copyfile(source, target)
        return True
    except OSError:
        return False


# -- directories ---------------------------------------------------------------------------------------
def snapshot_dir(checkpoints_dir: str | Path, step: int) -> Path:
    return Path(checkpoints_dir) / f"replay-{int(step):09d}"


def list_snapshots(checkpoints_dir: str | Path) -> list[tuple[int, Path]]:
    """Committed snapshot directories (step, path), oldest first."""
    d = Path(checkpoints_dir)
    if not d.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in d.iterdir() if p.is_dir() and (m := _DIR.match(p.name))]
    return sorted(found)


def latest_snapshot(checkpoints_dir: str | Path, max_step: int | None = None) -> tuple[int, Path] | None:
    """The newest committed snapshot at or before ``max_step``."""
    found = [(s, p) for s, p in list_snapshots(checkpoints_dir) if max_step is None or s <= max_step]
    return found[-1] if found else None


def prune_snapshots(checkpoints_dir: str | Path, keep_steps: Iterable[int]) -> list[Path]:
    """Deletes snapshots whose step is not in ``keep_steps`` (and leftovers of interrupted snapshots)."""
    keep = set(int(s) for s in keep_steps)
    removed = []
    for step, path in list_snapshots(checkpoints_dir):
        if step not in keep:
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    d = Path(checkpoints_dir)
    for tmp in d.glob(".replay-*") if d.is_dir() else []:  # .replay-<step>.tmp<pid> / .old<pid>
        pid = re.sub(r"^.*\.(tmp|old)", "", tmp.name)
        if not (pid.isdigit() and pid_alive(int(pid))):
            shutil.rmtree(tmp, ignore_errors=True)
            removed.append(tmp)
    return removed


def begin_snapshot(final: Path) -> Path:
    """A fresh temporary directory beside ``final`` to build the snapshot in."""
    tmp = final.with_name(f".{final.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    return tmp


def commit_snapshot(tmp: Path, final: Path) -> None:
    """Moves the finished snapshot into place (replacing one of the same step) and syncs the parent."""
    fsync_dir(tmp)
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old{os.getpid()}")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(final, old)
    os.replace(tmp, final)
    fsync_dir(final.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
