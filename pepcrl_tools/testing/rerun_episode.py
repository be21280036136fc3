"""A synthetic episode on a real road network, shaped like the reader's ``EpisodeData``.

Tests and the view benchmark use it where no recorded log is at hand: vehicles drive
along lane polylines from lane to successor lane, background counts vary per lane with
a few lanes held congested, and evaders are captured on a schedule. Nothing here
imports SUMO; the numbers are plausible, not a simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pepcrl_tools.sim.network import RoadNetwork


@dataclass(kw_only=True)
class SyntheticEpisode:
    """Arrays over frames 0..T, the same names and shapes as the reader's episode data."""

    step: np.ndarray
    sim_time: np.ndarray
    pursuer_lane: np.ndarray
    pursuer_xy: np.ndarray
    pursuer_speed: np.ndarray
    pursuer_reward: np.ndarray
    pursuer_target: np.ndarray
    pursuer_distance: np.ndarray
    evader_lane: np.ndarray
    evader_xy: np.ndarray
    evader_captured: np.ndarray
    bv: np.ndarray
    background_xy: list[np.ndarray] | None = None
    q_values: np.ndarray | None = None
    attention: np.ndarray | None = None


@dataclass(kw_only=True)
class SyntheticRef:
    """Episode metadata, the fields the view reads from the reader's ``EpisodeRef``."""

    episode_id: int = 0
    kind: str = "eval"
    epoch: int = -1
    seed: int = 0
    map_name: str = "synthetic"
    scenario: str = "P3-E1"
    n_pursuers: int = 3
    n_evaders: int = 1
    algo: str = "greedy"
    steps: int = 0
    success: bool = True
    captures: list[tuple[int, int, tuple[int, ...]]] = field(default_factory=list)
    wall_time_s: float = 0.0


class _Walkers:
    """Vehicles that drive along lanes at constant speed, turning at random."""

    def __init__(
        self, net: RoadNetwork, lanes: np.ndarray, speed: np.ndarray, rng: np.random.Generator
    ):
        self.net = net
        self.rng = rng
        self.lane = lanes.astype(np.int64)
        self.pos = np.zeros(len(lanes))
        self.speed = speed
        self.succ = [np.flatnonzero(net.rt[i]) for i in range(net.n_lanes)]
        p_max = max(len(ln.shape) for ln in net.lanes)
        self.shape = np.zeros((net.n_lanes, p_max, 2))
        self.cum = np.full((net.n_lanes, p_max), np.inf)
        for i, ln in enumerate(net.lanes):
            pts = np.asarray(ln.shape, dtype=np.float64)
            seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            self.shape[i, : len(pts)] = pts
            self.shape[i, len(pts) :] = pts[-1]
            self.cum[i, : len(pts)] = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = np.array([max(ln.length, 1.0) for ln in net.lanes])

    def advance(self, dt: float, moving: np.ndarray) -> None:
        self.pos = self.pos + np.where(moving, self.speed * dt, 0.0)
        over = np.flatnonzero(self.pos >= self.length[self.lane])
        for k in over:
            while self.pos[k] >= self.length[self.lane[k]]:
                self.pos[k] -= self.length[self.lane[k]]
                nxt = self.succ[self.lane[k]]
                self.lane[k] = int(self.rng.choice(nxt)) if len(nxt) else self.lane[k]
                if not len(nxt):
                    self.pos[k] = 0.0

    def xy(self) -> np.ndarray:
        cum = self.cum[self.lane]
        shape = self.shape[self.lane]
        total = np.where(np.isfinite(cum), cum, -np.inf).max(axis=1)
        geo = np.minimum(self.pos * total / self.length[self.lane], total)
        seg = (cum <= geo[:, None]).sum(axis=1) - 1
        seg = np.clip(seg, 0, shape.shape[1] - 2)
        idx = np.arange(len(self.lane))
        a, b = shape[idx, seg], shape[idx, seg + 1]
        ca, cb = cum[idx, seg], cum[idx, seg + 1]
        span = np.where(np.isfinite(cb) & (cb > ca), cb - ca, 1.0)
        frac = np.clip((geo - ca) / span, 0.0, 1.0)[:, None]
        return a + (b - a) * frac


