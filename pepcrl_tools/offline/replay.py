"""Replay a logged online training run from its logs alone, and check it bit for bit.

:func:`replay_run` rebuilds each epoch's training episodes from the log (kind ``train``,
identified by epoch and by their reset seed, so a run that was interrupted and resumed
replays too; ``superseded/`` is not read), feeds them to
:func:`pepcrl_tools.agents.offline.replay_epochs` in order, and per epoch compares

1. the Algorithm 1 update against the logged ``/learner/update`` records (PN scores,
   sampling probabilities, chosen experiences, IS weights, β, ε, DQN loss, per agent);
2. the PN update against ``/learner/pn`` (Δr, loss);
3. the checkpoint files against the logged ``/learner/checkpoint`` hashes; a file whose
   hash differs is compared tensor by tensor with the run's own checkpoint file.

It stops after the first epoch where anything differs and names the epoch, the agent
(pursuer n, cognition, PN) and the field or tensor.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.baseline import BaselineUpdateRecord
from pepcrl_tools.agents.checkpoint import CheckpointError, file_sha256, read_state_file
from pepcrl_tools.agents.offline import EpochLog, EpochReplay, PNTriple, replay_epochs
from pepcrl_tools.agents.pepcrl import LearnerSpec, UpdateRecord
from pepcrl_tools.agents.train import episode_seed
from pepcrl_tools.offline.logs import (
    LoggedRun,
    OfflineInputError,
    learner_spec,
    map_encoding,
    open_logged,
    stream_episodes,
)
from recorders import CheckpointRecord, EpisodeRef, PNUpdateRecord
from recorders import UpdateRecord as LoggedUpdate

log = logging.getLogger(__name__)

CHECKPOINTS = "checkpoints"


def agent_label(agent: int | str) -> str:
    """'pursuer 2', 'cognition', 'PN' or a baseline's 'actor', 'critic', 'mixer' for a log
    agent id or a checkpoint file name."""
    if isinstance(agent, str):
        if agent.startswith("pursuer_"):
            return f"pursuer {agent.split('_', 1)[1]}"
        return "PN" if agent == "pn" else agent
    return registry.agent_label(agent)


def agent_id_of(name: str) -> int:
    """The log's agent id of a checkpoint file: n for pursuer_n, -1 PN, -2 cognition,
    -3.. a baseline's shared networks."""
    return registry.checkpoint_agent_id(name)


@dataclass(frozen=True, kw_only=True)
class Divergence:
    """Where the replay first differs from the log."""

    epoch: int
    stage: str
    """'update' (Algorithm 1), 'pn' (PN update) or 'checkpoint'."""
    agent: str
    """'pursuer n', 'cognition' or 'PN'."""
    field: str
    """The record field or checkpoint tensor that differs."""
    update: int | None = None
    """The logged update number (stage 'update')."""

    def describe(self) -> str:
        where = f"update {self.update}, " if self.update is not None else ""
        what = "tensor" if self.stage == "checkpoint" else "field"
        return (
            f"epoch {self.epoch}: {where}{self.stage} of {self.agent} diverges "
            f"({what} {self.field})"
        )


@dataclass(kw_only=True)
class ReplayReport:
    run: Path
    epochs_replayed: list[int] = field(default_factory=list)
    updates_checked: int = 0
    """Per-agent update records compared equal."""
    pn_checked: int = 0
    checkpoint_files_checked: int = 0
    """Checkpoint files whose hash matched the log."""
    divergence: Divergence | None = None
    checkpoint_divergence: Divergence | None = None
    """The first checkpoint tensor that differs (epoch of ``divergence``), if any."""
    stopped: str | None = None
    """Why the replay ended before the last logged epoch (missing episodes)."""
    skipped: list[str] = field(default_factory=list)
    pn_triples: list[PNTriple] = field(default_factory=list)

    @property
    def reproduced(self) -> bool:
        return self.divergence is None and self.stopped is None


class _Peek:
    """Logged records of one topic, taken epoch by epoch (they are in epoch order)."""

    def __init__(self, it: Iterator[Any]) -> None:
        self._it = it
        self._next: Any = next(it, None)

    def take(self, epoch: int) -> list[Any]:
        out = []
        while self._next is not None and self._next.epoch <= epoch:
            if self._next.epoch == epoch:
                out.append(self._next)
            self._next = next(self._it, None)
        return out


