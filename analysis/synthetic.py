"""Synthetic recorded runs, written through ``recorders``' writer without SUMO.

Tests and ``bench report`` need logs of many episodes fast; these are made-up
episodes on a real road network: pursuers and evaders drive along connected lanes,
background counts are Poisson with a few lanes loaded past the congestion threshold,
rewards are random, and success is drawn per episode. Every file is a genuine log
in the recorded format, so the report reads it exactly as it reads a real run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.types import Capture, EpisodeSummary, StepFrame
from recorders.writer import EpisodeKind, EpisodeMeta, RunWriter


@dataclass(frozen=True, kw_only=True)
class SyntheticRun:
    """What to write."""

    algo: str = "greedy"
    """Policy name stored in every episode."""
    map_name: str = "tiny"
    """Name stored as the episode's map."""
    scenario: str = "P3-E1"
    """'P{N}-E{M}'."""
    kind: EpisodeKind = "eval"
    """Episode kind: 'train', 'test' or 'eval'."""
    episodes: int = 5
    """Episodes per epoch (or in all, with epochs = 0)."""
    epochs: int = 0
    """With epochs > 0, that many epochs of ``episodes`` episodes each, epoch set."""
    seed: int = 0
    """Seed of the generator and of the first episode."""
    max_steps: int = 40
    """The world's step limit (stored in the manifest and every episode's sim config)."""
    success_rate: float = 0.5
    """Probability that an episode captures every evader before the limit."""
    attention: bool = False
    """Write a W_g per step (as the attention policies do)."""
    pn_updates: int = 0
    """PN updates written per epoch (for Fig. 5)."""
    rotate_bytes: int = 64 * 1024 * 1024
    """Rotate files past this size."""
    sim_fields: tuple[tuple[str, Any], ...] = ()
    """Other SimConfig fields to store, as (name, value) pairs (e.g. n_background)."""


