"""What a policy does in its logged episodes: the share of each turn and how much of the
map its pursuers cover. A collapsed policy shows up at once (one turn always taken, a
handful of lanes visited: the pursuers circle one block).

    .venv/bin/python experiments/action_shares.py RUN [RUN ...] [--episodes K]

For each run: over its first K episodes (default 10), the share of left, straight and
right among the pursuers' decisions (frames after the reset), the distinct lanes the
pursuers were on, and the run's SR over those episodes; where the log holds the policy's
outputs (an actor's action probabilities, else Q-values), how much they move with the
state: their standard deviation over the frames, per pursuer and action, averaged (0:
the policy answers every state alike).
"""

from __future__ import annotations

import argparse

import numpy as np

from recorders.reader import open_run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--episodes", type=int, default=10)
    args = ap.parse_args()
    for path in args.runs:
        run = open_run(path)
        counts = np.zeros(3, np.int64)
        lanes: set[int] = set()
        eps = run.episodes[: args.episodes]
        wins = 0
        spread: list[float] = []
        kind = ""
        for ep in eps:
            data = run.load_episode(ep)
            frames = [data.frame(i) for i in range(data.n_frames)]
            acts = np.concatenate([f.pursuer_action for f in frames[1:]]).astype(np.int64)
            counts += np.bincount(acts[acts >= 0], minlength=3)[:3]
            lanes.update(np.concatenate([f.pursuer_lane for f in frames]).tolist())
            wins += bool(frames[-1].terminated)
            out = data.action_probs if data.action_probs is not None else data.q_values
            if out is not None:
                kind = "action probs" if data.action_probs is not None else "Q-values"
                rows = out[~np.isnan(out).any(axis=(1, 2))]  # (frames with outputs, N, A)
                if len(rows) > 1:
                    spread.append(float(rows.std(axis=0).mean()))
        share = counts / max(int(counts.sum()), 1)
        print(f"{path}: {len(eps)} episodes, SR {wins / max(len(eps), 1):.2f}; turns "
              f"left {share[0]:.3f} straight {share[1]:.3f} right {share[2]:.3f}; "
              f"{len(lanes - {-1})} distinct lanes"
              + (f"; {kind} sd over frames {np.mean(spread):.4f}" if spread else ""))  # fmt: skip


if __name__ == "__main__":
    main()
