"""The offline DQN learner: N agents trained on logged transitions, no simulator.

Logged episodes (any algorithm, any kind) stream through G in recording order, run after
run, ``passes`` times; G keeps its capacity (the oldest experience leaves first), so
memory does not grow with the logs. Once G is full, every ``episodes_per_update`` new
episodes trigger one call of Algorithm 1 (:meth:`PEPCRLLearner.update`), numbered as
epochs 0, 1, ...:

* ``sampling="pn"``: the personalized sets are drawn by the PN's scores (eq. 8-10:
  min-max priorities, β annealed from β0 to 1 over the planned updates, IS weights),
  exactly as online; the PN is the one handed in (fitted by
  :mod:`pepcrl_tools.offline.pn_fit`) and stays fixed, since no test reward exists
  offline to give Δr;
* ``sampling="uniform"``: uniform draws, IS weights 1 (the learner is a-mvp's).

Checkpoints are written with :meth:`PEPCRLLearner.save_checkpoint` (``epoch_K/``), so
``record --checkpoint`` loads them like an online run's.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pepcrl_tools.agents.checkpoint import CheckpointEntry
from pepcrl_tools.agents.config import TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner, UpdateRecord
from pepcrl_tools.agents.train import deterministic_torch
from pepcrl_tools.offline.logs import LoggedRun, stream_episodes
from recorders import EpisodeRef

log = logging.getLogger(__name__)

Sampling = Literal["pn", "uniform"]


@dataclass(frozen=True, kw_only=True)
class OfflineConfig:
    sampling: Sampling = "pn"
    """'pn': PN-prioritized with annealing and IS weights; 'uniform'."""
    capacity: int = 120
    """Capacity of G in experiences (clipped to what the logs hold)."""
    episodes_per_update: int = 2
    """Logged episodes added to G between two Algorithm 1 updates."""
    passes: int = 1
    """Passes over the logs."""
    gradient_steps: int | None = None
    """Gradient steps per update (None: the base spec's updates_per_epoch)."""
    checkpoint_every: int = 10
    """Checkpoint every this many updates (and after the last)."""
    seed: int = 0
    """Seeds the networks and the sampling of the offline learner."""


def plan_updates(n_episodes: int, n_agents: int, capacity: int, cfg: OfflineConfig) -> int:
    """How many updates the schedule makes over ``n_episodes`` logged episodes."""
    size = since = updates = 0
    for _ in range(cfg.passes):
        for _ in range(n_episodes):
            size = min(capacity, size + n_agents)
            since += 1
            if since >= cfg.episodes_per_update and size == capacity:
                updates += 1
                since = 0
    return updates


def offline_spec(
    base: LearnerSpec, cfg: OfflineConfig, *, n_episodes: int
) -> tuple[LearnerSpec, int]:
    """The offline learner's spec (and its planned updates) for ``n_episodes`` episodes."""
    n = base.n_pursuers
    capacity = max(1, min(cfg.capacity, n * n_episodes))
    planned = max(1, plan_updates(n_episodes, n, capacity, cfg))
    train = TrainConfig.from_dict(
        {
            **base.train.to_dict(),
            "algo": "pepcrl" if cfg.sampling == "pn" else "a-mvp",
            "epochs": planned,
            "episodes_per_epoch": cfg.episodes_per_update,
            "max_cap": capacity,
            "updates_per_epoch": cfg.gradient_steps or base.train.updates_per_epoch,
            "eval_every": 0,
            "eval_episodes": 0,
            "checkpoint_every": cfg.checkpoint_every,
            "seed": cfg.seed,
        }
    )
    spec = LearnerSpec(
        n_pursuers=n, n_evaders=base.n_evaders, cognition=base.cognition, dqn=base.dqn,
        pn=base.pn, train=train,
    )  # fmt: skip
    return spec, planned


@dataclass(kw_only=True)
class OfflineResult:
    learner: PEPCRLLearner
    planned_updates: int
    updates: int = 0
    episodes_read: int = 0
    checkpoints: list[tuple[int, list[CheckpointEntry]]] = field(default_factory=list)
    buffer_peak_bytes: int = 0
    """Largest G seen (its episodes' arrays and PN features)."""


def train_offline(
    spec: LearnerSpec,
    map_enc: MapEncoding,
    sources: Sequence[LoggedRun],
    cfg: OfflineConfig,
    *,
    pn_state: dict[str, Any] | None = None,
    checkpoint_dir: Path | None = None,
    on_episode: Callable[[EpisodeRef], None] | None = None,
    on_update: Callable[[UpdateRecord], None] | None = None,
    on_checkpoint: Callable[[int, list[CheckpointEntry]], None] | None = None,
) -> OfflineResult:
    """Run the schedule of the module docstring (``spec`` from :func:`offline_spec`)."""
    tc = spec.train
    with deterministic_torch(tc.deterministic, tc.torch_threads):
        learner = PEPCRLLearner(spec, map_enc)
        if pn_state is not None:
            learner.pn.load_state_dict(pn_state)
        out = OfflineResult(learner=learner, planned_updates=tc.epochs)
        last_saved = -1

        def update() -> None:
            nonlocal last_saved
            epoch = out.updates
            rec = learner.update(epoch, epsilon=0.0)
            learner._pending = None  # no test reward offline: the PN stays as fitted
            out.updates += 1
            if on_update is not None:
                on_update(rec)
            every = tc.checkpoint_every > 0 and (epoch + 1) % tc.checkpoint_every == 0
            if checkpoint_dir is not None and every:
                _save(epoch)

        def _save(epoch: int) -> None:
            nonlocal last_saved
            entries = learner.save_checkpoint(Path(checkpoint_dir), epoch)  # type: ignore[arg-type]
            out.checkpoints.append((epoch, entries))
            last_saved = epoch
            if on_checkpoint is not None:
                on_checkpoint(epoch, entries)

        since = 0
        for _ in range(cfg.passes):
            for src in sources:
                for _ref, arrays in stream_episodes(src, map_enc, on_episode=on_episode):
                    learner.buffer.add_episode(arrays)
                    out.episodes_read += 1
                    out.buffer_peak_bytes = max(out.buffer_peak_bytes, learner.buffer.nbytes)
                    since += 1
                    if since >= cfg.episodes_per_update and learner.buffer.full:
                        update()
                        since = 0
        if out.updates == 0 and len(learner.buffer) > 0:
            update()  # fewer episodes than one update needs: learn from what there is
        if checkpoint_dir is not None and out.updates > 0 and last_saved != out.updates - 1:
            _save(out.updates - 1)
    return out
