"""Arrow builders for Rerun columns that the SDK's converters only build one row at a time.

``rr.send_columns`` wants one component batch for the whole episode. For points and
scalars the SDK converts a flat numpy array in one go, but a column of line strips or
of tensors (bar charts, the W_g matrix) goes through a Python loop per row. These
helpers build the same Arrow arrays directly from numpy, so a whole episode costs a
few array copies.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa
from rerun.components import LineStrip2DBatch
from rerun.encodings import TensorDataBatch


def strips_array(points_P2: np.ndarray, strip_lengths: np.ndarray) -> pa.Array:
    """A LineStrip2D batch: consecutive strips of ``strip_lengths`` points of ``points_P2``."""
    dtype = LineStrip2DBatch._ARROW_DATATYPE
    lengths = np.asarray(strip_lengths, dtype=np.int64)
    offsets = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    flat = np.ascontiguousarray(points_P2, dtype=np.float32).reshape(-1)
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), type=dtype.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), inner, type=dtype)


def tensors_array(values: np.ndarray, dim_names: Sequence[str] | None = None) -> pa.Array:
    """A TensorData batch holding ``values[t]`` as tensor ``t`` (float32), for every ``t``."""
    dtype = TensorDataBatch._ARROW_DATATYPE
    x = np.ascontiguousarray(values, dtype=np.float32)
    n = x.shape[0]
    shape = x.shape[1:]
    size = int(np.prod(shape)) if shape else 1
    step = np.arange(n + 1, dtype=np.int32)
    shape_arr = pa.ListArray.from_arrays(
        pa.array(step * len(shape), pa.int32()),
        pa.array(np.tile(np.asarray(shape, dtype=np.uint64), n), pa.uint64()),
        type=dtype.field("shape").type,
    )
    if dim_names is None:
        names_arr = pa.nulls(n, dtype.field("names").type)
    else:
        if len(dim_names) != len(shape):
            raise ValueError(f"{len(dim_names)} dimension names for a {len(shape)}-d tensor")
        names_arr = pa.ListArray.from_arrays(
            pa.array(step * len(shape), pa.int32()),
            pa.array(list(dim_names) * n, pa.string()),
            type=dtype.field("names").type,
        )
    union = dtype.field("buffer").type
    children = []
    f32_code = None
    for i in range(union.num_fields):
        field = union.field(i)
        if field.name == "F32":
            f32_code = union.type_codes[i]
            children.append(
                pa.ListArray.from_arrays(
                    pa.array(step * size, pa.int32()), pa.array(x.reshape(-1)), type=field.type
                )
            )
        else:
            children.append(pa.array([], type=field.type))
    assert f32_code is not None
    type_ids = pa.py_buffer(np.full(n, f32_code, dtype=np.int8).tobytes())
    value_offsets = pa.py_buffer(np.arange(n, dtype=np.int32).tobytes())
    buffer_arr = pa.Array.from_buffers(union, n, [None, type_ids, value_offsets], children=children)
    return pa.StructArray.from_arrays([shape_arr, names_arr, buffer_arr], fields=list(dtype))


def vectors_array(rows: Sequence[np.ndarray]) -> pa.Array:
    """A TensorData batch of 1-d float32 tensors of varying length (bar charts over a growing G)."""
    dtype = TensorDataBatch._ARROW_DATATYPE
    n = len(rows)
    lengths = np.array([len(r) for r in rows], dtype=np.int64)
    offsets = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    flat = (
        np.concatenate([np.asarray(r, dtype=np.float32).ravel() for r in rows])
        if n
        else np.zeros(0, np.float32)
    )
    shape_arr = pa.ListArray.from_arrays(
        pa.array(np.arange(n + 1, dtype=np.int32), pa.int32()),
        pa.array(lengths.astype(np.uint64), pa.uint64()),
        type=dtype.field("shape").type,
    )
    names_arr = pa.nulls(n, dtype.field("names").type)
    union = dtype.field("buffer").type
    children = []
    f32_code = None
    for i in range(union.num_fields):
        field = union.field(i)
        if field.name == "F32":
            f32_code = union.type_codes[i]
            children.append(
                pa.ListArray.from_arrays(
                    pa.array(offsets, pa.int32()), pa.array(flat), type=field.type
                )
            )
        else:
            children.append(pa.array([], type=field.type))
    assert f32_code is not None
    type_ids = pa.py_buffer(np.full(n, f32_code, dtype=np.int8).tobytes())
    value_offsets = pa.py_buffer(np.arange(n, dtype=np.int32).tobytes())
    buffer_arr = pa.Array.from_buffers(union, n, [None, type_ids, value_offsets], children=children)
    return pa.StructArray.from_arrays([shape_arr, names_arr, buffer_arr], fields=list(dtype))
