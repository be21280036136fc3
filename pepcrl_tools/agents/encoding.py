"""Observation encoding of §IV-A, in numpy: loc = [C_l bits, pos / lane length], RT, BV_t.

RT and the lane codes are per map: :class:`MapEncoding` holds them once, and nothing
downstream stores RT per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


class LaneLike(Protocol):
    length: float


class NetworkLike(Protocol):
    """What the agents need of a road network (``RoadNetwork`` satisfies it)."""

    rt: np.ndarray

    @property
    def n_lanes(self) -> int: ...

    @property
    def lanes(self) -> Any: ...

    def lane_codes(self) -> np.ndarray: ...


@dataclass(frozen=True)
class MapEncoding:
    """One map's constant inputs: RT (L, L), the lane codes C_l (L, bits), lane lengths (L,)."""

    rt: np.ndarray
    """float32 (L, L): 1 where a vehicle can drive directly from lane i to lane j."""
    codes: np.ndarray
    """float32 (L, bits): binary lane codes, most significant bit first."""
    lane_length: np.ndarray
    """float32 (L,): lane lengths in metres (never below 1 m, to divide by)."""

    @classmethod
    def from_network(cls, net: NetworkLike) -> MapEncoding:
        lengths = np.array([float(ln.length) for ln in net.lanes], dtype=np.float32)
        return cls.from_arrays(np.asarray(net.rt), lengths)

    @classmethod
    def from_arrays(cls, rt: np.ndarray, lane_length: np.ndarray) -> MapEncoding:
        rt = np.asarray(rt)
        n = rt.shape[0]
        if rt.shape != (n, n):
            raise ValueError(f"RT must be square, got {rt.shape}")
        bits = max(1, int(np.ceil(np.log2(max(2, n)))))
        idx = np.arange(n, dtype=np.int64)[:, None]
        shifts = np.arange(bits - 1, -1, -1, dtype=np.int64)[None, :]
        codes = ((idx >> shifts) & 1).astype(np.float32)
        return cls(
            rt=rt.astype(np.float32),
            codes=codes,
            lane_length=np.maximum(np.asarray(lane_length, dtype=np.float32), 1.0),
        )

    @property
    def n_lanes(self) -> int:
        return int(self.rt.shape[0])

    @property
    def loc_dim(self) -> int:
        """Size of one loc vector: the code bits plus the relative position."""
        return int(self.codes.shape[1]) + 1

    def loc(self, lane: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """float32 (K, bits + 1): [C_l, pos / length_l] for K vehicles."""
        lane = np.asarray(lane, dtype=np.int64)
        rel = np.asarray(pos, dtype=np.float32) / self.lane_length[lane]
        return np.concatenate([self.codes[lane], rel[:, None].astype(np.float32)], axis=1)
