"""Algorithm 2: PEPCRL-MVP's online training loop, with recording hooks.

:func:`train` builds a :class:`~pepcrl_tools.agents.pepcrl.PEPCRLLearner` for the
world an ``env_factory`` returns and, per epoch:

1. if len(G) == max_cap, runs Algorithm 1 (:meth:`PEPCRLLearner.update`);
2. runs the epoch's test episodes ε-greedily, storing each pursuer's experience in G;
3. takes the per-step average reward r_n of those episodes;
4. if len(G) == max_cap and step 1 ran, Δr_n = r_n - r̄_n and the PN is updated (eq. 7);
5. appends r_n to the k-epoch history that gives r̄_n.

Greedy evaluation episodes (``eval_every``/``eval_episodes``) never enter G.
A recorder receives every episode, step, update and checkpoint; :class:`NullRecorder`
is the do-nothing default and documents the hook signatures.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import torch

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.buffer import EpisodeArrays
from pepcrl_tools.agents.checkpoint import CheckpointEntry
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding, NetworkLike
from pepcrl_tools.agents.pepcrl import (
    Decision,
    LearnerSpec,
    PEPCRLLearner,
    PEPCRLPolicy,
    PNRecord,
    UpdateRecord,
    _seed_for,
)
from pepcrl_tools.agents.rollouts import RolloutJob, RolloutPool, play
from pepcrl_tools.sim.config import Scenario
from pepcrl_tools.sim.types import EpisodeSummary, StepFrame

log = logging.getLogger(__name__)

EpisodeKind = Literal["train", "eval"]


class PursuitEnv(Protocol):
    """What the training loop needs of a world (the SUMO world and the fake one)."""

    @property
    def network(self) -> NetworkLike: ...

    @property
    def scenario(self) -> Scenario: ...

    def reset(self, seed: int) -> StepFrame: ...

    def step(self, actions: np.ndarray, targets: np.ndarray) -> StepFrame: ...

    def summary(self) -> EpisodeSummary: ...


@dataclass(frozen=True, kw_only=True)
class EpisodeMeta:
    """Handed to ``on_episode_start``."""

    episode: int
    """Running episode index of this training run (train and eval together)."""
    epoch: int
    kind: EpisodeKind
    """'train' episodes enter G; 'eval' episodes are greedy and never do."""
    seed: int
    """The seed passed to ``env.reset``."""
    algo: str
    epsilon: float
    capture_distance: float | None = None
    """A curriculum's capture distance for this episode (TD3-DMAP); None: the world's."""


class Recorder(Protocol):
    def on_episode_start(self, meta: EpisodeMeta) -> None: ...

    def on_step(self, frame: StepFrame, decision: Decision) -> None: ...

    def on_episode_end(self, summary: EpisodeSummary) -> None: ...

    def on_update(self, record: UpdateRecord) -> None: ...

    def on_pn_update(self, record: PNRecord) -> None: ...

    def on_checkpoint(self, epoch: int, agent: str, sha256: str, path: Path) -> None: ...


class NullRecorder:
    """Records nothing. ``on_step`` gets every frame 0..T with the decision made on it
    (the decision on the final frame is computed, for its W_g and F, but not applied)."""

    def on_episode_start(self, meta: EpisodeMeta) -> None:
        pass

    def on_step(self, frame: StepFrame, decision: Decision) -> None:
        pass

    def on_episode_end(self, summary: EpisodeSummary) -> None:
        pass

    def on_update(self, record: UpdateRecord) -> None:
        pass

    def on_pn_update(self, record: PNRecord) -> None:
        pass

    def on_checkpoint(self, epoch: int, agent: str, sha256: str, path: Path) -> None:
        pass


@dataclass(kw_only=True)
class EpisodeResult:
    arrays: EpisodeArrays
    summary: EpisodeSummary
    reward_sum: np.ndarray
    """float64 (N,): each pursuer's summed reward."""
    steps: int