def _epoch_refs(lr: LoggedRun, spec: LearnerSpec) -> tuple[dict[int, list[EpisodeRef]], str | None]:
    """Each epoch's training episodes in the order they ran; the first gap, if any."""
    tc = spec.train
    by_seed: dict[tuple[int, int], EpisodeRef] = {}
    for r in lr.run.episodes:
        if r.kind == "train" and r.epoch >= 0:
            by_seed[(r.epoch, r.seed)] = r  # a later copy (resumed run) wins
    if not by_seed:
        return {}, None
    last = max(e for e, _ in by_seed)
    out: dict[int, list[EpisodeRef]] = {}
    for epoch in range(min(last + 1, tc.epochs)):
        refs = []
        for i in range(tc.episodes_per_epoch):
            found = by_seed.get((epoch, episode_seed(tc.seed, "train", epoch, i)))
            if found is None:
                return out, f"epoch {epoch}: training episode {i} is not in the logs"
            refs.append(found)
        out[epoch] = refs
    if last + 1 < tc.epochs:
        return out, (
            f"epochs {last + 1}..{tc.epochs - 1} have no complete training episode in the "
            "logs (run cut short or still recording)"
        )
    return out, None


def _f32(a: Any) -> np.ndarray:
    return np.asarray(a, dtype=np.float32)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))


def compare_update(rec: UpdateRecord, logged: list[LoggedUpdate]) -> Divergence | None:
    """The first field of the first agent whose logged update differs from ``rec``."""
    n_agents = rec.pn_scores.shape[0]
    by_agent = {u.agent: u for u in logged}
    pos = np.searchsorted(rec.entry_ids, rec.chosen_ids)
    for n in range(n_agents):
        u = by_agent.get(n)
        label = f"pursuer {n}"
        if u is None:
            return Divergence(epoch=rec.epoch, stage="update", agent=label, field="(not logged)")
        checks = (
            ("pn_scores", _same(_f32(rec.pn_scores[n]), u.pn_scores)),
            ("sampling_probs", _same(_f32(rec.probabilities[n]), u.sampling_probs)),
            ("chosen_ids", _same(np.asarray(rec.chosen_ids[n], np.int64), u.chosen_ids)),
            ("is_weights", _same(_f32(rec.is_weights[n][pos[n]]), u.is_weights)),
            ("beta", float(rec.beta) == u.beta),
            ("epsilon", float(rec.epsilon) == u.epsilon),
            ("dqn_loss", float(rec.dqn_loss[n]) == u.dqn_loss),
            *_baseline_checks(rec, n, u),
        )
        for name, ok in checks:
            if not ok:
                return Divergence(
                    epoch=rec.epoch, stage="update", agent=label, field=name, update=u.update
                )
    extra = sorted(set(by_agent) - set(range(n_agents)))
    if extra:
        return Divergence(epoch=rec.epoch, stage="update", agent=f"pursuer {extra[0]}",
                          field="(logged, not replayed)")  # fmt: skip
    return None


def _baseline_checks(rec: UpdateRecord, n: int, u: LoggedUpdate) -> list[tuple[str, bool]]:
    """A baseline update's actor loss, entropy and named figures against the log."""
    if not isinstance(rec, BaselineUpdateRecord):
        return []
    checks = [
        ("actor_loss", float(rec.actor_loss[n]) == u.actor_loss),
        ("entropy", float(rec.entropy[n]) == u.entropy),
    ]
    for name, values in rec.extra.items():
        logged = u.losses.get(name)
        same = logged is not None and float(np.float32(values[n])) == logged
        checks.append((name, same))
    return checks


def _compare_pn(ep: EpochReplay, logged: list[PNUpdateRecord]) -> Divergence | None:
    rec = ep.pn_update
    if rec is None and not logged:
        return None
    if rec is None or len(logged) != 1:
        what = "(logged, not replayed)" if rec is None else "(replayed, not logged)"
        return Divergence(epoch=ep.epoch, stage="pn", agent="PN", field=what)
    u = logged[0]
    if not _same(_f32(rec.delta_r), u.delta_r):
        return Divergence(epoch=ep.epoch, stage="pn", agent="PN", field="delta_r")
    if float(rec.loss) != u.pn_loss:
        return Divergence(epoch=ep.epoch, stage="pn", agent="PN", field="pn_loss")
    return None


def first_tensor_difference(mine: Path, theirs: Path) -> str:
    """The first tensor (sorted by name) that differs between two checkpoint files."""
    try:
        a, meta_a = read_state_file(mine)
        b, meta_b = read_state_file(theirs)
    except CheckpointError as exc:
        return f"(run's file unreadable: {exc})"
    for name in sorted(set(a) | set(b)):
        if name not in a or name not in b:
            return f"{name} (only in {'the run' if name in b else 'the replay'})"
        ta, tb = a[name], b[name]
        if ta.dtype != tb.dtype or ta.shape != tb.shape or not bool((ta == tb).all()):
            return name
    return "(header meta)" if meta_a != meta_b else "(none: same tensors, other bytes)"


