"""T3OMVP's gradient step: the module's forward on every pursuer's gathered sequences
(how the learner ran until session 10) against ``AgentMath.table_q`` (each frame's
distinct tokens embedded and QKV-projected once, the last block on the self token only),
at the shapes of a real step: the paper's width (250, 5 heads, 2 blocks), grid3x3's
token size, and the joint batch of ``draw_size()`` rows per pursuer (batch 32).

One timed call is the online agent's forward, the loss and its backward, plus the target
agent's forward without a graph, as ``Learner.q_tot`` runs them. The two paths are timed
in alternating blocks within one process (the machine is shared: a ratio from one run,
the spread over rounds), on one thread, as in a sweep worker.

    .venv/bin/python benchmarks/t3omvp_train_step.py [--rounds 5] [--calls 10]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import torch

from maps import net_path
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.t3omvp import AgentMath, Config, TransformerAgent
from pepcrl_tools.sim.network import RoadNetwork


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--calls", type=int, default=10, help="calls per block")
    ap.add_argument("--map", default="grid3x3")
    args = ap.parse_args()
    torch.set_num_threads(1)
    enc = MapEncoding.from_network(RoadNetwork.from_file(net_path(args.map)))
    cfg = Config()
    token_dim = cfg.history * (enc.loc_dim + 2) + 5
    print(f"{args.map}: loc_dim {enc.loc_dim}, token {token_dim}; embed {cfg.embed}, "
          f"{cfg.heads} heads, {cfg.blocks} blocks; one thread; "
          f"{args.rounds} rounds of {args.calls} calls per path")  # fmt: skip
    print("scenario  rows  module ms  table ms  ratio (median [min, max] over rounds)")
    for n, m in ((6, 3), (7, 4), (8, 5)):
        b, module_step, table_step = _steps(n, m, token_dim, cfg)
        ratios, mods, tabs = [], [], []
        for _ in range(args.rounds):
            tm = _block_ms(module_step, args.calls)
            tt = _block_ms(table_step, args.calls)
            mods.append(tm)
            tabs.append(tt)
            ratios.append(tm / tt)
        print(f"P{n}-E{m}  {b:5d}  {statistics.median(mods):9.1f}  "
              f"{statistics.median(tabs):8.1f}  {statistics.median(ratios):.2f} "
              f"[{min(ratios):.2f}, {max(ratios):.2f}]")  # fmt: skip


def _steps(n: int, m: int, token_dim: int, cfg: Config):
    """(joint rows, the module's step, the table path's step) for N pursuers, M evaders."""
    gen = torch.Generator().manual_seed(n)
    agent = TransformerAgent(token_dim=token_dim, feature_dim=32, cfg=cfg, generator=gen)
    target = TransformerAgent(token_dim=token_dim, feature_dim=32, cfg=cfg, generator=gen)
    b = n * math.ceil(32 / n)  # the joint batch: draw_size() rows from each pursuer
    k = 2 * n + 2 * m
    table = torch.randn(b, k, token_dim, generator=gen)
    index = torch.randint(0, k, (b, n, n + m), generator=gen)
    f = torch.randn(b, 32, generator=gen)
    pick = torch.randint(0, 3, (b, n, 1), generator=gen)
    rows = torch.arange(b)[:, None, None]

    def module_step() -> None:
        with torch.no_grad():
            target(table[rows, index], f)
        q = agent(table[rows, index], f)
        q.gather(2, pick).pow(2).mean().backward()

    def table_step() -> None:
        with torch.no_grad():
            AgentMath(target).table_q(table, index, f)
        q = AgentMath(agent, live=True).table_q(table, index, f)
        q.gather(2, pick).pow(2).mean().backward()

    return b, module_step, table_step


def _block_ms(fn, calls: int) -> float:
    """Median milliseconds per call over a block of ``calls`` calls (after one warm-up)."""
    fn()
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


if __name__ == "__main__":
    main()
