"""A counting fake pursuit world for agent tests and benchmarks: no SUMO, no torch.

It speaks the same protocol as the real world (``reset(seed) -> StepFrame``,
``step(actions, targets) -> StepFrame``, ``summary()``, plus ``network`` and
``scenario``) on a ring of L one-lane roads: from lane l, action a (0 left,
1 straight, 2 right) leads to lane (l + 1 + a) mod L. Pursuers drive 40 m a step,
evaders 30 m on random turns; an evader is captured when a pursuer is on its lane
within ``capture_gap`` metres. Rewards follow eq. 14's shape (V to the target's
group, else -c·t + σ·(d_{t-1} - d_t) with distances in units of 100 m). It counts
resets and steps so tests can check who drove it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pepcrl_tools.sim.config import Scenario
from pepcrl_tools.sim.types import Capture, EpisodeSummary, StepFrame


@dataclass(frozen=True)
class _FakeLane:
    length: float


class FakeNetwork:
    """The ring's lane graph in the shape ``RoadNetwork`` offers to the agents."""

    def __init__(self, n_lanes: int, lane_length: float) -> None:
        self.lanes = [_FakeLane(lane_length) for _ in range(n_lanes)]
        self.rt = np.zeros((n_lanes, n_lanes), dtype=bool)
        for lane in range(n_lanes):
            for a in range(3):
                self.rt[lane, (lane + 1 + a) % n_lanes] = True

    @property
    def n_lanes(self) -> int:
        return len(self.lanes)

    def lane_codes(self) -> np.ndarray:
        bits = max(1, int(np.ceil(np.log2(max(2, self.n_lanes)))))
        idx = np.arange(self.n_lanes)[:, None]
        return ((idx >> np.arange(bits - 1, -1, -1)[None, :]) & 1).astype(np.float32)


