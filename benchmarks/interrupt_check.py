"""Ctrl-C, SIGTERM and SIGKILL against `record --workers 2` (issue 15, item 1).

Starts `pepcrl-tools record --map tiny --scenario P2-E1 --episodes 60 --workers 2` in its
own process group, waits until 2 episodes are on disk, then sends the signal (SIGINT and
SIGTERM to the whole group, as a terminal or a job manager does; SIGKILL to the parent
alone) and prints, per signal: the exit code, the seconds until the parent exited, the
processes of the group still running 3 s later, and the episodes kept on disk.

    .venv/bin/python benchmarks/interrupt_check.py
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_hardening_interrupt import _group, _start, _wait_for_episodes  # noqa: E402

from recorders import open_run  # noqa: E402


def main() -> None:
    root = Path(tempfile.mkdtemp(prefix="interrupt-"))
    print(f"{'signal':8} {'to':6} {'exit':>5} {'seconds':>8} {'left after 3 s':>15} {'kept':>5}")
    for sig, group in ((signal.SIGINT, True), (signal.SIGTERM, True), (signal.SIGKILL, False)):
        out = root / sig.name
        proc = _start(out)
        workers = _wait_for_episodes(proc, out)
        t0 = time.monotonic()
        (os.killpg if group else os.kill)(proc.pid, sig)
        try:
            proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
        took = time.monotonic() - t0
        time.sleep(3)
        left = [p for p in [proc.pid, *workers, *_group(proc.pid)] if _running(p)]
        kept = len(open_run(out).episodes)
        print(f"{sig.name:8} {'group' if group else 'parent':6} {proc.returncode:>5} "
              f"{took:>8.2f} {len(set(left)):>15} {kept:>5}")  # fmt: skip


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


if __name__ == "__main__":
    main()
