"""Do the tests catch the five learning-maths bugs of issue 12? Reapplies each one-line
mutation to ``pepcrl_tools/agents/pepcrl.py`` in turn, runs the learning tests, and
prints whether they failed (killed) or passed (survived). The file is restored after
each run, also on Ctrl-C.

    .venv/bin/python benchmarks/mutation_check.py
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "pepcrl_tools" / "agents" / "pepcrl.py"
TESTS = ["tests/test_learning_maths.py", "tests/test_agents.py"]

MUTATIONS: list[tuple[str, str, str]] = [
    (
        "online network in the bootstrap",
        "q_next_NBA = self.q_target(s_next",
        "q_next_NBA = self.q_net(s_next",
    ),
    (
        "IS weights dropped from the loss",
        "(0.5 * weights_NB * delta_NB.pow(2))",
        "(0.5 * delta_NB.pow(2))",
    ),
    (
        "soft target update removed",
        "soft_update_(self.q_target, self.q_net, self.spec.dqn.tau)",
        "pass",
    ),
    (
        "uniform draws instead of the PN's probabilities",
        "replace=True, p=probs[n]",
        "replace=True, p=None",
    ),
    (
        "bootstrap sign flipped",
        "y_NB = reward + disc * not_term",
        "y_NB = reward - disc * not_term",
    ),
]


def main() -> int:
    original = TARGET.read_text()
    survived = 0
    try:
        for name, old, new in MUTATIONS:
            if original.count(old) != 1:
                print(f"{name}: the line to mutate is not found once (code changed?)")
                survived += 1
                continue
            TARGET.write_text(original.replace(old, new))
            proc = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *TESTS],
                cwd=ROOT,
                capture_output=True,
                text=True,
            )
            killed = proc.returncode != 0
            survived += not killed
            lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED")]
            print(f"{'killed  ' if killed else 'SURVIVED'} {name}: {lines[0] if lines else ''}")
    finally:
        TARGET.write_text(original)
    print(f"{len(MUTATIONS) - survived} of {len(MUTATIONS)} mutations killed")
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main())
