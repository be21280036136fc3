"""Why do evaluation episodes fail? A read of recorded evaluation runs (issue 12).

For each run, over its ``eval`` episodes: how many end without every evader caught, and
for each such episode the evaders left, the step of the last capture, how many pursuers
targeted each evader that was left (mean over the steps after that capture), the
closest any pursuer came to it then (metres, front to front), and the share of those
steps in which the pursuers' mean distance to it shrank. Beside it, the same figures
for the successful episodes' last evader (from the capture before the last one until
the last), and the share of steps each pursuer stood still (below 0.1 m/s), for both.

    .venv/bin/python experiments/failures.py RUN [RUN ...]
"""

from __future__ import annotations

import sys

import numpy as np

from recorders import open_run


def _chase(d, m: int, t0: int, t1: int) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    """(mean pursuers on evader m, closest approach, share of steps closing) over [t0, t1)."""
    on = (d.pursuer_target[t0:t1] == m).sum(axis=1)
    dist = np.linalg.norm(d.pursuer_xy[t0:t1] - d.evader_xy[t0:t1, m][:, None, :], axis=2)
    mean = dist.mean(axis=1)
    closing = float((np.diff(mean) < 0).mean()) if len(mean) > 1 else float("nan")
    return float(on.mean()), float(dist.min()), closing


def main(paths: list[str]) -> None:
    for path in paths:
        run = open_run(path)
        refs = [e for e in run.episodes if e.kind == "eval"]
        failed, won = [], []
        for d in run.iter_episode_data(refs):
            cap = np.asarray(d.evader_captured, bool)
            steps = len(cap)
            still = float((d.pursuer_speed < 0.1).mean())
            caught = cap.sum(axis=1)
            if cap[-1].all():
                # the last evader: from the capture before the last one to the end
                k = int(cap.shape[1])
                t_end = int(np.argmax(caught >= k))
                last = int(np.flatnonzero(~cap[t_end - 1])[0]) if t_end > 0 else 0
                t0 = int(np.argmax(caught >= k - 1)) if k > 1 else 0
                won.append((*_chase(d, last, t0, t_end + 1), t_end - t0, still))
                continue
            left = np.flatnonzero(~cap[-1]).tolist()
            t0 = int(np.argmax(caught == caught[-1]))
            chases = [_chase(d, m, t0, steps) for m in left]
            failed.append((d.ref.episode_id, int(caught[-1]), left, t0, chases, still))
        print(f"{path}: {len(failed)} of {len(refs)} episodes failed")
        for ep, n_caught, left, t0, chases, still in failed:
            parts = ", ".join(
                f"evader {m}: {on:.1f} pursuers on it, closest {near:.0f} m, closing {cl:.2f}"
                for m, (on, near, cl) in zip(left, chases, strict=True)
            )
            print(f"  episode {ep}: {n_caught} caught, the last at step {t0}; {parts}; "
                  f"still {still:.2f}")  # fmt: skip
        if won:
            a = np.nanmean(np.array(won), axis=0)
            print(f"  {len(won)} successes' last evader: {a[0]:.1f} pursuers on it, closest "
                  f"{a[1]:.0f} m, closing {a[2]:.2f}, caught {a[3]:.0f} steps after the one "
                  f"before; still {a[4]:.2f}")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
