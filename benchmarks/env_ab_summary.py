"""Median, min and max of each side's world / bare ratio over the rounds of an
``env_ab.sh`` log (its "LABEL round K (load L): map/detail R (S steps/s), ..." lines).

    .venv/bin/python benchmarks/env_ab_summary.py LOG
"""

from __future__ import annotations

import re
import statistics
import sys

ROUND = re.compile(r"(\S+) round \d+ \(load [\d.]+\): (.*)")
FIGURE = re.compile(r"(\w+/\w+) ([\d.]+) \(")


def main() -> None:
    ratios: dict[tuple[str, str], list[float]] = {}
    with open(sys.argv[1]) as log:
        for line in log:
            m = ROUND.match(line)
            if m:
                for key, value in FIGURE.findall(m.group(2)):
                    ratios.setdefault((key, m.group(1)), []).append(float(value))
    for (key, side), rs in sorted(ratios.items()):
        print(
            f"{key:16} {side:10} median {statistics.median(rs):.3f} "
            f"min {min(rs):.3f} max {max(rs):.3f} over {len(rs)} rounds"
        )


if __name__ == "__main__":
    main()
