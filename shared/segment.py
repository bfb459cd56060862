"""The segment codec: a segment (dict of arrays + scalar metadata) <-> Arrow IPC bytes.

One segment is one Arrow record batch with a single row. Each array is a column of type
``fixed_size_list<primitive>`` holding the flattened array, so decoding is a buffer view plus a
reshape (zero-copy unless the stream is compressed). The schema metadata carries the versioned
layout: ``slamuzero.version``, ``slamuzero.fields`` (JSON: name -> [dtype, shape]) and
``slamuzero.meta`` (JSON of the scalar metadata of ``shared.types.SEGMENT_METADATA_FIELDS``)::

    blob = encode_segment(segment, compression="lz4")      # worker side
    seg = decode_segment(blob, layout=layout)              # shard side: validates, raises SegmentError
    seg["true_map"].shape, seg["episode_start"]            # arrays and metadata in one dict

Booleans travel as uint8 (Arrow packs bools into bits, which would force a copy) and come back
as ``np.bool_`` views.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa

from shared.types import SEGMENT_METADATA_FIELDS, SEGMENT_SCHEMA_VERSION, SegmentLayout

COMPRESSIONS = (None, "lz4", "zstd")
_KEY_VERSION = b"slamuzero.version"
_KEY_FIELDS = b"slamuzero.fields"
_KEY_META = b"slamuzero.meta"
_ARROW_TYPES = {
    np.dtype(np.uint8): pa.uint8(),
    np.dtype(np.int8): pa.int8(),
    np.dtype(np.int16): pa.int16(),
    np.dtype(np.int32): pa.int32(),
    np.dtype(np.int64): pa.int64(),
    np.dtype(np.uint16): pa.uint16(),
    np.dtype(np.uint32): pa.uint32(),
    np.dtype(np.float16): pa.float16(),
    np.dtype(np.float32): pa.float32(),
    np.dtype(np.float64): pa.float64(),
    np.dtype(np.bool_): pa.uint8(),
}


class SegmentError(ValueError):
    """A segment failed validation; ``field`` names the offending field (or ``<bytes>``/``<schema>``)."""

    def __init__(self, field: str, message: str):
        super().__init__(f"segment field '{field}': {message}")
        self.field = field


def split_segment(segment: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Separates a segment dict into its arrays and its scalar metadata (keys of SEGMENT_METADATA_FIELDS)."""
    arrays, meta = {}, {}
    for name, value in segment.items():
        if name in SEGMENT_METADATA_FIELDS:
            meta[name] = value
        else:
            arrays[name] = value
    return arrays, meta


