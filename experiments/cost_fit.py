"""How a sweep's finished cells compare with ``sweep --dry-run``'s cost model, and the
rates that would have fitted them.

For every finished cell of DIR it prints the model's training and evaluation seconds
(``pepcrl_tools.sweep.cost.estimate``) beside what the cell took (its state's
``train_s`` and ``eval_s``). Then, by algorithm:

- the ratio took / estimate, for training and for evaluation;
- the gradient-step rate (``GRAD_S``, seconds per step of all pursuers at P6-E3) that
  fits its training runs best, by least squares through the origin, with the model's
  episode part of each training run held fixed.

The cells of a sweep ran beside each other (``--workers K``), so the fitted figures are
rates under that load, not the idle-core rates of the module's doc.

    .venv/bin/python experiments/cost_fit.py runs/table3-s15
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

from pepcrl_tools.sim.config import Scenario
from pepcrl_tools.sweep.cost import GRAD_S, estimate
from pepcrl_tools.sweep.driver import read_state, recorded_cells


def main() -> int:
    out = Path(sys.argv[1])
    # by algorithm: (estimated train, took, estimated eval, took, P6-E3-equivalent grad steps)
    rows: dict[str, list[tuple[float, float, float, float, float]]] = defaultdict(list)
    print(f"{'cell':<40} {'train est':>9} {'took':>7} {'eval est':>9} {'took':>7}")
    for cell in recorded_cells(out):
        result = read_state(out, cell).get("result")
        if not result:
            continue
        cost = estimate(cell)
        train, ev = float(result.get("train_s", 0)), float(result.get("eval_s", 0))
        x = cost.grad_steps * Scenario.parse(cell.scenario).n_pursuers / 6
        est_t, est_e = cost.train_seconds, cost.eval_seconds
        rows[cell.algo].append((est_t, train, est_e, ev, x))
        print(f"{cell.id:<40} {est_t:9.0f} {train:7.0f} {est_e:9.0f} {ev:7.0f}")
    print()
    print(f"{'algo':<10} {'cells':>5} {'train x':>8} {'eval x':>7} {'GRAD_S':>7} {'fit':>7}")
    for algo in sorted(rows):
        r = rows[algo]
        est_t, took_t = sum(a[0] for a in r), sum(a[1] for a in r)
        est_e, took_e = sum(a[2] for a in r), sum(a[3] for a in r)
        rate = GRAD_S.get(algo, 0.05)  # estimate()'s rate for an algorithm not listed
        # what the gradient steps took, once the model's episode part is taken off
        sxx = sum(x * x for *_, x in r)
        g = (
            sum(x * (took - (est - x * rate)) for est, took, _, _, x in r) / sxx
            if sxx
            else float("nan")
        )
        tx = f"{took_t / est_t:8.2f}" if est_t > 0 else f"{'-':>8}"
        print(
            f"{algo:<10} {len(r):5d} {tx} {took_e / est_e:7.2f} "
            f"{GRAD_S.get(algo, float('nan')):7.3f} {g:7.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