def run_episode(
    env: PursuitEnv,
    policy: PEPCRLPolicy,
    *,
    seed: int,
    epsilon: float = 0.0,
    rngs: Sequence[np.random.Generator] | None = None,
    recorder: Recorder | None = None,
) -> EpisodeResult:
    """One episode; returns its compact arrays (for G) and summary."""
    rec = recorder or NullRecorder()
    job = RolloutJob(seed=seed, epsilon=epsilon, rngs=None if rngs is None else tuple(rngs))
    arrays, summary = play(env, policy, job, on_step=rec.on_step)
    rec.on_episode_end(summary)
    reward_sum = arrays.rewards.sum(axis=0, dtype=np.float64)
    return EpisodeResult(
        arrays=arrays, summary=summary, reward_sum=reward_sum, steps=arrays.n_steps
    )


class Algorithm2:
    """The learning side of Algorithm 2, apart from running episodes.

    ``begin_epoch`` is lines 4-6 (Algorithm 1 once G holds ``learn_start_entries``);
    ``end_epoch`` takes the epoch's test episodes and does lines 21-26 (store into G,
    per-step average reward, Δr and the PN update, the k-epoch history). :func:`train`
    drives it with live episodes; :func:`pepcrl_tools.agents.offline.replay` with
    logged ones.
    """

    def __init__(self, learner: PEPCRLLearner) -> None:
        self.learner = learner
        self.history: list[np.ndarray] = []
        self._updated = False

    def begin_epoch(self, epoch: int) -> UpdateRecord | None:
        self._updated = False
        if len(self.learner.buffer) < learn_start_entries(self.learner.spec.train):
            return None
        self._updated = True
        eps = self.learner.spec.dqn.epsilon(epoch)
        return self.learner.update(epoch, epsilon=eps)

    def end_epoch(
        self, epoch: int, episodes: Sequence[EpisodeArrays]
    ) -> tuple[np.ndarray, PNRecord | None]:
        """Store the episodes in G; returns (r_n per-step average reward, PN record)."""
        learner = self.learner
        n = learner.spec.n_pursuers
        reward_sum = np.zeros(n)
        steps = 0
        for ep in episodes:
            learner.buffer.add_episode(ep)
            reward_sum += ep.rewards.sum(axis=0, dtype=np.float64)
            steps += ep.n_steps
        r_n = reward_sum / max(1, steps)
        pn_record = None
        if self._updated and learner.uses_pn:
            recent = self.history[-learner.spec.pn.k :]
            base = np.mean(recent, axis=0) if recent else np.zeros(n)
            pn_record = learner.update_pn(r_n, base, steps=learner.spec.pn.steps_per_update)
        self.history.append(r_n)
        self._updated = False
        return r_n, pn_record


@dataclass(kw_only=True)
class TrainResult:
    learner: PEPCRLLearner
    epoch_rewards: np.ndarray
    """float64 (epochs, N): per-step average test reward r_n of each epoch."""
    updates: list[UpdateRecord] = field(default_factory=list)
    pn_updates: list[PNRecord] = field(default_factory=list)
    checkpoints: list[tuple[int, list[CheckpointEntry]]] = field(default_factory=list)
    eval_summaries: list[tuple[int, list[EpisodeSummary]]] = field(default_factory=list)
    train_summaries: list[EpisodeSummary] = field(default_factory=list)


@contextlib.contextmanager
def deterministic_torch(enabled: bool, threads: int | None = None) -> Iterator[None]:
    """``torch.use_deterministic_algorithms(True)`` and ``threads`` intra-op threads
    inside the block; both restored after."""
    before = torch.are_deterministic_algorithms_enabled()
    threads_before = torch.get_num_threads()
    if enabled:
        torch.use_deterministic_algorithms(True)
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(before)
        if threads is not None:
            torch.set_num_threads(threads_before)


def learn_start_entries(train_cfg: TrainConfig) -> int:
    """Entries G holds when Algorithm 1 first runs (``TrainConfig.learn_start``; 0 is
    max_cap, a full G)."""
    return train_cfg.learn_start or train_cfg.max_cap