def _check_meta(meta: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for name, value in meta.items():
        kind = SEGMENT_METADATA_FIELDS.get(name)
        if kind is None:
            raise SegmentError(name, f"unknown metadata field (known: {sorted(SEGMENT_METADATA_FIELDS)})")
        if isinstance(value, np.generic):
            value = value.item()
        if kind is bool and not isinstance(value, bool):
            raise SegmentError(name, f"expected a bool, got {value!r}")
        if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
            raise SegmentError(name, f"expected an int, got {value!r}")
        out[name] = value
    return out


@functools.lru_cache(maxsize=64)
def _specs(layout: SegmentLayout) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    return layout.array_specs()


def check_arrays(
    arrays: Mapping[str, np.ndarray], layout: SegmentLayout | None = None, check_finite: bool = True
) -> None:
    """Validates field names, shapes, dtypes (against ``layout`` when given) and finiteness."""
    if layout is not None:
        specs = _specs(layout)
        for name in specs:
            if name not in arrays:
                raise SegmentError(name, "missing")
        for name, arr in arrays.items():
            if name not in specs:
                raise SegmentError(name, f"not in the layout (expected fields: {sorted(specs)})")
            shape, dtype = specs[name]
            if tuple(arr.shape) != shape:
                raise SegmentError(name, f"shape {tuple(arr.shape)} != expected {shape}")
            if arr.dtype != dtype:
                raise SegmentError(name, f"dtype {arr.dtype} != expected {dtype}")
    check_values(arrays, layout, check_finite)


def encode_segment(
    segment: Mapping[str, Any],
    metadata: Mapping[str, Any] | None = None,
    *,
    compression: str | None = None,
    layout: SegmentLayout | None = None,
    validate: bool = True,
) -> bytes:
    """Encodes a segment as Arrow IPC stream bytes. Metadata may sit in ``segment`` or in ``metadata``.

    ``validate`` checks the arrays against ``layout`` (when given) and for NaN/inf before encoding.
    """
    if compression not in COMPRESSIONS:
        raise SegmentError("<compression>", f"{compression!r} is not one of {list(COMPRESSIONS)}")
    arrays, meta = split_segment(segment)
    meta.update(metadata or {})
    meta = _check_meta(meta)
    arrays = {name: np.asarray(a) for name, a in arrays.items()}
    if validate:
        check_arrays(arrays, layout)
    columns, fields, spec = [], [], {}
    for name in sorted(arrays):
        arr = arrays[name]
        arrow_type = _ARROW_TYPES.get(arr.dtype)
        if arrow_type is None:
            raise SegmentError(name, f"unsupported dtype {arr.dtype}")
        flat = np.ascontiguousarray(arr).reshape(-1)
        if arr.dtype == np.bool_:
            flat = flat.view(np.uint8)
        if flat.size == 0:
            raise SegmentError(name, f"empty array of shape {arr.shape}")
        columns.append(pa.FixedSizeListArray.from_arrays(pa.array(flat, type=arrow_type), flat.size))
        fields.append(pa.field(name, columns[-1].type, nullable=False))
        spec[name] = [arr.dtype.str if arr.dtype != np.bool_ else "bool", list(arr.shape)]
    schema = pa.schema(
        fields,
        metadata={
            _KEY_VERSION: str(SEGMENT_SCHEMA_VERSION).encode(),
            _KEY_FIELDS: json.dumps(spec, separators=(",", ":")).encode(),
            _KEY_META: json.dumps(meta, separators=(",", ":")).encode(),
        },
    )
    batch = pa.RecordBatch.from_arrays(columns, schema=schema)
    sink = pa.BufferOutputStream()
    options = pa.ipc.IpcWriteOptions(compression=compression)
    with pa.ipc.new_stream(sink, schema, options=options) as writer:
        writer.write_batch(batch)
    return sink.getvalue().to_pybytes()


def _read_batch(blob: bytes | bytearray | memoryview | pa.Buffer) -> pa.RecordBatch:
    try:
        reader = pa.ipc.open_stream(pa.py_buffer(blob) if not isinstance(blob, pa.Buffer) else blob)
        batch = reader.read_next_batch()
        try:  # the stream must end cleanly: a cut end-of-stream marker is a truncated blob too
            reader.read_next_batch()
            raise SegmentError("<bytes>", "the stream holds more than one record batch")
        except StopIteration:
            pass
    except StopIteration:
        raise SegmentError("<bytes>", "the stream holds no record batch") from None
    except (pa.ArrowInvalid, pa.ArrowException, OSError) as exc:
        raise SegmentError("<bytes>", f"not a readable Arrow IPC stream (truncated?): {exc}") from None
    if batch.num_rows != 1:
        raise SegmentError("<bytes>", f"expected one row, got {batch.num_rows}")
    return batch


def read_header(blob: bytes | bytearray | memoryview | pa.Buffer) -> tuple[dict[str, list], dict[str, Any]]:
    """The (fields spec, metadata) of an encoded segment, checking the schema version."""
    batch = _read_batch(blob)
    return _header(batch)


_BOOL = np.dtype(np.bool_)


class _Plan(NamedTuple):
    """What one distinct ``slamuzero.fields`` spec decodes to, parsed once (see _column_plan)."""

    columns: tuple[tuple[str, np.dtype, tuple[int, ...], int, int, pa.DataType], ...]
    """Per column: name, dtype, shape, values, bytes, and the Arrow type it must have."""
    specs: dict[str, tuple[tuple[int, ...], np.dtype]]  # name -> (shape, dtype), as SegmentLayout.array_specs()


@functools.lru_cache(maxsize=256)
def _column_plan(fields_json: bytes, names: tuple[str, ...]) -> _Plan:
    """Columns and specs of one distinct field spec, parsed once per schema."""
    try:
        spec = json.loads(fields_json)
    except ValueError as exc:
        raise SegmentError("<schema>", f"unreadable field spec: {exc}") from None
    if set(spec) != set(names):
        raise SegmentError(sorted(set(spec) ^ set(names))[0], "column and schema field spec disagree")
    columns = []
    for name in names:
        dtype_str, shape = spec[name]
        try:
            dtype = _BOOL if dtype_str == "bool" else np.dtype(dtype_str)
            shape = tuple(int(s) for s in shape)
        except (TypeError, ValueError):
            raise SegmentError(name, f"bad dtype/shape in schema: {dtype_str!r} {shape!r}") from None
        arrow_type = _ARROW_TYPES.get(dtype)
        size = math.prod(shape)
        if arrow_type is None or size < 1:
            raise SegmentError(name, f"unsupported dtype/shape in schema: {dtype_str!r} {shape!r}")
        columns.append((name, dtype, shape, size, size * dtype.itemsize, pa.list_(arrow_type, size)))
    specs = {name: (shape, dtype) for name, dtype, shape, *_ in columns}
    return _Plan(tuple(columns), specs)


@functools.lru_cache(maxsize=256)
def _plan_fits_layout(fields_json: bytes, names: tuple[str, ...], layout: SegmentLayout) -> bool:
    """The spec is exactly the layout's (names, shapes, dtypes): then only values need checking."""
    return _column_plan(fields_json, names).specs == _specs(layout)


def check_values(
    arrays: Mapping[str, np.ndarray], layout: SegmentLayout | None = None, check_finite: bool = True
) -> None:
    """The value checks of :func:`check_arrays` (actions in range, floats finite), for arrays known to fit."""
    if layout is not None:
        action = arrays["action"]
        if action.size and (action.min() < 0 or action.max() >= layout.num_actions):
            raise SegmentError("action", f"values outside [0, {layout.num_actions})")
    if check_finite:
        for name, arr in arrays.items():  # only float columns can hold NaN/inf (one pass over each)
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise SegmentError(name, "contains NaN or inf")


def _header(
    batch: pa.RecordBatch, parse_fields: bool = True, md: dict[bytes, bytes] | None = None
) -> tuple[dict[str, list], dict[str, Any]]:
    md = md if md is not None else (batch.schema.metadata or {})
    version = md.get(_KEY_VERSION)
    if version is None:
        raise SegmentError("<schema>", "no slamuzero.version in the schema metadata")
    if version != str(SEGMENT_SCHEMA_VERSION).encode():
        raise SegmentError(
            "<schema>",
            f"schema version {version.decode(errors='replace')} != supported {SEGMENT_SCHEMA_VERSION}",
        )
    if _KEY_FIELDS not in md:
        raise SegmentError("<schema>", "no slamuzero.fields in the schema metadata")
    try:
        spec = json.loads(md[_KEY_FIELDS]) if parse_fields else {}
        meta = json.loads(md.get(_KEY_META, b"{}"))
    except (KeyError, ValueError) as exc:
        raise SegmentError("<schema>", f"unreadable field spec or metadata: {exc}") from None
    return spec, _check_meta(meta)


def decode_segment(
    blob: bytes | bytearray | memoryview | pa.Buffer,
    layout: SegmentLayout | None = None,
    *,
    validate: bool = True,
) -> dict[str, Any]:
    """Decodes IPC bytes into ``{name: array} | metadata``; arrays are read-only views of ``blob``.

    With ``validate`` (the shard's insert path) the layout, shapes, dtypes and finiteness are checked and
    any failure raises :class:`SegmentError` naming the field; ``validate=False`` is for blobs that were
    validated on insert (the sample path).
    """
    batch = _read_batch(blob)
    schema = batch.schema  # each .schema / .metadata access builds new Python objects: once only
    md = schema.metadata or {}
    _, meta = _header(batch, parse_fields=False, md=md)
    fields_json, names = md[_KEY_FIELDS], tuple(schema.names)
    plan = _column_plan(fields_json, names)
    arrays: dict[str, np.ndarray] = {}
    # The reader has checked that each buffer holds what its column's length claims; the items buffer
    # (buffers(): list validity, item validity, items) is viewed directly, read-only.
    for (name, dtype, shape, size, nbytes, list_type), column in zip(plan.columns, batch.columns):
        if column.type != list_type:
            raise SegmentError(name, f"column type {column.type} does not match dtype {dtype} and shape {shape}")
        _, item_validity, data = column.buffers()
        if column.null_count or (item_validity is not None and column.values.null_count):
            raise SegmentError(name, "holds a null value")
        if column.offset or data is None or data.size < nbytes:
            raise SegmentError(name, f"{0 if data is None else data.size} bytes do not fill shape {shape} of {dtype}")
        flat = np.frombuffer(data, dtype, count=size)
        flat.flags.writeable = False  # decompressed buffers are mutable; stored segments must not be
        arrays[name] = flat.reshape(shape)
    if validate:
        if layout is not None and _plan_fits_layout(fields_json, names, layout):
            check_values(arrays, layout)  # names, shapes and dtypes are the spec's, which is the layout's
        else:
            check_arrays(arrays, layout)
    out: dict[str, Any] = dict(arrays)
    out.update(meta)
    return out


def segment_nbytes(segment: Mapping[str, Any]) -> int:
    """Raw array bytes of a segment (what an uncompressed blob roughly weighs)."""
    return sum(np.asarray(v).nbytes for k, v in segment.items() if k not in SEGMENT_METADATA_FIELDS)


__all__ = [
    "COMPRESSIONS",
    "SegmentError",
    "check_arrays",
    "check_values",
    "decode_segment",
    "encode_segment",
    "read_header",
    "segment_nbytes",
    "split_segment",
]