def _compare_checkpoint(
    lr: LoggedRun, ep: EpochReplay, logged: list[CheckpointRecord]
) -> tuple[Divergence | None, int]:
    want = {c.agent: c for c in logged}  # the last record per agent wins
    got = {agent_id_of(e.agent): e for e in ep.checkpoint or []}
    matched = 0
    for agent_id in sorted(set(want) | set(got), key=lambda a: (a < 0, abs(a))):
        label = agent_label(agent_id)
        if agent_id not in got or agent_id not in want:
            what = "(file not replayed)" if agent_id not in got else "(hash not logged)"
            return Divergence(epoch=ep.epoch, stage="checkpoint", agent=label, field=what), matched
        entry, rec = got[agent_id], want[agent_id]
        if entry.sha256 == rec.sha256:
            matched += 1
            continue
        theirs = lr.path / CHECKPOINTS / entry.path.parent.name / entry.path.name
        if not theirs.is_file():
            theirs = Path(rec.path)  # the run folder moved without its checkpoints?
        if not theirs.is_file():
            tensor = "(run's checkpoint file not found)"
        elif file_sha256(theirs) != rec.sha256:
            tensor = "(run's checkpoint file does not match its logged hash)"
        else:
            tensor = first_tensor_difference(entry.path, theirs)
        return Divergence(epoch=ep.epoch, stage="checkpoint", agent=label, field=tensor), matched
    return None, matched


def replay_run(
    path: str | Path,
    *,
    out_dir: Path | None = None,
    collect_pn: bool = False,
    on_episode: Callable[[EpisodeRef], None] | None = None,
    on_epoch: Callable[[EpochReplay], None] | None = None,
) -> ReplayReport:
    """Replay the training run at ``path`` (see the module docstring).

    Replayed checkpoints go to ``out_dir/checkpoints`` (a temporary folder, removed after,
    when ``out_dir`` is None). ``collect_pn`` keeps each PN update's (experiences, θ, Δr)
    triple for :mod:`pepcrl_tools.offline.pn_fit`."""
    lr = open_logged(path)
    if "train_config" not in lr.manifest:
        raise OfflineInputError(f"{path}: not an online training run (no train_config)")
    spec = learner_spec(lr.manifest)
    epochs, gap = _epoch_refs(lr, spec)
    report = ReplayReport(run=Path(path), skipped=list(lr.skipped))
    if not epochs:
        raise OfflineInputError(
            f"{path}: no usable training episode to replay" + (f" ({gap})" if gap else "")
        )
    map_enc, _ = map_encoding(lr.run)
    logged_ckpt: dict[int, list[CheckpointRecord]] = {}
    for c in lr.run.checkpoints():
        logged_ckpt.setdefault(c.epoch, []).append(c)
    updates = _Peek(lr.run.updates())
    pn_updates = _Peek(lr.run.pn_updates())
    tmp = Path(tempfile.mkdtemp(prefix="pepcrl-replay-")) if out_dir is None else None
    ckpt_dir = (tmp if tmp is not None else Path(out_dir)) / CHECKPOINTS  # type: ignore[arg-type]

    def epoch_logs() -> Iterator[EpochLog]:
        for epoch, refs in epochs.items():
            arrays = [a for _r, a in stream_episodes(lr, map_enc, refs, on_episode=on_episode)]
            yield EpochLog(epoch=epoch, episodes=arrays)

    try:
        for ep in replay_epochs(
            spec, map_enc, epoch_logs(), checkpoint_dir=ckpt_dir,
            checkpoint_epochs=set(logged_ckpt),
        ):  # fmt: skip
            report.epochs_replayed.append(ep.epoch)
            if ep.pn_triple is not None and collect_pn:
                report.pn_triples.append(ep.pn_triple)
            div = None
            logged_up = updates.take(ep.epoch)
            if ep.update is not None or logged_up:
                if ep.update is None:
                    div = Divergence(epoch=ep.epoch, stage="update", agent="pursuer 0",
                                     field="(logged, not replayed)")  # fmt: skip
                else:
                    div = compare_update(ep.update, logged_up)
                if div is None:
                    report.updates_checked += len(logged_up)
            pn_div = _compare_pn(ep, pn_updates.take(ep.epoch))
            if pn_div is None and ep.pn_update is not None:
                report.pn_checked += 1
            div = div or pn_div
            ck_div, matched = _compare_checkpoint(lr, ep, logged_ckpt.get(ep.epoch, []))
            report.checkpoint_files_checked += matched
            if on_epoch is not None:
                on_epoch(ep)
            if div is not None or ck_div is not None:
                report.divergence = div or ck_div
                report.checkpoint_divergence = ck_div
                return report
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    if gap is not None:
        report.stopped = gap
    return report
