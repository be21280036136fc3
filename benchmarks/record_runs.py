"""``bench record`` run several times: every run's overhead figures, then their median.

    .venv/bin/python benchmarks/record_runs.py [--runs 3] [--episodes 20] [--detail full]
        [--baseline-detail agents] [--map grid3x3]

Each run is one ``pepcrl_tools.bench.record.run`` (grid3x3 P6-E3 greedy, recorded at
``--detail``, its episodes played with and without recording in alternating order, the
pass without recording at ``--baseline-detail``); the load average is printed beside
each run.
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
    ap.add_argument("--detail", default="full", choices=("full", "agents"))
    ap.add_argument("--baseline-detail", default="agents", choices=("full", "agents"))
    ap.add_argument("--map", default="grid3x3")
    args = ap.parse_args()
    totals, medians = [], []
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
    print(f"overhead over {args.runs} runs: median {statistics.median(totals):+.2f} % "
          f"(min {min(totals):+.2f}, max {max(totals):+.2f}); per-episode medians "
          f"{', '.join(f'{m:+.2f}' for m in medians)} %")  # fmt: skip


if __name__ == "__main__":
    main()
