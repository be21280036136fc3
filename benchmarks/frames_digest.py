"""One sha256 per seeded greedy episode over every StepFrame field and the summary's
counts: run it with the code of two commits and compare the lines (issue 17, item 5).

The frames fixture (``tests/test_frames_fixture.py``) holds four short episodes; this
plays whole ones (800 steps at most) on the maps ``bench env`` times, at detail
``full`` (background positions included) with the default jam fuse, so a change to
the world's step that moves one value in a long episode shows. Wall times are left out.

    PYTHONPATH=SRC .venv/bin/python benchmarks/frames_digest.py [--seeds 4] [--jam 120] [MAP ...]

(``--jam 10``: background vehicles are taken out of queues at red lights all the time,
which runs the un-jam path's waiting-time reads on every poll.)
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
from typing import Any

import numpy as np


def _feed(h: Any, value: Any) -> None:
    if isinstance(value, np.ndarray):
        h.update(str((value.dtype.str, value.shape)).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, tuple | list):
        h.update(b"[")
        for v in value:
            _feed(h, v)
        h.update(b"]")
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            if f.name != "wall_time_s":
                h.update(f.name.encode())
                _feed(h, getattr(value, f.name))
    else:
        h.update(repr(value).encode())


def main() -> None:
    import maps
    import pepcrl_tools
    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.runner import run_episode
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
    from pepcrl_tools.sim.world import PursuitWorld

    ap = argparse.ArgumentParser()
    ap.add_argument("maps", nargs="*", default=["grid3x3", "grid4x5", "city"])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--detail", default="full")
    ap.add_argument("--jam", type=float, default=120.0, help="background_jam_time, seconds")
    args = ap.parse_args()
    print(f"# code from {pepcrl_tools.__file__}")
    sc = Scenario.parse("P6-E3")
    for name in args.maps:
        path, n_bg, _ = maps.resolve(name)
        net = RoadNetwork.from_file(path)
        config = SimConfig(detail=args.detail, background_jam_time=args.jam)  # type: ignore[arg-type]
        world = PursuitWorld(net, sc, config, n_background=n_bg)
        try:
            for seed in range(args.seeds):
                h = hashlib.sha256()
                policy = make_heuristic("greedy", net, sc, seed)
                summary = run_episode(world, policy, seed, on_step=lambda f, _d, h=h: _feed(h, f))
                _feed(h, summary)
                print(f"{name} seed {seed}: {summary.steps} steps, {h.hexdigest()[:16]}")
        finally:
            world.close()


if __name__ == "__main__":
    main()
