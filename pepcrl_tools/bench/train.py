"""``pepcrl-tools bench train``: where a training run's time goes, per env step.

Runs ``record --epochs E`` (the real loop: world, policy, G, Algorithm 1, the PN, the
MCAP recorder) into a temporary folder, with timers around each part, and prints
milliseconds per env step of the whole loop split into:

* **env**: ``PursuitWorld.reset`` and ``step`` (SUMO and our world code);
* **decisions**: the policy's ``act`` (cognition and the N Q-networks, ε-greedy);
* **buffer**: turning frames into G's arrays and storing them (``EpisodeBuilder.add``,
  ``GlobalBuffer.add_episode``);
* **updates**: Algorithm 1's DQN gradient steps (``PEPCRLLearner.update`` less PN scoring);
* **PN**: scoring G (``score_buffer``) and the PN's own update (``update_pn``);
* **logging**: the recorder's hooks (encoding and writing MCAP) and checkpoints;
* **rollouts (waiting)**: with ``--workers K`` > 1 the env, decisions and frame
  building run in the workers; this is the parent's time waiting for their episodes;
* **other**: the rest (resume state, progress, Python glue).

The timers wrap methods of this process only; in worker processes nothing is timed.
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from pepcrl_tools.cli.common import cli_errors, console

PARTS = ("env", "decisions", "buffer", "updates", "PN", "logging", "rollouts (waiting)", "other")


@dataclass
class TrainTiming:
    workers: int
    wall_s: float
    env_steps: int
    episodes: int
    seconds: dict[str, float] = field(default_factory=dict)

    def ms_per_step(self, part: str) -> float:
        return 1000.0 * self.seconds.get(part, 0.0) / max(1, self.env_steps)

    @property
    def total_ms_per_step(self) -> float:
        return 1000.0 * self.wall_s / max(1, self.env_steps)


@contextlib.contextmanager
def _timed(owner: Any, name: str, part: str, acc: dict[str, float]) -> Iterator[None]:
    """Replace ``owner.name`` by a wrapper adding its wall time to ``acc[part]``."""
    original = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            acc[part] += time.perf_counter() - t0

    setattr(owner, name, wrapper)
    try:
        yield
    finally:
        setattr(owner, name, original)


@contextlib.contextmanager
def _timed_generator(owner: Any, name: str, part: str, acc: dict[str, float]) -> Iterator[None]:
    """Like :func:`_timed` for a generator method: times each ``next``."""
    original: Callable[..., Iterator[Any]] = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Iterator[Any]:
        it = original(*args, **kwargs)
        while True:
            t0 = time.perf_counter()
            try:
                item = next(it)
            except StopIteration:
                acc[part] += time.perf_counter() - t0
                return
            acc[part] += time.perf_counter() - t0
            yield item

    setattr(owner, name, wrapper)
    try:
        yield
    finally:
        setattr(owner, name, original)


def run(
    *,
    map_name: str = "grid3x3",
    scenario: str = "P6-E3",
    algo: str = "pepcrl",
    epochs: int = 6,
    workers: int = 1,
    seed: int = 1,
    episodes_per_epoch: int = 2,
    test_episodes: int = 2,
    max_cap: int | None = None,
    updates_per_epoch: int = 50,
) -> TrainTiming:
    """Time one training run of ``epochs`` epochs (its folder is deleted after)."""
    from rich.progress import Progress

    from pepcrl_tools.agents.buffer import EpisodeBuilder, GlobalBuffer
    from pepcrl_tools.agents.pepcrl import PEPCRLLearner, PEPCRLPolicy
    from pepcrl_tools.agents.rollouts import RolloutPool
    from pepcrl_tools.recording import training
    from pepcrl_tools.recording.setup import build_setup
    from pepcrl_tools.sim.world import PursuitWorld
    from recorders import open_run

    setup = build_setup(map_name=map_name, scenario=scenario, seed=seed, detail="agents")
    sc = setup.scenario
    cap = max_cap if max_cap is not None else sc.n_pursuers * episodes_per_epoch * 2
    acc: dict[str, float] = defaultdict(float)
    rec_cls = training.McapTrainingRecorder
    hooks = [
        (PursuitWorld, "reset", "env"),
        (PursuitWorld, "step", "env"),
        (PEPCRLPolicy, "act", "decisions"),
        (EpisodeBuilder, "add", "buffer"),
        (EpisodeBuilder, "finish", "buffer"),
        (GlobalBuffer, "add_episode", "buffer"),
        (PEPCRLLearner, "update", "updates"),
        (PEPCRLLearner, "score_buffer", "_score"),
        (PEPCRLLearner, "update_pn", "_pn_update"),
        (PEPCRLLearner, "save_checkpoint", "logging"),
        *[(rec_cls, h, "logging") for h in ("on_episode_start", "on_step", "on_episode_end",
                                            "on_update", "on_pn_update", "on_checkpoint")],
    ]  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="pepcrl-bench-train-") as tmp:
        out = Path(tmp) / "run"
        with contextlib.ExitStack() as stack:
            for owner, name, part in hooks:
                stack.enter_context(_timed(owner, name, part, acc))
            stack.enter_context(_timed_generator(RolloutPool, "submit", "rollouts (waiting)", acc))
            t0 = time.perf_counter()
            training.record_training(
                setup, out=out, algo=algo, epochs=epochs, resume=False,
                progress=Progress(disable=True), episodes_per_epoch=episodes_per_epoch,
                max_cap=cap, updates_per_epoch=updates_per_epoch,
                test_episodes=test_episodes, workers=workers, say=console.print,
            )  # fmt: skip
            wall = time.perf_counter() - t0
        eps = open_run(out).episodes
    # score_buffer runs inside update: count it once, under PN
    score = acc.pop("_score", 0.0)
    acc["updates"] -= score
    acc["PN"] = score + acc.pop("_pn_update", 0.0)
    acc["other"] = max(0.0, wall - sum(v for k, v in acc.items() if k != "other"))
    return TrainTiming(
        workers=workers,
        wall_s=wall,
        env_steps=sum(e.steps for e in eps),
        episodes=len(eps),
        seconds=dict(acc),
    )


@cli_errors
def bench_train(
    map_name: Annotated[str, typer.Option("--map")] = "grid3x3",
    scenario: Annotated[str, typer.Option()] = "P6-E3",
    algo: Annotated[str, typer.Option(help="pepcrl, a-mvp or b-mvp.")] = "pepcrl",
    epochs: Annotated[int, typer.Option(min=2, help="Epochs per timed run.")] = 6,
    workers: Annotated[
        list[int] | None, typer.Option(help="Worker counts to time (default: 1 and 2).")
    ] = None,
    episodes_per_epoch: Annotated[int, typer.Option(min=1)] = 2,
    test_episodes: Annotated[int, typer.Option(min=0)] = 2,
    updates_per_epoch: Annotated[int, typer.Option(min=1)] = 50,
    seed: Annotated[int, typer.Option()] = 1,
) -> None:
    """Milliseconds per env step of the whole training loop, by part, for K workers."""
    counts = workers or [1, 2]
    rows = [
        run(
            map_name=map_name, scenario=scenario, algo=algo, epochs=epochs, workers=k,
            seed=seed, episodes_per_epoch=episodes_per_epoch, test_episodes=test_episodes,
            updates_per_epoch=updates_per_epoch,
        )
        for k in counts
    ]  # fmt: skip
    table = Table(
        title=f"bench train: {algo} {map_name} {scenario}, {epochs} epochs "
        f"({episodes_per_epoch} train + {test_episodes} test episodes each), ms per env step"
    )
    table.add_column("part")
    for r in rows:
        table.add_column(f"--workers {r.workers}", justify="right")
    for part in PARTS:
        table.add_row(part, *[f"{r.ms_per_step(part):.3f}" for r in rows])
    table.add_row("total", *[f"{r.total_ms_per_step:.3f}" for r in rows])
    table.add_row("env steps", *[str(r.env_steps) for r in rows])
    table.add_row("wall s", *[f"{r.wall_s:.1f}" for r in rows])
    console.print(table)
    if len(rows) > 1 and rows[0].env_steps == rows[-1].env_steps:
        console.print(
            f"speedup --workers {rows[-1].workers} vs {rows[0].workers}: "
            f"{rows[0].wall_s / rows[-1].wall_s:.2f}x (same episodes)"
        )
