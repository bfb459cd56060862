"""The Arrow IPC segment codec: round trips, zero-copy decoding and validation errors naming the field."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pytest

from shared.segment import SegmentError, decode_segment, encode_segment, read_header
from shared.types import SEGMENT_SCHEMA_VERSION

from .segments import SMALL, make_segment


@pytest.mark.parametrize("compression", [None, "lz4", "zstd"])
def test_round_trip_is_exact(compression):
    seg = make_segment(SMALL, 3)
    blob = encode_segment(seg, compression=compression, layout=SMALL)
    out = decode_segment(blob, SMALL)
    for name, (shape, dtype) in SMALL.array_specs().items():
        assert out[name].shape == shape and out[name].dtype == dtype, name
        np.testing.assert_array_equal(out[name], seg[name])
    assert out["episode_start"] is True and out["weight_version"] == 3 and out["env_id"] == 3
    spec, meta = read_header(blob)
    assert spec["true_map"] == ["|u1", [7, 2, 8, 8]] and spec["valid"][0] == "bool"
    assert meta["episode_id"] == 3


def test_decode_is_zero_copy_view_of_the_blob():
    seg = make_segment(SMALL, 1)
    blob = encode_segment(seg)
    raw = np.frombuffer(blob, np.uint8)
    out = decode_segment(blob, SMALL)
    for name in ("obs/occ_map", "true_map", "policy", "valid", "obs/pose"):
        assert np.shares_memory(out[name], raw), name
        assert not out[name].flags.writeable


def test_compression_shrinks_redundant_data():
    seg = make_segment(SMALL, 1)
    seg["true_map"] = np.zeros_like(seg["true_map"])
    assert len(encode_segment(seg, compression="zstd")) < len(encode_segment(seg))


def _rewrite_metadata(blob: bytes, **changes: bytes) -> bytes:
    batch = pa.ipc.open_stream(blob).read_next_batch()
    md = dict(batch.schema.metadata)
    md.update({k.encode(): v for k, v in changes.items()})
    batch = batch.replace_schema_metadata(md)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, batch.schema) as w:
        w.write_batch(batch)
    return sink.getvalue().to_pybytes()


def test_wrong_schema_version_rejected():
    blob = _rewrite_metadata(
        encode_segment(make_segment(SMALL, 0)),
        **{"slamuzero.version": str(SEGMENT_SCHEMA_VERSION + 1).encode()},
    )
    with pytest.raises(SegmentError, match="schema version") as err:
        decode_segment(blob, SMALL)
    assert err.value.field == "<schema>"


def test_lying_field_spec_rejected_naming_field():
    blob = encode_segment(make_segment(SMALL, 0))
    spec, _ = read_header(blob)
    spec["reward"] = ["<f4", [3]]
    bad = _rewrite_metadata(blob, **{"slamuzero.fields": json.dumps(spec).encode()})
    with pytest.raises(SegmentError) as err:
        decode_segment(bad, SMALL)
    assert err.value.field == "reward"


@pytest.mark.parametrize("cut", [0, 10, 200, -100, -1])
def test_truncated_bytes_rejected(cut):
    blob = encode_segment(make_segment(SMALL, 0))
    with pytest.raises(SegmentError) as err:
        decode_segment(blob[:cut], SMALL)
    assert err.value.field == "<bytes>"


@pytest.mark.parametrize(
    "name, change, message",
    [
        ("true_map", lambda a: a[:, :1], "shape"),
        ("policy", lambda a: a.astype(np.float64), "dtype"),
        ("reward", lambda a: np.where(np.arange(a.size) == 2, np.nan, a).astype(np.float32), "NaN"),
        ("obs/pose", lambda a: np.full_like(a, np.inf), "inf"),
        ("action", lambda a: np.full_like(a, 99), "outside"),
    ],
)
def test_bad_arrays_rejected_naming_field(name, change, message):
    seg = make_segment(SMALL, 0)
    seg[name] = change(seg[name])
    with pytest.raises(SegmentError, match=message) as err:
        encode_segment(seg, layout=SMALL)
    assert err.value.field == name
    blob = encode_segment(seg) if message not in ("NaN", "inf") else None
    if blob is not None:  # encoded without a layout, caught on decode against the layout
        with pytest.raises(SegmentError) as err:
            decode_segment(blob, SMALL)
        assert err.value.field == name


def test_nan_caught_on_decode():
    seg = make_segment(SMALL, 0)
    blob = bytearray(encode_segment(seg))
    raw = np.frombuffer(seg["root_value"].tobytes(), np.uint8)
    at = bytes(blob).find(raw.tobytes())
    assert at > 0
    blob[at : at + 4] = np.array([np.nan], np.float32).tobytes()
    with pytest.raises(SegmentError, match="NaN") as err:
        decode_segment(bytes(blob), SMALL)
    assert err.value.field == "root_value"


def test_missing_and_unknown_fields_rejected():
    seg = make_segment(SMALL, 0)
    del seg["true_pose"]
    with pytest.raises(SegmentError) as err:
        encode_segment(seg, layout=SMALL)
    assert err.value.field == "true_pose"
    seg = make_segment(SMALL, 0)
    with pytest.raises(SegmentError) as err:
        encode_segment(seg, {"colour": 3})
    assert err.value.field == "colour"
    with pytest.raises(SegmentError) as err:
        encode_segment(seg, {"episode_id": "seven"})
    assert err.value.field == "episode_id"


def _replace_column(blob: bytes, name: str, column: pa.Array) -> bytes:
    """The blob with one column swapped, schema metadata (version, field spec) kept as it was."""
    batch = pa.ipc.open_stream(blob).read_next_batch()
    i = batch.schema.get_field_index(name)
    columns = list(batch.columns)
    columns[i] = column
    fields = [pa.field(f.name, c.type) for f, c in zip(batch.schema, columns)]
    out = pa.RecordBatch.from_arrays(columns, schema=pa.schema(fields, metadata=batch.schema.metadata))
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, out.schema) as w:
        w.write_batch(out)
    return sink.getvalue().to_pybytes()


def test_column_type_disagreeing_with_the_spec_rejected_naming_field():
    seg = make_segment(SMALL, 0)
    blob = encode_segment(seg)
    ints = pa.FixedSizeListArray.from_arrays(pa.array(np.zeros(SMALL.total, np.int32)), SMALL.total)
    with pytest.raises(SegmentError, match="column type") as err:
        decode_segment(_replace_column(blob, "reward", ints), SMALL)
    assert err.value.field == "reward"
    nulls = pa.array([None], type=pa.list_(pa.float32(), SMALL.total))
    with pytest.raises(SegmentError, match="null") as err:
        decode_segment(_replace_column(blob, "reward", nulls), SMALL)
    assert err.value.field == "reward"
    items = pa.array([0.0, None] + [0.0] * (SMALL.total - 2), pa.float32())
    with pytest.raises(SegmentError, match="null") as err:
        decode_segment(_replace_column(blob, "reward", pa.FixedSizeListArray.from_arrays(items, SMALL.total)))
    assert err.value.field == "reward"


@pytest.mark.parametrize("compression", [None, "zstd"])
def test_decoded_arrays_are_read_only(compression):
    out = decode_segment(encode_segment(make_segment(SMALL, 2), compression=compression), SMALL)
    for name in SMALL.array_specs():
        assert not out[name].flags.writeable, name
        with pytest.raises(ValueError):
            out[name].reshape(-1)[0] = 0


def test_layout_check_is_complete_for_a_spec_other_than_the_layout():
    """A blob whose own field spec is consistent but is not the layout is caught against the layout."""
    other = make_segment(SMALL, 0)
    other["extra"] = np.zeros(3, np.float32)
    with pytest.raises(SegmentError) as err:
        decode_segment(encode_segment(other), SMALL)
    assert err.value.field == "extra"
    decode_segment(encode_segment(other))  # without a layout the blob is self-consistent
