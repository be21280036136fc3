"""``bench record`` run several times: every run's overhead figures, then their median.

    .venv/bin/python benchmarks/record_runs.py [--runs 3] [--episodes 20] [--detail agents]
        [--baseline-detail agents] [--map grid3x3]

Each run is one ``pepcrl_tools.bench.record.run`` (grid3x3 P6-E3 greedy, recorded at
``--detail``, its episodes played with and without recording in alternating order, the
pass without recording at ``--baseline-detail``); the load average is printed beside
each run. Where the two details differ, each episode is also played unrecorded at
``--detail``, and the overhead against that pass (the writer's alone) is printed too.
"""

from __future__ import annotations

import argparse
import os
import statistics

from pepcrl_tools.bench.record import run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--detail", default="agents", choices=("full", "agents"))
    ap.add_argument("--baseline-detail", default="agents", choices=("full", "agents"))
    ap.add_argument("--map", default="grid3x3")
    args = ap.parse_args()
    totals, medians, writer_only = [], [], []
    for r in range(args.runs):
        load = os.getloadavg()[0]
        b = run(map_name=args.map, episodes=args.episodes, encodings=False, detail=args.detail,
                baseline_detail=args.baseline_detail)  # fmt: skip
        per = b.episodes or 1
        totals.append(b.overhead_pct)
        medians.append(b.median_overhead_pct)
        print(f"run {r + 1} (load {load:.2f}): baseline (detail {b.baseline_detail}, no "
              f"recording) {b.plain_seconds / per:.3f} s/episode, recording (detail "
              f"{b.detail}) {b.recorded_seconds / per:.3f} s/episode; overhead "
              f"{b.overhead_pct:+.2f} % (median over episodes {b.median_overhead_pct:+.2f} %); "
              f"writer {b.writer_seconds / max(b.frames, 1) * 1e6:.0f} us/step; "
              f"steps match: {b.steps_match}", flush=True)  # fmt: skip
        q1, q3 = b.overhead_quartiles_pct
        print(f"  per-episode quartiles {q1:+.2f} to {q3:+.2f} %", flush=True)
        if b.same_detail_seconds is not None:
            wm = b.same_detail_median_pct
            assert wm is not None
            writer_only.append(wm)
            print(f"  against detail {b.detail} unrecorded ({b.same_detail_seconds / per:.3f} "
                  f"s/episode): overhead {b.same_detail_overhead_pct:+.2f} % (median over "
                  f"episodes {wm:+.2f} %)", flush=True)  # fmt: skip
    print(f"overhead over {args.runs} runs: median {statistics.median(totals):+.2f} % "
          f"(min {min(totals):+.2f}, max {max(totals):+.2f}); per-episode medians "
          f"{', '.join(f'{m:+.2f}' for m in medians)} %")  # fmt: skip
    if writer_only:
        print(f"against detail {args.detail} unrecorded (the writer alone): per-episode "
              f"medians {', '.join(f'{m:+.2f}' for m in writer_only)} %")  # fmt: skip


if __name__ == "__main__":
    main()
