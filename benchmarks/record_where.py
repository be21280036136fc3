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

import libsumo
import numpy as np

from pepcrl_tools.bench.ceiling import timed
from pepcrl_tools.bench.record import TimedSink, bench_setup, pass_orders
from pepcrl_tools.runner import run_episode
from recorders import RunWriter

PARTS = ("simulationStep", "world step, the rest", "reset", "policy", "writer", "loop, the rest")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--detail", default="agents", choices=("agents", "full"))
    ap.add_argument("--no-fsync", action="store_true", help="RunWriter(fsync=False)")
    args = ap.parse_args()
    setup = bench_setup(detail=args.detail)
    world, policy, config = setup.world, setup.policy, setup.config
    acc: dict[str, list[float]] = {}  # part -> [seconds, calls] (bench.ceiling.timed)
    for owner, attr, key in ((libsumo, "simulationStep", "simulationStep"),
                             (world, "step", "world step"), (world, "reset", "reset"),
                             (policy, "act", "policy")):  # fmt: skip
        setattr(owner, attr, timed(getattr(owner, attr), acc.setdefault(key, [0.0, 0.0])))
    acc["writer"] = [0.0, 0.0]

    def add(key: str, dt: float) -> None:
        acc[key][0] += dt

    rows: dict[str, list[dict[str, float]]] = {"plain": [], "recorded": []}
    with tempfile.TemporaryDirectory(prefix="pepcrl-record-where-") as tmp:
        run_dir = Path(tmp) / "run"
        manifest = {"bench": "record_where", "sim_config": config.to_dict()}
        with RunWriter(
            run_dir, manifest=manifest, net_xml=setup.net_xml, fsync=not args.no_fsync
        ) as w:
            run_episode(world, policy, 0)  # warm-up, untimed
            for k in range(args.episodes):
                for kind in pass_orders(k, ("plain", "recorded")):
                    for slot in acc.values():
                        slot[0] = slot[1] = 0.0
                    t = time.perf_counter()
                    if kind == "plain":
                        s = run_episode(world, policy, k)
                    else:
                        t0 = time.perf_counter()
                        ep = w.begin_episode(setup.meta(k, k))
                        add("writer", time.perf_counter() - t0)
                        sink = TimedSink(ep)
                        s = run_episode(world, policy, k, sink=sink)
                        add("writer", sink.seconds)
                        t0 = time.perf_counter()
                        ep.end(s)
                        add("writer", time.perf_counter() - t0)
                    total = time.perf_counter() - t
                    steps = max(s.steps, 1)
                    sec = {key: slot[0] for key, slot in acc.items()}
                    row = {
                        "simulationStep": sec["simulationStep"],
                        "world step, the rest": sec["world step"] - sec["simulationStep"],
                        "reset": sec["reset"],
                        "policy": sec["policy"],
                        "writer": sec["writer"],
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