class CountingFakeWorld:
    def __init__(
        self,
        *,
        scenario: Scenario | None = None,
        n_lanes: int = 12,
        lane_length: float = 100.0,
        max_steps: int = 30,
        capture_gap: float = 25.0,
        capture_reward: float = 400.0,
        time_penalty: float = 0.02,
        distance_gain: float = 5.0,
    ) -> None:
        self.scenario = scenario or Scenario(n_pursuers=3, n_evaders=2)
        self.network = FakeNetwork(n_lanes, lane_length)
        self.length = lane_length
        self.max_steps = max_steps
        self.capture_gap = capture_gap
        self.v_reward = capture_reward
        self.c = time_penalty
        self.sigma = distance_gain
        self.resets = 0
        self.steps = 0
        self._rng = np.random.default_rng(0)
        self._frame: StepFrame | None = None

    # ------------------------------------------------------------------ helpers
    def _arc(self, lane: np.ndarray, pos: np.ndarray) -> np.ndarray:
        return lane.astype(np.float64) * self.length + pos

    def _xy(self, lane: np.ndarray, pos: np.ndarray) -> np.ndarray:
        total = self.network.n_lanes * self.length
        ang = 2 * np.pi * self._arc(lane, pos) / total
        r = total / (2 * np.pi)
        return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1).astype(np.float32)

    def _dist(self, p_lane, p_pos, e_lane, e_pos) -> np.ndarray:
        total = self.network.n_lanes * self.length
        d = np.abs(self._arc(e_lane, e_pos) - self._arc(p_lane, p_pos)) % total
        return np.minimum(d, total - d)

    def _move(self, lane: np.ndarray, pos: np.ndarray, speed: float, actions: np.ndarray):
        pos = pos + speed
        over = pos >= self.length
        lane = np.where(over, (lane + 1 + actions) % self.network.n_lanes, lane)
        pos = np.where(over, pos - self.length, pos)
        return lane.astype(np.int32), pos.astype(np.float32)

    def _make(
        self,
        *,
        step,
        p_lane,
        p_pos,
        e_lane,
        e_pos,
        captured,
        action,
        reward,
        target,
        captures=(),
        terminated=False,
        truncated=False,
    ) -> StepFrame:
        n, m = len(p_lane), len(e_lane)
        dist = np.full(n, np.nan, np.float32)
        ok = target >= 0
        if ok.any():
            t = target[ok]
            dist[ok] = self._dist(p_lane[ok], p_pos[ok], e_lane[t], e_pos[t])
        return StepFrame(
            step=step,
            sim_time=float(step),
            pursuer_lane=p_lane,
            pursuer_pos=p_pos,
            pursuer_xy=self._xy(p_lane, p_pos),
            pursuer_speed=np.full(n, 40.0, np.float32),
            pursuer_angle=np.zeros(n, np.float32),
            pursuer_action=action.astype(np.int8),
            pursuer_reward=reward.astype(np.float32),
            pursuer_target=target.astype(np.int8),
            pursuer_distance=dist,
            evader_lane=e_lane,
            evader_pos=e_pos,
            evader_xy=self._xy(e_lane, e_pos),
            evader_speed=np.full(m, 30.0, np.float32),
            evader_angle=np.zeros(m, np.float32),
            evader_captured=captured.copy(),
            bv=self._rng.poisson(3.0, self.network.n_lanes).astype(np.int16),
            captures=tuple(captures),
            terminated=terminated,
            truncated=truncated,
        )

    # ------------------------------------------------------------------ protocol
    def reset(self, seed: int) -> StepFrame:
        self.resets += 1
        self._rng = np.random.default_rng(seed)
        n, m = self.scenario.n_pursuers, self.scenario.n_evaders
        half = self.network.n_lanes // 2
        self._captures: list[Capture] = []
        self._reward_sum = np.zeros(n, np.float32)
        self._frame = self._make(
            step=0,
            p_lane=np.zeros(n, np.int32),
            p_pos=np.linspace(0, 10, n).astype(np.float32),
            e_lane=(half + np.arange(m)).astype(np.int32) % self.network.n_lanes,
            e_pos=np.zeros(m, np.float32),
            captured=np.zeros(m, bool),
            action=np.full(n, -1),
            reward=np.zeros(n),
            target=np.full(n, -1),
        )
        return self._frame

    def step(self, actions: np.ndarray, targets: np.ndarray) -> StepFrame:
        f = self._frame
        if f is None or f.terminated or f.truncated:
            raise RuntimeError("step() after the episode ended; call reset()")
        self.steps += 1
        actions = np.asarray(actions, dtype=np.int64)
        targets = np.asarray(targets, dtype=np.int64)
        t = f.step + 1
        p_lane, p_pos = self._move(f.pursuer_lane, f.pursuer_pos, 40.0, actions)
        e_act = self._rng.integers(3, size=len(f.evader_lane))
        e_lane, e_pos = self._move(f.evader_lane, f.evader_pos, 30.0, e_act)
        captured = f.evader_captured.copy()
        e_lane = np.where(captured, f.evader_lane, e_lane).astype(np.int32)
        e_pos = np.where(captured, f.evader_pos, e_pos).astype(np.float32)
        caps = []
        for m in np.flatnonzero(~captured):
            near = np.flatnonzero(
                (p_lane == e_lane[m]) & (np.abs(p_pos - e_pos[m]) <= self.capture_gap)
            )
            if len(near):
                captured[m] = True
                caps.append(Capture(step=t, evader=int(m), capturers=tuple(int(x) for x in near)))
        reward = np.zeros(len(p_lane))
        captured_now = {c.evader for c in caps}
        for n in range(len(p_lane)):
            tg = int(targets[n])
            if tg in captured_now:
                reward[n] = self.v_reward
            elif tg >= 0:
                d0 = self._dist(
                    f.pursuer_lane[n : n + 1],
                    f.pursuer_pos[n : n + 1],
                    f.evader_lane[tg : tg + 1],
                    f.evader_pos[tg : tg + 1],
                )[0]
                d1 = self._dist(
                    p_lane[n : n + 1], p_pos[n : n + 1], e_lane[tg : tg + 1], e_pos[tg : tg + 1]
                )[0]
                reward[n] = -self.c * t / 100.0 + self.sigma * (d0 - d1) / 100.0
            else:
                reward[n] = -self.c * t / 100.0
        terminated = bool(captured.all())
        self._captures.extend(caps)
        self._reward_sum += reward.astype(np.float32)
        self._frame = self._make(
            step=t,
            p_lane=p_lane,
            p_pos=p_pos,
            e_lane=e_lane,
            e_pos=e_pos,
            captured=captured,
            action=actions,
            reward=reward,
            target=targets,
            captures=caps,
            terminated=terminated,
            truncated=(not terminated) and t >= self.max_steps,
        )
        return self._frame

    def summary(self) -> EpisodeSummary:
        f = self._frame
        if f is None:
            raise RuntimeError("summary() before reset()")
        return EpisodeSummary(
            steps=f.step,
            success=bool(f.evader_captured.all()),
            captures=list(self._captures),
            reward_per_agent=self._reward_sum.copy(),
        )