def synthetic_episode(
    net: RoadNetwork,
    *,
    n_pursuers: int = 3,
    n_evaders: int = 1,
    steps: int = 60,
    n_background: int = 40,
    full_detail: bool = True,
    with_policy_outputs: bool = False,
    success: bool = True,
    seed: int = 0,
) -> tuple[SyntheticEpisode, SyntheticRef]:
    """Frames 0..steps of a made-up episode on ``net`` and its metadata."""
    rng = np.random.default_rng(seed)
    n, m, t1, lanes = n_pursuers, n_evaders, steps + 1, net.n_lanes
    start = rng.integers(0, lanes, size=n + m + n_background)
    start[:n] = start[0]
    speed = np.concatenate(
        [np.full(n, 15.0), np.full(m, 12.0), rng.uniform(5.0, 14.0, n_background)]
    )
    walkers = _Walkers(net, start, speed, rng)
    capture_step = np.full(m, t1 + 1)
    if success:
        capture_step = np.linspace(steps * 0.3, steps, m + 1)[1:].astype(np.int64)
    lane_all = np.zeros((t1, n + m + n_background), dtype=np.int32)
    xy_all = np.zeros((t1, n + m + n_background, 2), dtype=np.float32)
    for t in range(t1):
        if t:
            moving = np.ones(n + m + n_background, dtype=bool)
            moving[n : n + m] = capture_step > t
            walkers.advance(1.0, moving)
        lane_all[t] = walkers.lane
        xy_all[t] = walkers.xy()

    step = np.arange(t1, dtype=np.int64)
    captured = step[:, None] >= capture_step[None, :]
    p_xy, e_xy = xy_all[:, :n], xy_all[:, n : n + m]
    dist_all = np.linalg.norm(p_xy[:, :, None, :] - e_xy[:, None, :, :], axis=-1)
    dist_all = np.where(captured[:, None, :], np.inf, dist_all)
    target = np.where(np.isfinite(dist_all.min(axis=2)), dist_all.argmin(axis=2), -1).astype(
        np.int8
    )
    target[0] = -1
    distance = np.take_along_axis(dist_all, np.maximum(target, 0)[..., None].astype(np.int64), 2)[
        ..., 0
    ]
    distance = np.where(target >= 0, distance, np.nan).astype(np.float32)
    prev = np.vstack([distance[:1], distance[:-1]])
    reward = (-0.02 + 5.0 * np.nan_to_num(prev - distance)).astype(np.float32)
    reward[0] = 0.0
    captures: list[tuple[int, int, tuple[int, ...]]] = []
    for e, s in enumerate(capture_step):
        if s <= steps:
            before = dist_all[s - 1, :, e]
            capturer = int(np.argmin(before)) if np.isfinite(before).any() else 0
            captures.append((int(s), e, (capturer,)))
            reward[s, capturer] = 400.0
    congested = rng.choice(lanes, size=max(1, lanes // 8), replace=False)
    bv = rng.poisson(2.0, size=(t1, lanes)).astype(np.int16)
    bv[:, congested] += rng.integers(9, 16, size=(t1, len(congested))).astype(np.int16)

    q_values = attention = None
    if with_policy_outputs:
        q_values = rng.normal(size=(t1, n, 3)).astype(np.float32)
        logits = rng.normal(size=(t1, n, m))
        attention = (np.exp(logits) / np.exp(logits).sum(axis=2, keepdims=True)).astype(np.float32)

    episode = SyntheticEpisode(
        step=step,
        sim_time=step.astype(np.float64) * 1.0,
        pursuer_lane=lane_all[:, :n],
        pursuer_xy=p_xy,
        pursuer_speed=np.full((t1, n), 15.0, dtype=np.float32),
        pursuer_reward=reward,
        pursuer_target=target,
        pursuer_distance=distance,
        evader_lane=lane_all[:, n : n + m],
        evader_xy=e_xy,
        evader_captured=captured,
        bv=bv,
        background_xy=[xy_all[t, n + m :] for t in range(t1)] if full_detail else None,
        q_values=q_values,
        attention=attention,
    )
    ref = SyntheticRef(
        seed=seed,
        scenario=f"P{n}-E{m}",
        n_pursuers=n,
        n_evaders=m,
        algo="pepcrl" if with_policy_outputs else "greedy",
        steps=steps,
        success=bool(captured[-1].all()),
        captures=captures,
    )
    return episode, ref
