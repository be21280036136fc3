"""Rebuilding learners without the simulator: G from logged episodes, and replay.

:func:`replay` re-executes an online run's update schedule from its logged training
episodes alone (Algorithm 2's learning side, :class:`~pepcrl_tools.agents.train.Algorithm2`,
fed the logged episodes in order). The learner's randomness (network initialisation,
personalized-set and minibatch sampling) derives from the stored seed and does not
depend on acting, so with the same spec, the same map and the same episodes it
reproduces the online checkpoints bit for bit on CPU. :func:`replay_epochs` is the same
one epoch at a time (stop iterating to stop; it also hands out each PN update's
(experiences, θ, Δr) :class:`PNTriple` for the offline PN trainer).
:func:`first_divergence` names the first update whose record differs.

Episodes come in as :class:`~pepcrl_tools.agents.buffer.EpisodeArrays`; build them from
logged frames and decisions with :class:`~pepcrl_tools.agents.buffer.EpisodeBuilder`
(``add(frame, actions, targets)`` per frame, then ``finish()``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.buffer import EpisodeArrays
from pepcrl_tools.agents.checkpoint import CheckpointEntry
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import (
    LearnerSpec,
    PEPCRLLearner,
    PNRecord,
    UpdateRecord,
    _PendingPN,
)
from pepcrl_tools.agents.train import Algorithm2, deterministic_torch


@dataclass(frozen=True, kw_only=True)
class EpochLog:
    """One logged epoch: its training episodes in the order they ran (no eval episodes)."""

    epoch: int
    episodes: Sequence[EpisodeArrays]


@dataclass(kw_only=True)
class ReplayResult:
    learner: PEPCRLLearner
    epoch_rewards: list[np.ndarray] = field(default_factory=list)
    updates: list[UpdateRecord] = field(default_factory=list)
    pn_updates: list[PNRecord] = field(default_factory=list)
    checkpoints: list[tuple[int, list[CheckpointEntry]]] = field(default_factory=list)


@dataclass(frozen=True, kw_only=True)
class PNTriple:
    """One PN training example set of Algorithm 1: the experiences agent n's update drew,
    the agent parameters θ_n before that update, and the reward change Δr_n it caused."""

    epoch: int
    theta_NP: np.ndarray
    """float32 (N, P): every agent's flat DQN parameters before the update."""
    feats_RF: np.ndarray
    """float32 (R, F): transition features of the U distinct chosen experiences."""
    seg_R: np.ndarray
    """int64 (R,): which of the U experiences each row belongs to."""
    n_unique: int
    pair_index_NK: np.ndarray
    """int64 (N, K): agent n's k-th chosen experience, as an index into the U."""
    delta_r: np.ndarray
    """float64 (N,): Δr_n, the regression target of eq. 7."""


@dataclass(kw_only=True)
class EpochReplay:
    """What one replayed epoch did (see :func:`replay_epochs`)."""

    epoch: int
    learner: PEPCRLLearner
    reward: np.ndarray
    """float64 (N,): r_n, the per-step average reward of the epoch's episodes."""
    update: UpdateRecord | None = None
    pn_update: PNRecord | None = None
    pn_triple: PNTriple | None = None
    checkpoint: list[CheckpointEntry] | None = None


def replay_epochs(
    spec: LearnerSpec,
    map_enc: MapEncoding,
    epochs: Iterable[EpochLog],
    *,
    checkpoint_dir: Path | None = None,
    checkpoint_epochs: Iterable[int] = (),
) -> Iterator[EpochReplay]:
    """Like :func:`replay`, one epoch at a time: stop iterating to stop the replay.

    ``epochs`` may be a generator (each epoch's episodes are read only when the replay
    reaches it, so only G and one epoch's episodes are held)."""
    want = set(checkpoint_epochs)
    tc = spec.train
    with deterministic_torch(tc.deterministic, tc.torch_threads):
        learner = registry.make_learner(spec, map_enc)  # PEPCRL's or a baseline's
        alg2 = Algorithm2(learner)
        for log in epochs:
            rec = alg2.begin_epoch(log.epoch)
            pending: _PendingPN | None = learner._pending if rec is not None else None
            r_n, pn_rec = alg2.end_epoch(log.epoch, log.episodes)
            out = EpochReplay(epoch=log.epoch, learner=learner, reward=r_n, update=rec,
                              pn_update=pn_rec)  # fmt: skip
            if pn_rec is not None and pending is not None:
                out.pn_triple = PNTriple(
                    epoch=log.epoch,
                    theta_NP=pending.theta_NP.detach().numpy().astype(np.float32, copy=True),
                    feats_RF=pending.feats_RF,
                    seg_R=pending.seg_R,
                    n_unique=pending.n_unique,
                    pair_index_NK=pending.pair_index_NK,
                    delta_r=np.asarray(pn_rec.delta_r, np.float64),
                )
            if checkpoint_dir is not None and log.epoch in want:
                out.checkpoint = learner.save_checkpoint(Path(checkpoint_dir), log.epoch)
            yield out


def replay(
    spec: LearnerSpec,
    map_enc: MapEncoding,
    epochs: Iterable[EpochLog],
    *,
    checkpoint_dir: Path | None = None,
    checkpoint_epochs: Iterable[int] = (),
) -> ReplayResult:
    """Run Algorithm 2's learning side over logged epochs; checkpoint where asked."""
    out: ReplayResult | None = None
    for ep in replay_epochs(
        spec, map_enc, epochs, checkpoint_dir=checkpoint_dir, checkpoint_epochs=checkpoint_epochs
    ):
        if out is None:
            out = ReplayResult(learner=ep.learner)
        if ep.update is not None:
            out.updates.append(ep.update)
        out.epoch_rewards.append(ep.reward)
        if ep.pn_update is not None:
            out.pn_updates.append(ep.pn_update)
        if ep.checkpoint is not None:
            out.checkpoints.append((ep.epoch, ep.checkpoint))
    if out is None:
        with deterministic_torch(spec.train.deterministic, spec.train.torch_threads):
            out = ReplayResult(learner=registry.make_learner(spec, map_enc))
    return out


def _records_equal(a: object, b: object) -> bool:
    for name, va in vars(a).items():
        vb = getattr(b, name)
        if isinstance(va, np.ndarray):
            if va.shape != vb.shape or not np.array_equal(va, vb, equal_nan=va.dtype.kind == "f"):
                return False
        elif va != vb and not (isinstance(va, float) and np.isnan(va) and np.isnan(vb)):
            return False
    return True


def first_divergence(expected: Sequence[UpdateRecord], got: Sequence[UpdateRecord]) -> int | None:
    """Index of the first update whose record differs (or is missing); None if all agree."""
    for i in range(max(len(expected), len(got))):
        if i >= len(expected) or i >= len(got) or not _records_equal(expected[i], got[i]):
            return i
    return None
