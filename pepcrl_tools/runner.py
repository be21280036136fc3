"""Running episodes: one world, one policy, an optional recorder sink.

Seeds: episode ``k`` of a run with seed ``S`` resets the world and the policy with
:func:`episode_seed(S, k) <episode_seed>`, so an episode's trajectory depends only on
``(S, k)`` and not on which worker process ran it or in what order. ``--workers K``
therefore records the same episodes as one worker.

Workers: each worker process builds its own world (one libsumo per process) and
returns whole episodes (frames + summary) to the parent, which writes them in
episode order. A worker's episodes in flight are lost if the parent is killed;
finished ones are already on disk.

Interrupts: there is one path. SIGINT (a terminal's Ctrl-C reaches the parent and its
workers) and SIGTERM raise :class:`Interrupted` in the parent only
(:func:`interrupt_handlers`); workers ignore SIGINT. :func:`run_parallel` stops every
worker on the way out, whatever ended it, and workers exit on their own within a
second of a parent that was killed outright.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing as mp
import multiprocessing.connection as mp_connection
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, NoReturn, Protocol

import numpy as np

from pepcrl_tools.policy import Decision, Policy
from pepcrl_tools.procs import children_ignore_sigint, defer_interrupt, quiet_worker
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
            write_frame(sink, frame, decision)
        if on_step is not None:
            on_step(frame, decision)
        if decision is None:
            break
        frame = world.step(decision.actions, decision.targets)
    summary = world.summary()
    summary.wall_time_s = time.perf_counter() - t0
    return summary


def write_frame(sink: StepSink, frame: StepFrame, decision: Decision | None) -> None:
    """Frame ``frame`` to ``sink`` with the policy outputs ``decision`` computed on it (none
    for the last frame), as :func:`run_episode` hands every frame over."""
    if decision is None or (
        decision.q_values is None
        and decision.attention is None
        and decision.feature is None
        and decision.action_probs is None
        and decision.values is None
    ):  # (a heuristic's decision has no outputs: no keywords to build and unpack)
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
    warnings_dir: str | None = None
    """Where the world keeps SUMO's warnings (None: not kept)."""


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
        net, spec.scenario, spec.sim, n_background=spec.n_background, warnings_dir=spec.warnings_dir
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


