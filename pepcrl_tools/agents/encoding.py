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


ROUTE_UNREACHABLE = 1.5
"""The route feature of a turn from which the target's edge cannot be reached (the
reachable ones lie in [0, 1])."""


def route_table(net: Any) -> np.ndarray | None:
    """float32 (L, L, 3): road distance from the end of lane i, taking turn a (left,
    straight, right of the turn table), to the start of lane j's *meeting edge*, divided
    by the largest such distance on the map (so in [0, 1]; :data:`ROUTE_UNREACHABLE`
    where none exists). 0 where the turn leads straight onto it.

    The meeting edge (``RoadNetwork.meeting_edges``) runs the other way between the
    same junctions: a pursuer that enters it drives head-on at an evader on lane j, as
    the greedy interceptor does. A pursuer routed to the start of j's own edge drives behind
    the evader instead, at the same speed limit: that tail chase never captured in our
    check (grid3x3 P6-E3, 10 episodes: SR 0.0, AR 5.2, against SR 0.9, AR 18.0 toward
    the meeting edge; ``experiments/route_greedy.py``).

    None for a network without a turn table (the test fakes)."""
    turn_edge = getattr(net, "turn_edge", None)
    if turn_edge is None or not hasattr(net, "meeting_edges"):
        return None
    n_edges = int(turn_edge.shape[0])
    edge_len = np.array([float(e.length) for e in net.edges], dtype=np.float64)
    # via[e, a, g]: metres from the end of edge e, by turn a, to the start of edge g
    via = np.full((n_edges, 3, n_edges), np.inf)
    for e in range(n_edges):
        for a in range(3):
            x = int(turn_edge[e, a])
            if x < 0:
                continue
            via[e, a] = edge_len[x] + np.asarray(net.dist_from(x))
            via[e, a, x] = 0.0
    finite = np.isfinite(via)
    scale = float(via[finite].max()) if finite.any() else 1.0
    norm = np.where(finite, via / max(scale, 1.0), ROUTE_UNREACHABLE)
    lane_edge = np.array([int(ln.edge) for ln in net.lanes], dtype=np.int64)
    meet = np.asarray(net.meeting_edges(), dtype=np.int64)[lane_edge]
    # (L, 3, L) -> (L, L, 3)
    return np.ascontiguousarray(norm[lane_edge][:, :, meet].transpose(0, 2, 1), dtype=np.float32)


@dataclass(frozen=True)
class MapEncoding:
    """One map's constant inputs: RT (L, L), the lane codes C_l (L, bits), lane lengths (L,)."""

    rt: np.ndarray
    """float32 (L, L): 1 where a vehicle can drive directly from lane i to lane j."""
    codes: np.ndarray
    """float32 (L, bits): binary lane codes, most significant bit first."""
    lane_length: np.ndarray
    """float32 (L,): lane lengths in metres (never below 1 m, to divide by)."""
    route: np.ndarray | None = None
    """float32 (L, L, 3) or None: :func:`route_table`, the per-turn road distances of the
    route features (``DQNConfig.route_features``)."""

    @classmethod
    def from_network(cls, net: NetworkLike) -> MapEncoding:
        lengths = np.array([float(ln.length) for ln in net.lanes], dtype=np.float32)
        return cls.from_arrays(np.asarray(net.rt), lengths, route=route_table(net))

    @classmethod
    def from_tensors(cls, tensors: dict[str, Any]) -> MapEncoding:
        """The map stored in a cognition checkpoint (``map.*``, :meth:`to_tensors`)."""
        route = tensors.get("map.route")
        return cls.from_arrays(
            tensors["map.rt"].numpy(),
            tensors["map.lane_length"].numpy(),
            route=None if route is None else route.numpy(),
        )

    def to_tensors(self) -> dict[str, np.ndarray]:
        """``map.rt`` (uint8), ``map.lane_length`` and, where the map has one, ``map.route``."""
        out = {"map.rt": self.rt.astype(np.uint8), "map.lane_length": self.lane_length}
        if self.route is not None:
            out["map.route"] = self.route
        return out

    @classmethod
    def from_arrays(
        cls, rt: np.ndarray, lane_length: np.ndarray, *, route: np.ndarray | None = None
    ) -> MapEncoding:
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
            route=None if route is None else np.asarray(route, dtype=np.float32),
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

    def lanes_of(self, loc: np.ndarray) -> np.ndarray:
        """int64 (...): the lane index of each loc vector (its code bits read back)."""
        bits = self.codes.shape[1]
        weights = (1 << np.arange(bits - 1, -1, -1, dtype=np.int64)).astype(np.float32)
        return np.rint(np.asarray(loc)[..., :bits] @ weights).astype(np.int64)

    def route_features(self, lane: np.ndarray, target_lane: np.ndarray) -> np.ndarray:
        """float32 (..., 3): :attr:`route` of each pursuer's lane toward its target's lane;
        ``target_lane`` < 0 (no target) gives zeros."""
        if self.route is None:
            raise ValueError("this map encoding has no route table")
        lane = np.asarray(lane, dtype=np.int64)
        tl = np.asarray(target_lane, dtype=np.int64)
        out = self.route[lane, np.maximum(tl, 0)]
        return np.where((tl >= 0)[..., None], out, np.float32(0.0)).astype(np.float32)

    def route_toward(
        self, lane_p: np.ndarray, lane_e: np.ndarray, targets: np.ndarray
    ) -> np.ndarray:
        """float32 (..., N, 3): :meth:`route_features` of each pursuer toward its target
        evader; ``lane_p`` (..., N), ``lane_e`` (..., M), ``targets`` (..., N) evader
        indices (-1: none, zeros)."""
        tgt = np.asarray(targets, dtype=np.int64)
        lane_e = np.asarray(lane_e, dtype=np.int64)
        lane_t = np.take_along_axis(lane_e, np.maximum(tgt, 0), axis=-1)
        return self.route_features(lane_p, np.where(tgt >= 0, lane_t, -1))

    def route_distances(self, lane_p: np.ndarray, lane_e: np.ndarray) -> np.ndarray:
        """float32 (..., N, M): each pursuer's shortest route-table distance (over the
        turns) to each evader's meeting edge; ``lane_p`` (..., N), ``lane_e`` (..., M)."""
        if self.route is None:
            raise ValueError("this map encoding has no route table")
        lp = np.asarray(lane_p, dtype=np.int64)[..., :, None]
        le = np.asarray(lane_e, dtype=np.int64)[..., None, :]
        return self.route[lp, le].min(axis=-1).astype(np.float32)
