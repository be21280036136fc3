"""A deterministic, pickle-free checkpoint file: a JSON header plus raw tensor bytes.

Layout: ``b"PEPCKPT1"``, the header length as 8 little-endian bytes, the UTF-8 JSON
header (sorted keys: ``meta`` and the ``tensors`` table of name, dtype, shape, offset,
nbytes), then the tensors' bytes in table order. The same tensors and meta give the
same bytes, so the file's sha256 identifies the state; nothing depends on time, paths
or pickling.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

MAGIC = b"PEPCKPT1"


class CheckpointError(ValueError):
    """A checkpoint file or folder that cannot be read back."""


class CheckpointEntry(NamedTuple):
    """One file of a checkpoint set: unpacks as ``(agent, sha256, path)``."""

    agent: str
    """'pursuer_<n>', 'cognition' or 'pn'."""
    sha256: str
    path: Path


def serialize_state(tensors: dict[str, torch.Tensor | np.ndarray], meta: dict[str, Any]) -> bytes:
    """The file's bytes for ``tensors`` (in sorted name order) and JSON-able ``meta``."""
    table = []
    blobs = []
    offset = 0
    for name in sorted(tensors):
        t = tensors[name]
        arr = (
            t.detach().cpu().contiguous().numpy() if isinstance(t, torch.Tensor) else np.asarray(t)
        )
        arr = np.ascontiguousarray(arr)
        raw = arr.tobytes()
        table.append(
            {
                "name": name,
                "dtype": arr.dtype.str,
                "shape": list(arr.shape),
                "offset": offset,
                "nbytes": len(raw),
            }
        )
        blobs.append(raw)
        offset += len(raw)
    header = json.dumps(
        {"meta": meta, "tensors": table}, sort_keys=True, separators=(",", ":")
    ).encode()
    return MAGIC + len(header).to_bytes(8, "little") + header + b"".join(blobs)


def deserialize_state(data: bytes) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    if not data.startswith(MAGIC) or len(data) < len(MAGIC) + 8:
        raise CheckpointError("not a pepcrl checkpoint (bad magic)")
    n = int.from_bytes(data[len(MAGIC) : len(MAGIC) + 8], "little")
    start = len(MAGIC) + 8
    try:
        header = json.loads(data[start : start + n])
    except ValueError as exc:
        raise CheckpointError(f"checkpoint header is not JSON: {exc}") from None
    body = memoryview(data)[start + n :]
    out: dict[str, torch.Tensor] = {}
    for row in header["tensors"]:
        end = row["offset"] + row["nbytes"]
        if end > len(body):
            raise CheckpointError(f"checkpoint truncated inside tensor {row['name']!r}")
        arr = np.frombuffer(body[row["offset"] : end], dtype=np.dtype(row["dtype"]))
        out[row["name"]] = torch.from_numpy(arr.reshape(row["shape"]).copy())
    return out, header["meta"]


def write_state_file(
    path: Path, tensors: dict[str, torch.Tensor | np.ndarray], meta: dict[str, Any]
) -> str:
    """Write atomically (temp file + rename); returns the sha256 of the bytes written."""
    data = serialize_state(tensors, meta)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return hashlib.sha256(data).hexdigest()


def read_state_file(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror}") from None
    return deserialize_state(data)


def write_cognition_file(
    out_dir: Path,
    net_state: dict[str, torch.Tensor],
    map_tensors: dict[str, np.ndarray],
    meta: dict[str, Any],
) -> CheckpointEntry:
    """``out_dir/cognition.ckpt``: the cognition (or feature) network's state under
    ``net.``, and the map (``MapEncoding.to_tensors``: RT, lane lengths and the route
    table where there is one) so a policy loads from its folder alone."""
    cog: dict[str, Any] = {f"net.{k}": v for k, v in net_state.items()}
    cog.update(map_tensors)
    path = Path(out_dir) / "cognition.ckpt"
    return CheckpointEntry("cognition", write_state_file(path, cog, meta), path)


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
