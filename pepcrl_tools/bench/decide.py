"""`pepcrl-tools bench decide`: the per-step decision cost of PEPCRL-MVP's N agents.

Compares the batched path (all N DQNs in one stacked call, :meth:`PEPCRLPolicy.act`)
with one network at a time, on a fake world with a city-sized lane graph, for each N
asked. Two figures per path: the whole decision (encoding, cognition, Q-values, action
choice) and the Q stage alone. Both paths share the per-step cognition (numpy,
:class:`~pepcrl_tools.agents.networks.FrozenCognition`) and differ only in the Q stage;
the paths are timed in alternating blocks of calls.

The "one at a time" baseline loops over the *same frozen tensors* the batched path
uses (agent n's slice of each stacked layer, one ``baddbmm`` per layer), so the
speedup is batching alone. The old baseline, one ``nn.Module`` per agent
(:meth:`PEPCRLPolicy.act_per_agent`), is printed beside it: its extra cost over the
frozen loop is module overhead, not batching.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import torch
import typer

from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.sim.config import Scenario
from pepcrl_tools.testing.fake_world import CountingFakeWorld


@dataclass(frozen=True, kw_only=True)
class DecideFigures:
    n_pursuers: int
    n_evaders: int
    n_lanes: int
    params_per_agent: int
    batched_us: float
    """Median microseconds per whole decision step, batched."""
    per_agent_us: float
    """Median microseconds per whole decision step, one agent's frozen tensors at a time."""
    q_batched_us: float
    """Median microseconds of the Q stage alone, batched."""
    q_per_agent_us: float
    """Median microseconds of the Q stage alone, one agent's frozen tensors at a time."""
    per_module_us: float = float("nan")
    """Median microseconds per whole decision step, one ``nn.Module`` per agent."""
    q_per_module_us: float = float("nan")
    """Median microseconds of the Q stage alone, one ``nn.Module`` per agent."""

    @property
    def speedup(self) -> float:
        return self.per_agent_us / self.batched_us

    @property
    def module_overhead(self) -> float:
        """Modules one at a time over frozen tensors one at a time (whole decision)."""
        return self.per_module_us / self.per_agent_us

    @property
    def q_speedup(self) -> float:
        return self.q_per_agent_us / self.q_batched_us


