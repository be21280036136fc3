"""Rebuilding learners without the simulator: G from logged episodes, and replay.

:func:`replay` re-executes an online run's update schedule from its logged training
episodes alone (Algorithm 2's learning side, :class:`~pepcrl_tools.agents.train.Algorithm2`,
fed the logged episodes in order). The learner's randomness (network initialisation,
personalized-set and minibatch sampling) derives from the stored seed and does not
depend on acting, so with the same spec, the same map and the same episodes it
reproduces the online checkpoints bit for bit on CPU. :func:`first_divergence` names
the first update whose record differs.

Episodes come in as :class:`~pepcrl_tools.agents.buffer.EpisodeArrays`; build them from
logged frames and decisions with :class:`~pepcrl_tools.agents.buffer.EpisodeBuilder`
(``add(frame, actions, targets)`` per frame, then ``finish()``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pepcrl_tools.agents.buffer import EpisodeArrays
from pepcrl_tools.agents.checkpoint import CheckpointEntry
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner, PNRecord, UpdateRecord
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


def replay(
    spec: LearnerSpec,
    map_enc: MapEncoding,
    epochs: Iterable[EpochLog],
    *,
    checkpoint_dir: Path | None = None,
    checkpoint_epochs: Iterable[int] = (),
) -> ReplayResult:
    """Run Algorithm 2's learning side over logged epochs; checkpoint where asked."""
    want = set(checkpoint_epochs)
    tc = spec.train
    with deterministic_torch(tc.deterministic, tc.torch_threads):
        learner = PEPCRLLearner(spec, map_enc)
        alg2 = Algorithm2(learner)
        out = ReplayResult(learner=learner)
        for log in epochs:
            rec = alg2.begin_epoch(log.epoch)
            if rec is not None:
                out.updates.append(rec)
            r_n, pn_rec = alg2.end_epoch(log.epoch, log.episodes)
            out.epoch_rewards.append(r_n)
            if pn_rec is not None:
                out.pn_updates.append(pn_rec)
            if checkpoint_dir is not None and log.epoch in want:
                out.checkpoints.append(
                    (log.epoch, learner.save_checkpoint(Path(checkpoint_dir), log.epoch))
                )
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
