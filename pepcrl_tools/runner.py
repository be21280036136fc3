"""Running episodes: one world, one policy, an optional recorder sink.

Seeds: episode ``k`` of a run with seed ``S`` resets the world and the policy with
:func:`episode_seed(S, k) <episode_seed>`, so an episode's trajectory depends only on
``(S, k)`` and not on which worker process ran it or in what order. ``--workers K``
therefore records the same episodes as one worker.

Workers: each worker process builds its own world (one libsumo per process) and
returns whole episodes (frames + summary) to the parent, which writes them in
episode order. A worker's episodes in flight are lost if the parent is killed;
finished ones are already on disk.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from pepcrl_tools.policy import Decision, Policy
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.types import EpisodeSummary, StepFrame


def episode_seed(run_seed: int, episode_id: int) -> int:
    """The world/policy seed of episode ``episode_id`` in a run seeded ``run_seed``."""
    return int(np.random.SeedSequence([int(run_seed), int(episode_id)]).generate_state(1)[0])


class StepSink(Protocol):
    def write_step(
        self,
        frame: StepFrame,
        q_values: np.ndarray | None = None,
        attention: np.ndarray | None = None,
        feature: np.ndarray | None = None,
        action_probs: np.ndarray | None = None,
        values: np.ndarray | None = None,
    ) -> None: ...


class World(Protocol):
    def reset(self, seed: int) -> StepFrame: ...
    def step(self, actions: np.ndarray, targets: np.ndarray) -> StepFrame: ...
    def summary(self) -> EpisodeSummary: ...


def run_episode(
    world: World,
    policy: Policy,
    seed: int,
    sink: StepSink | None = None,
    on_step: Callable[[StepFrame, Decision | None], None] | None = None,
) -> EpisodeSummary:
    """Play one episode to its end.

    Frame t is written together with the policy outputs computed *on* it (Q(s_t), W_g,
    F); its own action and target fields are those that led to it. The last frame has
    no decision."""
    t0 = time.perf_counter()
    frame = world.reset(seed=seed)
    policy.reset(seed)
    while True:
        over = frame.terminated or frame.truncated
        decision = None if over else policy.act(frame)
        if sink is not None:
            _write(sink, frame, decision)
        if on_step is not None:
            on_step(frame, decision)
        if decision is None:
            break
        frame = world.step(decision.actions, decision.targets)
    summary = world.summary()
    summary.wall_time_s = time.perf_counter() - t0
    return summary


def _write(sink: StepSink, frame: StepFrame, decision: Decision | None) -> None:
    if decision is None:
        sink.write_step(frame)
    else:
        sink.write_step(
            frame,
            q_values=decision.q_values,
            attention=decision.attention,
            feature=decision.feature,
            **_actor_outputs(decision.action_probs, decision.values),
        )


def _actor_outputs(action_probs: Any, values: Any) -> dict[str, Any]:
    """The 1.2 outputs as keyword arguments, only where a policy gives them (a sink
    written before them takes none)."""
    out = {}
    if action_probs is not None:
        out["action_probs"] = action_probs
    if values is not None:
        out["values"] = values
    return out


@dataclass(frozen=True, kw_only=True)
class WorldSpec:
    """Everything a worker process needs to build its own world and policy."""

    net_path: str
    scenario: Scenario
    sim: SimConfig
    n_background: int
    policy_factory: Callable[[RoadNetwork, Scenario], Policy]


_FRAME_FIELDS = tuple(f.name for f in dataclasses.fields(StepFrame))
_OUTPUTS = ("q_values", "attention", "feature", "action_probs", "values")


@dataclass
class PackedFrames:
    """An episode's frames as one array per field (and the policy outputs per frame), so
    that a worker process hands back a few large arrays instead of thousands of small
    ones: pickling frame by frame cost more than the second worker saved."""

    columns: dict[str, Any]
    outputs: list[tuple[np.ndarray | None, ...] | None]

    @classmethod
    def pack(cls, frames: list[tuple[StepFrame, Decision | None]]) -> PackedFrames:
        columns: dict[str, Any] = {}
        for name in _FRAME_FIELDS:
            values = [getattr(f, name) for f, _ in frames]
            stackable = name != "background_xy" and isinstance(values[0], np.ndarray)
            columns[name] = np.stack(values) if stackable else values
        outputs = [
            None if d is None else tuple(getattr(d, k, None) for k in _OUTPUTS) for _, d in frames
        ]
        return cls(columns=columns, outputs=outputs)

    def __len__(self) -> int:
        return len(self.outputs)

    def frame(self, t: int) -> StepFrame:
        return StepFrame(**{name: self.columns[name][t] for name in _FRAME_FIELDS})


@dataclass
class EpisodeResult:
    episode_id: int
    seed: int
    packed: PackedFrames
    summary: EpisodeSummary


_worker_state: dict[str, Any] = {}


def _worker_init(spec: WorldSpec) -> None:
    from pepcrl_tools.sim.world import PursuitWorld

    net = RoadNetwork.from_file(spec.net_path)
    _worker_state["world"] = PursuitWorld(
        net, spec.scenario, spec.sim, n_background=spec.n_background
    )
    _worker_state["policy"] = spec.policy_factory(net, spec.scenario)


def _worker_run(job: tuple[int, int]) -> EpisodeResult:
    episode_id, seed = job
    frames: list[tuple[StepFrame, Decision | None]] = []

    def keep(frame: StepFrame, decision: Decision | None) -> None:
        frames.append((frame, decision))

    summary = run_episode(_worker_state["world"], _worker_state["policy"], seed, on_step=keep)
    return EpisodeResult(
        episode_id=episode_id, seed=seed, packed=PackedFrames.pack(frames), summary=summary
    )


def run_parallel(
    spec: WorldSpec, jobs: Iterable[tuple[int, int]], workers: int
) -> Iterator[EpisodeResult]:
    """Run (episode_id, seed) jobs in ``workers`` processes; yield results in job order."""
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_worker_init, initargs=(spec,)) as pool:
        yield from pool.imap(_worker_run, list(jobs))


def write_result(sink: StepSink, result: EpisodeResult) -> None:
    packed = result.packed
    for t in range(len(packed)):
        out = packed.outputs[t]
        if out is None:
            sink.write_step(packed.frame(t))
        else:
            sink.write_step(
                packed.frame(t), q_values=out[0], attention=out[1], feature=out[2],
                **_actor_outputs(out[3], out[4]),
            )  # fmt: skip


def git_revision(path: Path) -> str | None:
    """The git commit of the checkout holding ``path``, if any (no subprocess on failure)."""
    import subprocess

    try:
        out = subprocess.run(
            ["git", "-C", str(path), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def package_versions() -> dict[str, str]:
    from importlib import metadata

    out: dict[str, str] = {}
    for name in ("pepcrl-tools", "eclipse-sumo", "libsumo", "mcap", "numpy", "torch", "polars"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out