def first_update_epoch(train_cfg: TrainConfig, n_pursuers: int) -> int:
    """The first epoch whose Algorithm 1 runs: G holds ``learn_start_entries`` once
    ceil(entries / (N · episodes_per_epoch)) epochs have fed it (one entry per pursuer
    and episode)."""
    per_epoch = n_pursuers * train_cfg.episodes_per_epoch
    return -(-learn_start_entries(train_cfg) // per_epoch)


def learner_updates_through(train_cfg: TrainConfig, n_pursuers: int, epoch: int) -> int:
    """Algorithm 1 calls made in epochs 0..epoch (each is ``updates_per_epoch`` gradient
    steps per agent): 0 for a checkpoint saved before G first filled."""
    return max(0, epoch - first_update_epoch(train_cfg, n_pursuers) + 1)


def episode_seed(seed: int, kind: EpisodeKind, epoch: int, index: int) -> int:
    """The reset seed of an episode, derived from the master seed."""
    return _seed_for(seed, 7 if kind == "train" else 8, epoch, index)


@dataclass(kw_only=True)
class TrainState:
    """Everything a run needs to continue after ``epoch``: written once per epoch by the
    ``on_epoch_end`` hook of :func:`train` and handed back as ``resume``."""

    epoch: int
    """The last completed epoch."""
    learner: PEPCRLLearner
    history: list[np.ndarray]
    """Algorithm 2's per-epoch test rewards (the k-epoch base of Δr)."""
    episode_counter: int
    """Episodes run so far (train and eval together)."""


def train(
    env_factory: Callable[[], PursuitEnv],
    *,
    train_cfg: TrainConfig | None = None,
    dqn_cfg: DQNConfig | None = None,
    pn_cfg: PNConfig | None = None,
    cognition_cfg: CognitionConfig | None = None,
    recorder: Recorder | None = None,
    checkpoint_dir: Path | None = None,
    on_epoch: Callable[[int], None] | None = None,
    on_epoch_end: Callable[[TrainState], None] | None = None,
    resume: TrainState | None = None,
    algo_cfg: Any = None,
    workers: int = 1,
) -> TrainResult:
    """Run Algorithm 2 for ``train_cfg.epochs`` epochs (see the module docstring).

    A baseline (``train_cfg.algo`` in :data:`~pepcrl_tools.agents.registry.BASELINES`)
    runs the same loop with its own learner; ``algo_cfg`` is its config (default if None).

    ``resume`` continues from a :class:`TrainState` saved by ``on_epoch_end`` at the end
    of an epoch: the following epochs run exactly as they would have without the stop.
    ``workers`` > 1 runs each epoch's episodes on that many processes, each with its own
    world from ``env_factory`` (which must then pickle): the run is the same for any K
    (:mod:`pepcrl_tools.agents.rollouts`)."""
    tc = train_cfg or TrainConfig()
    rec = recorder or NullRecorder()
    env = env_factory()
    spec = LearnerSpec(
        n_pursuers=env.scenario.n_pursuers,
        n_evaders=env.scenario.n_evaders,
        cognition=cognition_cfg or CognitionConfig(),
        dqn=dqn_cfg or DQNConfig(),
        pn=pn_cfg or PNConfig(),
        train=tc,
    )
    spec = registry.make_spec(spec, algo_cfg)  # a baseline's spec carries its own config
    if resume is not None and resume.learner.spec.to_dict() != spec.to_dict():
        raise ValueError("resume state was made with another learner configuration")
    pool = RolloutPool(env_factory, workers) if workers > 1 else None
    try:
        return _train(env, spec, rec, checkpoint_dir, on_epoch, on_epoch_end, resume, pool)
    except BaseException:
        if pool is not None:
            pool.terminate()
            pool = None
        raise
    finally:
        if pool is not None:
            pool.close()
        close = getattr(env, "close", None)
        if callable(close):
            close()  # the env came from our factory: it is ours to close


def _train(
    env: PursuitEnv,
    spec: LearnerSpec,
    rec: Recorder,
    checkpoint_dir: Path | None,
    on_epoch: Callable[[int], None] | None,
    on_epoch_end: Callable[[TrainState], None] | None = None,
    resume: TrainState | None = None,
    pool: RolloutPool | None = None,
) -> TrainResult:
    tc = spec.train
    map_enc = MapEncoding.from_network(env.network)
    with deterministic_torch(tc.deterministic, tc.torch_threads):
        learner = resume.learner if resume is not None else registry.make_learner(spec, map_enc)
        alg2 = Algorithm2(learner)
        if resume is not None:
            alg2.history = list(resume.history)
        result = TrainResult(learner=learner, epoch_rewards=np.zeros((tc.epochs, spec.n_pursuers)))
        episode_counter = resume.episode_counter if resume is not None else 0
        first_epoch = resume.epoch + 1 if resume is not None else 0
        # With workers, epoch e's test episodes play on the pool (on epoch e's weights)
        # while this process computes epoch e+1's update; what they log, and the epoch's
        # checkpoint records and hook, are written after them and before that update's
        # record, so the log is the same for any K. In-process they play before it.
        finish: Callable[[], None] | None = None
        for epoch in range(first_epoch, tc.epochs):
            eps = spec.dqn.epsilon(epoch)
            record = alg2.begin_epoch(epoch)
            if finish is not None:
                finish()
                finish = None
            if record is not None:
                rec.on_update(record)
                result.updates.append(record)
            d_train = _curriculum(env, learner, epoch)  # None unless the learner has one
            testing = tc.eval_every > 0 and (epoch + 1) % tc.eval_every == 0
            n_test = tc.eval_episodes if testing else 0
            metas: list[EpisodeMeta] = []
            jobs: list[RolloutJob] = []
            for kind, count in (("train", tc.episodes_per_epoch), ("eval", n_test)):
                for i in range(count):
                    seed = episode_seed(tc.seed, kind, epoch, i)  # type: ignore[arg-type]
                    explore = kind == "train"
                    metas.append(
                        EpisodeMeta(
                            episode=episode_counter + len(metas), epoch=epoch,
                            kind=kind, seed=seed, algo=tc.algo,  # type: ignore[arg-type]
                            epsilon=eps if explore else 0.0,
                            capture_distance=d_train if explore else None,
                        )
                    )  # fmt: skip
                    rngs = tuple(learner.explore_rngs(epoch, i)) if explore else None
                    jobs.append(
                        RolloutJob(
                            seed=seed, epsilon=metas[-1].epsilon, rngs=rngs,
                            capture_distance=metas[-1].capture_distance,
                        )
                    )  # fmt: skip
            episode_counter += len(metas)
            played: Iterator[tuple[Any, EpisodeSummary]]
            played, remote = _play_epoch(env, learner, rec, metas, jobs, pool, epoch)
            arrays = []
            for _ in range(tc.episodes_per_epoch):
                ep_arrays, summary = next(played)
                arrays.append(ep_arrays)
                result.train_summaries.append(summary)
            r_n, pn_record = alg2.end_epoch(epoch, arrays)
            result.epoch_rewards[epoch] = r_n
            if pn_record is not None:
                rec.on_pn_update(pn_record)
                result.pn_updates.append(pn_record)
            if not remote:  # in-process, the test episodes need this epoch's weights now
                played = iter(list(played))
            entries = None
            if checkpoint_dir is not None and tc.checkpoint_due(epoch):
                entries = learner.save_checkpoint(Path(checkpoint_dir), epoch)
            if on_epoch_end is not None:  # the resume state, before the next update
                on_epoch_end(
                    TrainState(
                        epoch=epoch, learner=learner, history=alg2.history,
                        episode_counter=episode_counter,
                    )
                )  # fmt: skip
            finish = functools.partial(
                _finish_epoch, rec, result, epoch, played, n_test, entries, on_epoch
            )
            log.debug("epoch %d: r=%s |G|=%d", epoch, np.round(r_n, 3), len(learner.buffer))
        if finish is not None:
            finish()
    return result


def _play_epoch(
    env: PursuitEnv,
    learner: PEPCRLLearner,
    rec: Recorder,
    metas: Sequence[EpisodeMeta],
    jobs: Sequence[RolloutJob],
    pool: RolloutPool | None,
    epoch: int,
) -> tuple[Iterator[tuple[EpisodeArrays, EpisodeSummary]], bool]:
    """The epoch's episodes in job order, each recorded (hooks in order) as it is
    yielded, and whether they play on the pool: there every job is queued now, with the
    epoch's weights; in this process each plays when it is asked for."""
    builder = getattr(learner, "policy_builder", None)
    if pool is None or builder is None:  # in this process (a learner without a builder too)
        return _play_here(env, learner, rec, metas, jobs), False
    return _play_remote(rec, metas, pool.submit(epoch, builder(), jobs)), True


def _play_here(
    env: PursuitEnv,
    learner: PEPCRLLearner,
    rec: Recorder,
    metas: Sequence[EpisodeMeta],
    jobs: Sequence[RolloutJob],
) -> Iterator[tuple[EpisodeArrays, EpisodeSummary]]:
    for meta, job in zip(metas, jobs, strict=True):
        rec.on_episode_start(meta)
        arrays, summary = play(env, learner.policy, job, on_step=rec.on_step)
        rec.on_episode_end(summary)
        yield arrays, summary


def _play_remote(
    rec: Recorder, metas: Sequence[EpisodeMeta], results: Iterator[Any]
) -> Iterator[tuple[EpisodeArrays, EpisodeSummary]]:
    for meta, packed in zip(metas, results, strict=True):
        rec.on_episode_start(meta)
        for t in range(len(packed)):
            rec.on_step(*packed.step(t))
        rec.on_episode_end(packed.summary)
        yield packed.arrays, packed.summary


def _finish_epoch(
    rec: Recorder,
    result: TrainResult,
    epoch: int,
    played: Iterator[tuple[Any, EpisodeSummary]],
    n_test: int,
    entries: list[CheckpointEntry] | None,
    on_epoch: Callable[[int], None] | None,
) -> None:
    """The end of an epoch in the log: its test episodes (recorded as they are taken
    from ``played``), its checkpoint records, then the ``on_epoch`` hook."""
    tests = [s for _, s in played]
    if n_test:
        result.eval_summaries.append((epoch, tests))
    if entries is not None:
        for agent, sha, path in entries:
            rec.on_checkpoint(epoch, agent, sha, path)
        result.checkpoints.append((epoch, entries))
    if on_epoch is not None:
        on_epoch(epoch)


def _curriculum(env: PursuitEnv, learner: Any, epoch: int) -> float | None:
    """A learner's curriculum capture distance for this epoch's training episodes
    (TD3-DMAP); :func:`~pepcrl_tools.agents.rollouts.play` sets it on the world for
    those episodes only, and the world's own d_min holds for the test episodes. None: no
    curriculum, or a world without the setting."""
    schedule = getattr(learner, "capture_distance", None)
    config = getattr(env, "config", None)
    if schedule is None or config is None or not hasattr(env, "set_capture_distance"):
        return None
    return float(schedule(epoch, config.capture_distance))


def evaluate(
    env: PursuitEnv,
    policy: PEPCRLPolicy,
    *,
    episodes: int,
    seed: int,
    recorder: Recorder | None = None,
    algo: str = "pepcrl",
) -> list[EpisodeSummary]:
    """Greedy episodes (ε = 0) for metric tables; nothing is stored anywhere."""
    rec = recorder or NullRecorder()
    out = []
    for i in range(episodes):
        s = _seed_for(seed, 9, i)
        rec.on_episode_start(
            EpisodeMeta(episode=i, epoch=-1, kind="eval", seed=s, algo=algo, epsilon=0.0)
        )
        out.append(run_episode(env, policy, seed=s, recorder=rec).summary)
    return out


__all__: list[Any] = [
    "Algorithm2",
    "EpisodeMeta",
    "EpisodeResult",
    "NullRecorder",
    "PursuitEnv",
    "Recorder",
    "TrainResult",
    "TrainState",
    "deterministic_torch",
    "episode_seed",
    "evaluate",
    "first_update_epoch",
    "learn_start_entries",
    "learner_updates_through",
    "run_episode",
    "train",
]
