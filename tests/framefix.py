"""The committed frames fixture: short seeded greedy episodes, stored field by field.

``tests/fixtures/frames.npz`` holds every :class:`StepFrame` field of each episode in
:data:`EPISODES` (one array per field and episode, frames stacked; background positions
concatenated with per-frame row offsets; captures as (step, evader, capturer bitmask)
rows) and the sha256 of the MCAP log of the same episode. ``test_frames_fixture.py``
replays the episodes and compares them field by field, so any change to the world's
step or to the writer that alters a frame or a log byte fails the default suite.

Regenerate (only when a change of frames is intended, and say so in the commit):
``.venv/bin/python tests/framefix.py``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import sys
from pathlib import Path
from typing import Any

import numpy as np

FIXTURE = Path(__file__).parent / "fixtures" / "frames.npz"
EPISODES = (
    # (map, scenario, seed, max_steps, detail, background_jam_time)
    ("tiny", "P3-E1", 3, 200, "full", 120.0),
    ("grid3x3", "P6-E3", 11, 60, "full", 120.0),
    ("grid3x3", "P4-E2", 5, 40, "agents", 120.0),
    # a 10 s jam fuse: background vehicles are taken out of queues at red lights all
    # the time, so the un-jam path (its waiting-time reads) is held to its frames too
    ("grid3x3", "P6-E3", 2, 80, "full", 10.0),
)
_SCALARS = ("step", "sim_time", "teleports", "agent_teleports", "terminated", "truncated")


def play(
    map_name: str, scenario: str, seed: int, max_steps: int, detail: str, jam: float
) -> tuple[list, str]:
    """The frames of one greedy episode and the sha256 of its MCAP log (its summary
    counts the un-jams)."""
    import maps
    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.runner import run_episode
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
    from pepcrl_tools.sim.world import PursuitWorld
    from recorders.writer import LogWriter

    path, n_bg, name = maps.resolve(map_name)
    net_xml = Path(path).read_bytes()
    net = RoadNetwork.from_bytes(net_xml, name=path)
    sc = Scenario.parse(scenario)
    config = SimConfig(max_steps=max_steps, detail=detail, background_jam_time=jam)  # type: ignore[arg-type]
    world = PursuitWorld(net, sc, config, n_background=n_bg)
    policy = make_heuristic("greedy", net, sc, seed)
    frames: list[Any] = []
    buf = io.BytesIO()
    try:
        with LogWriter(buf, run_id="fixture", net_xml=net_xml, wall_times=False) as log:
            ep = log.begin_episode(
                {
                    "run_id": "fixture",
                    "episode_id": 0,
                    "seed": seed,
                    "map_name": name,
                    "map_sha256": hashlib.sha256(net_xml).hexdigest(),
                    "scenario": sc,
                    "algo": "greedy",
                    "kind": "eval",
                    "sim_config": config,
                }  # fmt: skip
            )

            class Sink:
                def write_step(self, frame: Any, *args: Any, **kwargs: Any) -> None:
                    frames.append(frame)
                    ep.write_step(frame, *args, **kwargs)

            summary = run_episode(world, policy, seed, sink=Sink())
            summary.wall_time_s = 0.0
            ep.end(summary)
            print(f"  {map_name} seed {seed}: {summary.background_unjams} un-jams")
    finally:
        world.close()
    return frames, hashlib.sha256(buf.getvalue()).hexdigest()


def pack(frames: list, prefix: str) -> dict[str, np.ndarray]:
    """One array per StepFrame field (keys ``prefix/field``)."""
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(frames[0]):
        vals = [getattr(fr, f.name) for fr in frames]
        key = f"{prefix}/{f.name}"
        if f.name == "background_xy":
            if vals[0] is None:
                out[key] = np.zeros((0, 2), np.float32)
                out[key + "_rows"] = np.full(len(vals), -1, np.int64)
            else:
                out[key] = np.concatenate(vals)
                out[key + "_rows"] = np.array([len(v) for v in vals], np.int64)
        elif f.name == "captures":
            rows = [(c.step, c.evader, sum(1 << p for p in c.capturers)) for v in vals for c in v]
            out[key] = np.array(rows, np.int64).reshape(-1, 3)
        elif f.name in _SCALARS:
            out[key] = np.array(vals)
        else:
            out[key] = np.stack(vals)
    return out


def write() -> None:
    arrays: dict[str, np.ndarray] = {}
    for k, spec in enumerate(EPISODES):
        frames, digest = play(*spec)
        arrays.update(pack(frames, f"ep{k}"))
        arrays[f"ep{k}/log_sha256"] = np.array(digest)
        print(f"episode {k} {spec}: {len(frames)} frames, log sha256 {digest}")
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FIXTURE, **arrays)  # type: ignore[arg-type]
    print(f"wrote {FIXTURE} ({FIXTURE.stat().st_size:,} bytes)")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    write()