def write_run(run_dir: Path, net_xml: Path | bytes, spec: SyntheticRun) -> Path:
    """Write a run folder at ``run_dir`` (which must not hold a run); returns it."""
    data = net_xml if isinstance(net_xml, bytes) else Path(net_xml).read_bytes()
    net = RoadNetwork.from_bytes(data)
    sc = Scenario.parse(spec.scenario)
    cfg = SimConfig(max_steps=spec.max_steps, **dict(spec.sim_fields))
    rng = np.random.default_rng(spec.seed)
    manifest = {
        "run_id": run_dir.name,
        "algo": spec.algo,
        "map_name": spec.map_name,
        "scenario": spec.scenario,
        "seed": spec.seed,
        "sim_config": cfg.to_dict(),
        "synthetic": True,
    }
    epochs = [-1] if spec.epochs <= 0 else list(range(spec.epochs))
    congested = rng.choice(net.n_lanes, size=max(1, net.n_lanes // 10), replace=False)
    episode_id = 0
    update = 0
    with RunWriter(run_dir, manifest=manifest, net_xml=data, fsync=False,
                   rotate_bytes=spec.rotate_bytes, wall_times=False) as run:
        for epoch in epochs:
            for _ in range(spec.episodes):
                meta = EpisodeMeta(
                    run_id=run.run_id, episode_id=episode_id, seed=spec.seed + episode_id,
                    map_name=spec.map_name, map_sha256=net.sha256, scenario=spec.scenario,
                    n_pursuers=sc.n_pursuers, n_evaders=sc.n_evaders, algo=spec.algo,
                    kind=spec.kind, epoch=epoch, sim_config=cfg.to_dict(),
                )
                _episode(run, meta, net, cfg, rng, spec, congested)
                episode_id += 1
            for _ in range(spec.pn_updates):
                loss = float(1.0 / (1 + max(epoch, 0)) + 0.05 * rng.random())
                run.write_pn_update(update=update, epoch=epoch, pn_loss=loss,
                                    delta_r=rng.normal(size=sc.n_pursuers))
                update += 1
    return run_dir


def _episode(run: RunWriter, meta: EpisodeMeta, net: RoadNetwork, cfg: SimConfig,
             rng: np.random.Generator, spec: SyntheticRun, congested: np.ndarray) -> None:
    n, m, lanes = meta.n_pursuers, meta.n_evaders, net.n_lanes
    success = bool(rng.random() < spec.success_rate)
    limit = cfg.max_steps
    steps = int(rng.integers(max(2, limit // 4), limit)) if success else limit
    capture_steps = np.sort(rng.integers(1, steps + 1, size=m))
    capture_steps[-1] = steps
    walkers = [_Walker(net, rng) for _ in range(n + m)]
    ep = run.begin_episode(meta)
    totals = np.zeros(n, np.float64)
    captured = np.zeros(m, bool)
    caps: list[Capture] = []
    for t in range(steps + 1):
        states = [w.state() if t == 0 else w.advance(10.0) for w in walkers]
        lane = np.array([s[0] for s in states], np.int32)
        pos = np.array([s[1] for s in states], np.float32)
        xy = np.array([s[2] for s in states], np.float32)
        new = [Capture(step=t, evader=e, capturers=(int(rng.integers(n)),))
               for e in range(m) if success and not captured[e] and capture_steps[e] == t]
        for c in new:
            captured[c.evader] = True
        caps += new
        reward = np.zeros(n, np.float32) if t == 0 else rng.normal(0.0, 1.0, n).astype(np.float32)
        totals += reward
        bv = rng.poisson(3.0, lanes).astype(np.int16)
        bv[congested] += 10
        frame = StepFrame(
            step=t, sim_time=float(t), pursuer_lane=lane[:n], pursuer_pos=pos[:n],
            pursuer_xy=xy[:n], pursuer_speed=np.full(n, 10, np.float32),
            pursuer_angle=np.zeros(n, np.float32),
            pursuer_action=np.full(n, -1 if t == 0 else 1, np.int8), pursuer_reward=reward,
            pursuer_target=(np.arange(n) % m).astype(np.int8),
            pursuer_distance=np.ones(n, np.float32), evader_lane=lane[n:], evader_pos=pos[n:],
            evader_xy=xy[n:], evader_speed=np.full(m, 10, np.float32),
            evader_angle=np.zeros(m, np.float32), evader_captured=captured.copy(), bv=bv,
            captures=tuple(new), terminated=bool(captured.all()),
            truncated=t == cfg.max_steps and not captured.all(),
        )
        att = rng.dirichlet(np.ones(m), size=n).astype(np.float32) if spec.attention else None
        ep.write_step(frame, attention=att)
    ep.end(EpisodeSummary(steps=steps, success=success, captures=caps,
                          reward_per_agent=totals.astype(np.float32)))


class _Walker:
    """A vehicle that drives along connected lanes at a fixed speed."""

    def __init__(self, net: RoadNetwork, rng: np.random.Generator) -> None:
        self.net, self.rng = net, rng
        self.lane = int(rng.integers(net.n_lanes))
        self.pos = 0.0

    def state(self) -> tuple[int, float, np.ndarray]:
        shape = self.net.lanes[self.lane].shape
        seg = np.linalg.norm(np.diff(shape, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        d = min(self.pos, cum[-1])
        x = np.interp(d, cum, shape[:, 0])
        y = np.interp(d, cum, shape[:, 1])
        return self.lane, self.pos, np.array([x, y])

    def advance(self, dist: float) -> tuple[int, float, np.ndarray]:
        self.pos += dist
        length = self.net.lanes[self.lane].length
        if self.pos >= length:
            nxt = np.flatnonzero(self.net.rt[self.lane])
            if nxt.size:
                self.lane = int(self.rng.choice(nxt))
                self.pos -= length
            else:
                self.pos = length
        return self.state()
