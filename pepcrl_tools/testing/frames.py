"""Synthetic episodes with the shapes and dtypes of the real world, for tests and benches.

The values are random but plausible (positions drift, rewards follow eq. 14's scale);
nothing here simulates traffic.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from pepcrl_tools.sim.types import Capture, EpisodeSummary, StepFrame


def synthetic_frames(
    *,
    n_pursuers: int = 6,
    n_evaders: int = 3,
    n_lanes: int = 48,
    steps: int = 50,
    n_background: int | None = 240,
    seed: int = 0,
) -> Iterator[StepFrame]:
    """Frames 0..steps of one made-up episode (``background_xy`` None if n_background is None)."""
    rng = np.random.default_rng(seed)
    n, m = n_pursuers, n_evaders
    pxy = rng.uniform(0, 1500, (n, 2)).astype(np.float32)
    exy = rng.uniform(0, 1500, (m, 2)).astype(np.float32)
    captured = np.zeros(m, bool)
    for t in range(steps + 1):
        pxy = (pxy + rng.normal(0, 10, (n, 2))).astype(np.float32)
        exy = (exy + rng.normal(0, 10, (m, 2))).astype(np.float32)
        captures: tuple[Capture, ...] = ()
        if t > 0 and t % 17 == 0 and not captured.all():
            e = int(np.flatnonzero(~captured)[0])
            captured[e] = True
            captures = (Capture(step=t, evader=e, capturers=(t % n, (t + 1) % n)),)
        target = rng.integers(-1, m, n).astype(np.int8) if t > 0 else np.full(n, -1, np.int8)
        dist = rng.uniform(0, 800, n).astype(np.float32)
        dist[target < 0] = np.nan
        yield StepFrame(
            step=t,
            sim_time=50.0 + t,
            pursuer_lane=rng.integers(0, n_lanes, n).astype(np.int32),
            pursuer_pos=rng.uniform(0, 500, n).astype(np.float32),
            pursuer_xy=pxy,
            pursuer_speed=rng.uniform(0, 20, n).astype(np.float32),
            pursuer_angle=rng.uniform(0, 360, n).astype(np.float32),
            pursuer_action=(rng.integers(0, 3, n) if t > 0 else np.full(n, -1)).astype(np.int8),
            pursuer_reward=(rng.normal(0, 2, n) if t > 0 else np.zeros(n)).astype(np.float32),
            pursuer_target=target,
            pursuer_distance=dist,
            evader_lane=rng.integers(0, n_lanes, m).astype(np.int32),
            evader_pos=rng.uniform(0, 500, m).astype(np.float32),
            evader_xy=exy,
            evader_speed=rng.uniform(0, 20, m).astype(np.float32),
            evader_angle=rng.uniform(0, 360, m).astype(np.float32),
            evader_captured=captured.copy(),
            bv=rng.poisson(5, n_lanes).astype(np.int16),
            background_xy=None
            if n_background is None
            else rng.uniform(0, 1500, (n_background, 2)).astype(np.float32),
            captures=captures,
            teleports=int(rng.integers(0, 2)) if t % 29 == 0 else 0,
            agent_teleports=0,
            terminated=bool(captured.all()) and t == steps,
            truncated=t == steps and not captured.all(),
        )


def summarize(frames: list[StepFrame], wall_time_s: float = 0.0) -> EpisodeSummary:
    """The summary the world would give for these frames."""
    last = frames[-1]
    return EpisodeSummary(
        steps=last.step,
        success=bool(last.evader_captured.all()),
        captures=[c for f in frames for c in f.captures],
        reward_per_agent=np.sum([f.pursuer_reward for f in frames], axis=0).astype(np.float32),
        teleports=sum(f.teleports for f in frames),
        agent_teleports=sum(f.agent_teleports for f in frames),
        wall_time_s=wall_time_s,
    )