def _median_us_pair(fa, fb, repeats: int, block: int = 25) -> tuple[float, float]:
    """Median microseconds per call of ``fa`` and of ``fb``, timed in alternating blocks
    of ``block`` calls: a shared CPU's speed drifts within seconds, and alternating
    blocks give both the same machine, while each path still runs as it does in a
    recording, call after call of itself (alternating single calls would make each
    evict the other's weights from the caches)."""
    for _ in range(max(2 * block, repeats // 10)):
        fa()
        fb()
    n_blocks = max(1, repeats // block)
    ta, tb = np.empty(n_blocks * block), np.empty(n_blocks * block)
    clock = time.perf_counter
    for k in range(n_blocks):
        for fn, out in ((fa, ta), (fb, tb)):
            for i in range(k * block, (k + 1) * block):
                t0 = clock()
                fn()
                out[i] = clock() - t0
    return float(np.median(ta) * 1e6), float(np.median(tb) * 1e6)


def run(
    *,
    pursuers: tuple[int, ...] = (6, 8),
    n_lanes: int = 106,
    repeats: int = 500,
    threads: int | None = 1,
    seed: int = 0,
) -> list[DecideFigures]:
    """Time both paths for each N (M = N - 3, as in the paper's P6-E3 .. P8-E5)."""
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    out = []
    try:
        for n in pursuers:
            m = max(1, n - 3)
            env = CountingFakeWorld(scenario=Scenario(n_pursuers=n, n_evaders=m), n_lanes=n_lanes)
            spec = LearnerSpec(
                n_pursuers=n,
                n_evaders=m,
                cognition=CognitionConfig(),
                dqn=DQNConfig(),
                train=TrainConfig(seed=seed),
            )
            learner = PEPCRLLearner(spec, MapEncoding.from_network(env.network))
            pol = learner.policy
            frame = env.reset(seed)
            for _ in range(5):
                frame = env.step(np.ones(n, np.int64), np.zeros(n, np.int64))
            ref = pol.act(frame)
            per = pol.act_per_agent(frame)
            assert ref.q_values is not None and per.q_values is not None
            if not np.allclose(ref.q_values, per.q_values, atol=1e-5):
                raise RuntimeError("batched and per-agent Q-values differ")
            s_NS = pol.states(frame)[0]
            # the Q stage exactly as act() and act_per_agent() run it
            layers = pol.q_net.frozen_layers()
            singles = [pol.q_net.agent_module(i).requires_grad_(False) for i in range(n)]

            q_of = pol.q_net.q_values  # the network's own head (plain or per-turn)

            def q_batched(s_NS=s_NS, layers=layers, q_of=q_of) -> None:
                q_of(layers, s_NS[:, None, :])

            def q_loop(s_NS=s_NS, singles=singles) -> None:
                torch.stack([net(s_NS[i : i + 1])[0] for i, net in enumerate(singles)])

            # agent i's slices of the same frozen stacked layers: views, no copies
            per_layers = [tuple((w[i : i + 1], b[i : i + 1]) for w, b in layers) for i in range(n)]

            def q_frozen(s_NS=s_NS, per_layers=per_layers, q_of=q_of) -> torch.Tensor:
                return torch.cat(
                    [q_of(lay, s_NS[i : i + 1, None, :])[:, 0, :]
                     for i, lay in enumerate(per_layers)]
                )  # fmt: skip

            def act_frozen(pol=pol, f=frame, per_layers=per_layers, q_of=q_of):  # type: ignore[no-untyped-def]
                s, tgt, w, feat = pol.states(f)
                q = torch.cat(
                    [q_of(lay, s[i : i + 1, None, :])[:, 0, :]
                     for i, lay in enumerate(per_layers)]
                )  # fmt: skip
                return pol._decide(q, tgt, w, feat, 0.0, None, f)

            if not np.allclose(act_frozen().q_values, ref.q_values, atol=1e-5):
                raise RuntimeError("batched and frozen per-agent Q-values differ")
            batched, per_agent = _median_us_pair(
                lambda pol=pol, f=frame: pol.act(f), act_frozen, repeats
            )
            _, per_module = _median_us_pair(
                act_frozen, lambda pol=pol, f=frame: pol.act_per_agent(f), repeats
            )
            q_b, q_p = _median_us_pair(q_batched, q_frozen, repeats)
            _, q_m = _median_us_pair(q_frozen, q_loop, repeats)
            out.append(
                DecideFigures(
                    n_pursuers=n,
                    n_evaders=m,
                    n_lanes=n_lanes,
                    params_per_agent=pol.q_net.params_per_agent,
                    batched_us=batched,
                    per_agent_us=per_agent,
                    q_batched_us=q_b,
                    q_per_agent_us=q_p,
                    per_module_us=per_module,
                    q_per_module_us=q_m,
                )
            )
    finally:
        torch.set_num_threads(before)
    return out


@dataclass(frozen=True, kw_only=True)
class BaselineFigures:
    algo: str
    n_pursuers: int
    n_evaders: int
    batched_us: float
    """Median µs per whole decision (observation, F, targets, networks, action choice)."""
    per_agent_us: float
    """The same decision with the networks run one pursuer at a time."""
    net_batched_us: float
    """Median µs of the network stage alone, batched, on one frozen observation."""
    net_per_agent_us: float
    """The network stage alone, one pursuer at a time, on the same observation."""

    @property
    def speedup(self) -> float:
        return self.per_agent_us / self.batched_us

    @property
    def net_speedup(self) -> float:
        return self.net_per_agent_us / self.net_batched_us


def run_baselines(
    algos: tuple[str, ...],
    *,
    pursuers: tuple[int, ...] = (8,),
    n_lanes: int = 106,
    repeats: int = 300,
    threads: int | None = 1,
    seed: int = 0,
) -> list[BaselineFigures]:
    """Each baseline's batched decision (:meth:`BaselinePolicy.act`, every network in
    one call for all N) against its per-agent loop (:meth:`act_per_agent`: the same
    networks called once per pursuer on the same frozen tensors), on the fake world."""
    from pepcrl_tools.agents import registry

    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    out = []
    try:
        for algo in algos:
            for n in pursuers:
                m = max(1, n - 3)
                env = CountingFakeWorld(
                    scenario=Scenario(n_pursuers=n, n_evaders=m), n_lanes=n_lanes
                )
                tc = TrainConfig(algo=algo, seed=seed)  # type: ignore[arg-type]
                spec = registry.make_spec(LearnerSpec(n_pursuers=n, n_evaders=m, train=tc))
                learner = registry.make_learner(spec, MapEncoding.from_network(env.network))
                pol = learner.policy
                frame = env.reset(seed)
                for _ in range(5):
                    frame = env.step(np.ones(n, np.int64), np.zeros(n, np.int64))
                a, b = pol.act(frame), pol.act_per_agent(frame)
                for key in ("q_values", "action_probs", "values"):
                    x, y = getattr(a, key), getattr(b, key)
                    if x is not None and not np.allclose(x, y, atol=1e-4):
                        raise RuntimeError(f"{algo}: batched and per-agent {key} differ")
                obs = pol.observe(frame)
                whole = _median_us_pair(
                    lambda pol=pol, f=frame: pol.act(f),
                    lambda pol=pol, f=frame: pol.act_per_agent(f),
                    repeats,
                )
                net = _median_us_pair(
                    lambda pol=pol, o=obs: pol._outputs(o, 0.0, None),
                    lambda pol=pol, o=obs: pol._outputs_per_agent(o),
                    repeats,
                )
                fig = BaselineFigures(algo=algo, n_pursuers=n, n_evaders=m,
                                      batched_us=whole[0], per_agent_us=whole[1],
                                      net_batched_us=net[0], net_per_agent_us=net[1])  # fmt: skip
                out.append(fig)
    finally:
        torch.set_num_threads(before)
    return out


def bench_decide(
    pursuers: Annotated[
        list[int] | None, typer.Option("--pursuers", "-n", help="N values to time (6 and 8).")
    ] = None,
    lanes: Annotated[int, typer.Option(help="Lanes of the fake city-sized map.")] = 106,
    repeats: Annotated[int, typer.Option(help="Timed decisions per path.")] = 500,
    threads: Annotated[int, typer.Option(help="torch intra-op threads.")] = 1,
    algo: Annotated[
        list[str] | None,
        typer.Option(
            "--algo",
            help="Algorithms to time (repeatable): pepcrl and the baselines (default: all).",
        ),
    ] = None,
) -> None:
    """Per-step decision cost of N agents: batched vs one network at a time."""
    from rich.console import Console
    from rich.table import Table

    from pepcrl_tools.agents import registry

    algos = tuple(algo or ("pepcrl", *registry.BASELINES))
    unknown = [a for a in algos if a != "pepcrl" and not registry.is_baseline(a)]
    if unknown:
        raise typer.BadParameter(f"unknown algorithm {unknown[0]!r}", param_hint="--algo")
    console = Console(width=max(100, Console().width))
    if "pepcrl" in algos:
        _pepcrl_table(console, pursuers, lanes, repeats, threads)
    rest = tuple(a for a in algos if a != "pepcrl")
    if not rest:
        return
    figs_b = run_baselines(rest, pursuers=tuple(pursuers or (8,)), n_lanes=lanes,
                           repeats=repeats, threads=threads)  # fmt: skip
    table = Table(
        title=f"baselines: decision cost per step (L={lanes}, {threads} thread(s), median µs)"
    )
    for col in ("algo", "scenario", "batched", "one at a time", "speedup", "nets batched",
                "nets one at a time", "nets speedup"):  # fmt: skip
        table.add_column(col, justify="right")
    for f in figs_b:
        table.add_row(f.algo, f"P{f.n_pursuers}-E{f.n_evaders}", f"{f.batched_us:.0f}",
                      f"{f.per_agent_us:.0f}", f"{f.speedup:.2f}x", f"{f.net_batched_us:.0f}",
                      f"{f.net_per_agent_us:.0f}", f"{f.net_speedup:.2f}x")  # fmt: skip
    console.print(table)


def _pepcrl_table(console, pursuers, lanes: int, repeats: int, threads: int) -> None:
    from rich.table import Table

    figs = run(pursuers=tuple(pursuers or (6, 8)), n_lanes=lanes, repeats=repeats, threads=threads)
    table = Table(title=f"decision cost per step (L={lanes}, {threads} thread(s), median µs)")
    for col in (
        "scenario",
        "params",
        "batched",
        "one at a time",
        "speedup",
        "Q batched",
        "Q one at a time",
        "Q speedup",
        "modules",
        "Q modules",
    ):
        table.add_column(col, justify="right")
    for f in figs:
        table.add_row(
            f"P{f.n_pursuers}-E{f.n_evaders}",
            str(f.params_per_agent),
            f"{f.batched_us:.0f}",
            f"{f.per_agent_us:.0f}",
            f"{f.speedup:.2f}x",
            f"{f.q_batched_us:.0f}",
            f"{f.q_per_agent_us:.0f}",
            f"{f.q_speedup:.2f}x",
            f"{f.per_module_us:.0f}",
            f"{f.q_per_module_us:.0f}",
        )
    console.print(table)
    console.print(
        "one at a time: each agent's slice of the same frozen tensors (batching alone); "
        "modules: one nn.Module per agent (batching plus module overhead)"
    )
