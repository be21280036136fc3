"""Where the recorded pass of ``bench record`` spends the time the plain one does not
(issue 17, line 2).

``bench record`` times whole episodes; the writer's own calls (``writer_parts.py``)
account for only part of the difference. Here the same seeded greedy episodes (grid3x3
P6-E3, both passes at ``--detail``, default ``agents``) are played without and with a
``RunWriter`` in the order ``bench record`` uses (``pass_orders``), and each pass is split
into: SUMO's ``simulationStep()``, the rest of ``PursuitWorld.step``, the reset, the
policy's ``act``, the writer's calls (``write_step``, ``begin_episode``, ``end``) and the
rest of the episode loop. Printed per pass in microseconds per step (median over the
episodes), and the paired per-episode difference (recorded less plain) of each part with
its quartiles: a part that is slower in the recorded pass although it does the same
work is slowed by the writer beside it (its thread, its memory traffic).

    .venv/bin/python benchmarks/record_where.py [--episodes 20] [--detail agents] [--no-fsync]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import libsumo
import numpy as np

import maps
from pepcrl_tools.agents.heuristics import make_heuristic
from pepcrl_tools.bench.record import pass_orders
from pepcrl_tools.runner import run_episode
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.world import PursuitWorld
from recorders import RunWriter, map_sha256, stepcodec

PARTS = ("simulationStep", "world step, the rest", "reset", "policy", "writer", "loop, the rest")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--detail", default="agents", choices=("agents", "full"))
    ap.add_argument("--no-fsync", action="store_true", help="RunWriter(fsync=False)")
    args = ap.parse_args()
    net_file, n_bg, name = maps.resolve("grid3x3")
    net_xml = Path(net_file).read_bytes()
    net = RoadNetwork.from_bytes(net_xml, name=net_file)
    sc = Scenario.parse("P6-E3")
    config = SimConfig(detail=args.detail)
    world = PursuitWorld(net, sc, config, n_background=n_bg)
    policy = make_heuristic("greedy", net, sc, 0)
    acc: dict[str, float] = {}

    def add(key: str, dt: float) -> None:
        acc[key] = acc.get(key, 0.0) + dt

    def timed(owner: Any, attr: str, key: str) -> None:
        f = getattr(owner, attr)

        def run(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                add(key, time.perf_counter() - t)

        setattr(owner, attr, run)

    timed(libsumo, "simulationStep", "simulationStep")
    timed(world, "step", "world step")
    timed(world, "reset", "reset")
    timed(policy, "act", "policy")

    class Sink:
        def __init__(self, ep: Any) -> None:
            self.ep = ep

        def write_step(self, frame: Any, *a: Any, **k: Any) -> None:
            t = time.perf_counter()
            self.ep.write_step(frame, *a, **k)
            add("writer", time.perf_counter() - t)

    rows: dict[str, list[dict[str, float]]] = {"plain": [], "recorded": []}
    sha = map_sha256(net_xml)
    stepcodec.library()
    with tempfile.TemporaryDirectory(prefix="pepcrl-record-where-") as tmp:
        manifest = {"seed": 0, "map_name": name, "scenario": sc.name, "algo": "greedy",
                    "sim_config": config.to_dict(), "bench": "record_where"}  # fmt: skip
        run_dir = Path(tmp) / "run"
        with RunWriter(run_dir, manifest=manifest, net_xml=net_xml, fsync=not args.no_fsync) as w:
            run_episode(world, policy, 0)  # warm-up, untimed
            for k in range(args.episodes):
                for kind in pass_orders(k, ("plain", "recorded")):
                    acc.clear()
                    t = time.perf_counter()
                    if kind == "plain":
                        s = run_episode(world, policy, k)
                    else:
                        t0 = time.perf_counter()
                        ep = w.begin_episode({"run_id": "run", "episode_id": k, "seed": k,
                                              "map_name": name, "map_sha256": sha,
                                              "scenario": sc, "algo": "greedy", "kind": "eval",
                                              "sim_config": config})  # fmt: skip
                        add("writer", time.perf_counter() - t0)
                        s = run_episode(world, policy, k, sink=Sink(ep))
                        t0 = time.perf_counter()
                        ep.end(s)
                        add("writer", time.perf_counter() - t0)
                    total = time.perf_counter() - t
                    steps = max(s.steps, 1)
                    row = {
                        "simulationStep": acc.get("simulationStep", 0.0),
                        "world step, the rest": acc.get("world step", 0.0)
                        - acc.get("simulationStep", 0.0),
                        "reset": acc.get("reset", 0.0),
                        "policy": acc.get("policy", 0.0),
                        "writer": acc.get("writer", 0.0),
                    }
                    row["loop, the rest"] = total - sum(row.values())
                    row["TOTAL"] = total
                    rows[kind].append({key: v / steps * 1e6 for key, v in row.items()})
    world.close()
    print(
        f"grid3x3 P6-E3 greedy, detail {args.detail}, {args.episodes} episodes"
        f"{', no fsync' if args.no_fsync else ''}: us per step"
    )
    print(
        f"  {'part':22s} {'plain':>8s} {'recorded':>9s}   recorded - plain, paired "
        f"(median, quartiles)"
    )
    for key in (*PARTS, "TOTAL"):
        p = [r[key] for r in rows["plain"]]
        q = [r[key] for r in rows["recorded"]]
        d = [b - a for a, b in zip(p, q, strict=True)]
        q1, q3 = np.percentile(d, [25, 75])
        print(
            f"  {key:22s} {statistics.median(p):8.1f} {statistics.median(q):9.1f}   "
            f"{statistics.median(d):+7.1f} ({q1:+.1f} to {q3:+.1f})"
        )
    tot = [(b["TOTAL"] - a["TOTAL"]) / a["TOTAL"] * 100
           for a, b in zip(rows["plain"], rows["recorded"], strict=True)]  # fmt: skip
    print(f"  overhead per episode: median {statistics.median(tot):+.2f} %")


if __name__ == "__main__":
    main()
