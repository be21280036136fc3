"""An epoch's episodes on K worker processes, with the same result for any K.

Inside one epoch of Algorithm 2 the policy's weights are fixed: the learner updates
only at the epoch's start (Algorithm 1) and the PN after its episodes. So an epoch's
train and test episodes are independent jobs, each fully fixed by its reset seed, ε
and its ε-greedy RNGs (derived from the master seed, the epoch and the episode's index).
A worker process builds its own world once (libsumo holds one simulation per process),
rebuilds the policy from the epoch's weights, runs its jobs and hands each episode back
as one array per field. The parent then calls the recorder's hooks in job order, exactly
as a single process would have: the logs, G and every checkpoint are the same for any K.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pepcrl_tools.agents.buffer import EpisodeArrays, EpisodeBuilder
from pepcrl_tools.procs import children_ignore_sigint, quiet_worker
from pepcrl_tools.sim.types import EpisodeSummary, StepFrame

PolicyBuilder = Callable[[], Any]
"""A picklable zero-argument callable that returns the epoch's policy (with ``reset``
and ``act(frame, epsilon=, rngs=)``)."""

_FRAME_FIELDS = tuple(f.name for f in dataclasses.fields(StepFrame))


@dataclass(frozen=True, kw_only=True)
class RolloutJob:
    """One episode of an epoch."""

    seed: int
    """The world's reset seed."""
    epsilon: float = 0.0
    rngs: tuple[np.random.Generator, ...] | None = None
    """ε-greedy RNGs, one per pursuer (None for greedy episodes)."""
    capture_distance: float | None = None
    """A curriculum's capture distance for this episode (None: the world's own d_min)."""


@dataclass(kw_only=True)
class PackedEpisode:
    """An episode as one array per frame field and per decision field."""

    frames: dict[str, Any]
    decisions: dict[str, Any]
    decision_type: type
    arrays: EpisodeArrays
    summary: EpisodeSummary

    @classmethod
    def pack(
        cls,
        steps: list[tuple[StepFrame, Any]],
        arrays: EpisodeArrays,
        summary: EpisodeSummary,
    ) -> PackedEpisode:
        frames = {name: _stack([getattr(f, name) for f, _ in steps]) for name in _FRAME_FIELDS}
        dtype = type(steps[0][1])
        names = [f.name for f in dataclasses.fields(dtype)]
        decisions = {n: _stack([getattr(d, n) for _, d in steps]) for n in names}
        return cls(
            frames=frames, decisions=decisions, decision_type=dtype, arrays=arrays,
            summary=summary,
        )  # fmt: skip

    def __len__(self) -> int:
        return len(self.frames["step"])

    def step(self, t: int) -> tuple[StepFrame, Any]:
        frame = StepFrame(**{k: _item(v, t) for k, v in self.frames.items()})
        decision = self.decision_type(**{k: _item(v, t) for k, v in self.decisions.items()})
        return frame, decision


def _stack(values: list[Any]) -> Any:
    """One array for same-shaped arrays; the list otherwise (ragged or scalar fields)."""
    first = values[0]
    if isinstance(first, np.ndarray) and all(
        isinstance(v, np.ndarray) and v.shape == first.shape for v in values
    ):
        return np.stack(values)
    return values


def _item(column: Any, t: int) -> Any:
    if isinstance(column, np.ndarray):
        return np.array(column[t], copy=True)
    return column[t]


def play(
    env: Any,
    policy: Any,
    job: RolloutJob,
    on_step: Callable[[StepFrame, Any], None] | None = None,
) -> tuple[EpisodeArrays, EpisodeSummary]:
    """One episode of ``policy`` in ``env``; ``on_step(frame, decision)`` sees every frame."""
    set_capture = getattr(env, "set_capture_distance", None)
    if callable(set_capture):
        set_capture(job.capture_distance)
    frame = env.reset(job.seed)
    policy.reset(job.seed)
    builder = EpisodeBuilder(policy.map)
    rngs = list(job.rngs) if job.rngs is not None else None
    while True:
        decision = policy.act(frame, epsilon=job.epsilon, rngs=rngs)
        if on_step is not None:
            on_step(frame, decision)
        builder.add(frame, decision.actions, decision.targets)
        if frame.terminated or frame.truncated:
            break
        frame = env.step(decision.actions, decision.targets)
    return builder.finish(), env.summary()


_worker: dict[str, Any] = {}


def _init(env_factory: Callable[[], Any], parent_pid: int) -> None:
    quiet_worker(parent_pid)  # Ctrl-C is the parent's; die with it
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    _worker["env"] = env_factory()
    _worker["key"] = None


def _run(task: tuple[Any, PolicyBuilder, RolloutJob]) -> PackedEpisode:
    key, builder, job = task
    if _worker["key"] != key:
        _worker["policy"] = builder()
        _worker["key"] = key
    steps: list[tuple[StepFrame, Any]] = []
    arrays, summary = play(
        _worker["env"], _worker["policy"], job, on_step=lambda f, d: steps.append((f, d))
    )
    return PackedEpisode.pack(steps, arrays, summary)


class RolloutPool:
    """K spawn processes, each with its own world from ``env_factory`` (picklable)."""

    def __init__(self, env_factory: Callable[[], Any], workers: int) -> None:
        if workers < 2:
            raise ValueError("a RolloutPool needs at least 2 workers (1 runs in-process)")
        self.workers = workers
        ctx = mp.get_context("spawn")
        with children_ignore_sigint():  # a Ctrl-C while they import is the parent's
            self._pool = ctx.Pool(
                workers, initializer=_init, initargs=(env_factory, os.getpid())
            )

    def submit(
        self, key: Any, builder: PolicyBuilder, jobs: Sequence[RolloutJob]
    ) -> Iterator[PackedEpisode]:
        """The jobs' episodes, in job order, as they finish; every job is queued to the
        workers now, so the caller may work while they play. ``key`` names the weights
        (e.g. the epoch): a worker rebuilds its policy only when the key changes."""
        return self._pool.imap(_run, [(key, builder, j) for j in jobs], chunksize=1)

    def close(self) -> None:
        self._pool.close()
        self._pool.join()

    def terminate(self) -> None:
        self._pool.terminate()
        self._pool.join()

    def __enter__(self) -> RolloutPool:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.terminate()