class WorkerError(RuntimeError):
    """A worker process failed or died; the message names the episode and the cause."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM reached the parent: every worker is stopped, finished episodes
    stay on disk. ``signum`` gives the exit code (128 + signum)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def interrupt_handlers() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread (SIGTERM would
    otherwise kill the process without closing its files), at once or, inside a call of
    the log writer, as that call returns (:func:`pepcrl_tools.procs.defer_interrupt`).
    Once one has arrived, later ones are ignored, so the clean-up it starts (closing
    files, stopping workers, all bounded by timeouts) is not cut short. Outside the main
    thread this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    seen: list[int] = []

    def handler(signum: int, _frame: object) -> None:
        if seen:
            return
        seen.append(signum)
        exc = Interrupted(signum)
        if defer_interrupt(exc):  # (inside the log writer: raised as its call returns)
            return
        raise exc

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _worker_main(conn: Connection, spec: WorldSpec, parent_pid: int) -> None:
    """A worker process: build the world once, then run the jobs the parent sends until
    it sends None or goes away. Ctrl-C is the parent's to handle: the terminal sends it
    to the whole process group, and a worker that raised KeyboardInterrupt mid-episode
    would only print a traceback."""
    quiet_worker(parent_pid)
    try:
        _worker_init(spec)
    except Exception as exc:
        _send_error(conn, -1, exc)
        return
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        try:
            result = _worker_run(job)
        except Exception as exc:
            _send_error(conn, int(job[0]), exc)
            return
        try:
            conn.send(("ok", result))
        except (BrokenPipeError, OSError):
            return


def _send_error(conn: Connection, episode_id: int, exc: Exception) -> None:
    import pickle
    import traceback

    text = "".join(traceback.format_exception(exc))
    try:
        pickle.dumps(exc)
        payload: Any = exc
    except Exception:
        payload = None
    with contextlib.suppress(BrokenPipeError, OSError):
        conn.send(("error", (episode_id, payload, text)))


@dataclass
class _Worker:
    process: Any
    conn: Connection
    jobs: list[tuple[int, int]]
    """Jobs sent and not yet answered, oldest first."""


def max_workers() -> int:
    """The most ``--workers`` a machine takes: one libsumo process per CPU core (at
    least 2, so a two-worker run works anywhere). More only queue behind each other and
    multiply memory."""
    return max(2, os.cpu_count() or 1)


def run_parallel(
    spec: WorldSpec, jobs: Iterable[tuple[int, int]], workers: int, *, depth: int = 2
) -> Iterator[EpisodeResult]:
    """Run (episode_id, seed) jobs in ``workers`` processes; yield results in job order.

    Each worker gets up to ``depth`` jobs at a time over its own pipe (no queues, so no
    semaphores and no feeder threads to leak). However the generator ends (exhausted,
    closed, an error, Ctrl-C or SIGTERM in the parent), every worker is stopped before
    it returns: asked to exit, then SIGTERM, then SIGKILL, each after a short wait.
    Workers ignore SIGINT (the parent owns the interrupt) and die with the parent."""
    pending = list(jobs)
    if not pending:
        return
    ctx = mp.get_context("spawn")
    n = max(1, min(int(workers), len(pending)))
    pool: list[_Worker] = []
    try:
        # Workers are born ignoring SIGINT, so a Ctrl-C while they start up (importing
        # for a second or two, before their own handler is set) raises nothing in them.
        with children_ignore_sigint():
            for _ in range(n):
                parent_end, child_end = ctx.Pipe(duplex=True)
                proc = ctx.Process(
                    target=_worker_main,
                    args=(child_end, spec, os.getpid()),
                    name="pepcrl-worker",
                    daemon=True,
                )
                proc.start()
                child_end.close()
                pool.append(_Worker(process=proc, conn=parent_end, jobs=[]))
        yield from _drive(pool, pending, depth)
    finally:
        _stop(pool)


def _drive(
    pool: list[_Worker], pending: list[tuple[int, int]], depth: int
) -> Iterator[EpisodeResult]:
    order = [job[0] for job in pending]
    queue = list(reversed(pending))
    done: dict[int, EpisodeResult] = {}
    next_i = 0

    def feed(w: _Worker) -> None:
        while queue and len(w.jobs) < depth:
            job = queue.pop()
            w.jobs.append(job)
            try:
                w.conn.send(job)
            except (BrokenPipeError, OSError):
                _worker_died(w)

    for w in pool:
        feed(w)
    while next_i < len(order):
        while next_i < len(order) and order[next_i] in done:
            yield done.pop(order[next_i])
            next_i += 1
        if next_i >= len(order):
            break
        busy = {w.conn: w for w in pool if w.jobs}
        sentinels = {w.process.sentinel: w for w in pool if w.jobs}
        ready = mp_connection.wait([*busy, *sentinels], timeout=1.0)
        for obj in ready:
            if obj in busy:
                w = busy[obj]
                try:
                    kind, payload = w.conn.recv()
                except (EOFError, OSError):
                    _worker_died(w)
                if kind == "error":
                    episode_id, exc, text = payload
                    where = "starting" if episode_id < 0 else f"on episode {episode_id}"
                    if exc is None:
                        raise WorkerError(f"a worker process failed {where}:\n{text}")
                    # the worker's own exception, so bad input stays a one-line error
                    exc.add_note(f"(in a worker process, {where})\n{text}")
                    raise exc
                result: EpisodeResult = payload
                w.jobs.pop(0)
                done[result.episode_id] = result
                feed(w)
            elif obj in sentinels and not sentinels[obj].conn.poll():
                _worker_died(sentinels[obj])


def _worker_died(w: _Worker) -> NoReturn:
    # A worker killed by a signal sent to the whole group (SIGTERM, say) dies at the same
    # moment as the parent gets its own: give the parent's handler a moment to run.
    time.sleep(0.2)
    w.process.join(0.5)
    code = w.process.exitcode
    how = (
        f"killed by {signal.Signals(-code).name}"
        if code is not None and code < 0
        else (f"exited with code {code}")
    )
    episode = w.jobs[0][0] if w.jobs else "?"
    raise WorkerError(f"a worker process {how} while running episode {episode}")


def _stop(pool: list[_Worker], grace_s: float = 2.0) -> None:
    """Ask every worker to exit, then terminate, then kill what is left; close pipes."""
    for w in pool:
        with contextlib.suppress(OSError, ValueError):
            w.conn.send(None)
    deadline = time.monotonic() + grace_s
    for w in pool:
        if not w.jobs:  # idle: it exits at once on None
            w.process.join(max(0.0, deadline - time.monotonic()))
    for w in pool:
        if w.process.is_alive():
            w.process.terminate()
    deadline = time.monotonic() + grace_s
    for w in pool:
        w.process.join(max(0.0, deadline - time.monotonic()))
        if w.process.is_alive():
            w.process.kill()
            w.process.join(grace_s)
        with contextlib.suppress(OSError):
            w.conn.close()
        with contextlib.suppress(ValueError, AttributeError):
            w.process.close()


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
