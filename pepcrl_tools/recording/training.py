"""One online training run recorded to MCAP: ``record --algo A --epochs E``.

A training run folder holds:

* ``manifest.json`` with every config (sim, train, DQN, PN, cognition) and the seed;
* ``part-*.mcap`` logs, rotated at every epoch boundary: Algorithm 2's epsilon-greedy
  episodes (kind ``train``, they feed G), the greedy test episodes after each epoch
  (kind ``test``, never in G: the training curves), every learner update, PN update and
  checkpoint hash;
* ``checkpoints/epoch_K/`` one set per epoch (pursuers, cognition, PN);
* ``resume/epoch_K.pt``: the learner's whole state after epoch K (networks, optimizers,
  G, the Algorithm 2 history), written atomically once per epoch, the latest two kept.

``--resume`` (:mod:`pepcrl_tools.recording.resume`) continues after the last complete epoch.
Exploration seeds derive from (seed, epoch, episode), so the continued run is the run
that would have happened without the stop.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pepcrl_tools.errors import UserError
from pepcrl_tools.recording import CHECKPOINTS, RESUME
from pepcrl_tools.recording.configs import (
    DEFAULT_UPDATES_PER_EPOCH,
    apply_overrides,
    training_configs,
)
from pepcrl_tools.recording.resume import Say, prepare_resume

if TYPE_CHECKING:
    from pepcrl_tools.recording.setup import RecordSetup

log = logging.getLogger(__name__)

_KIND = {"train": "train", "eval": "test"}


def _log_say(text: str, **_: Any) -> None:
    log.info("%s", text)


def checkpoint_agent_id(name: str) -> int:
    """The log's integer agent id of a checkpoint file: n for ``pursuer_n``, -1 for the
    PN, -2 for the cognition module, -3.. for a baseline's shared networks
    (:data:`pepcrl_tools.agents.registry.CHECKPOINT_AGENT_IDS`)."""
    from pepcrl_tools.agents.registry import checkpoint_agent_id as agent_id

    return agent_id(name)


class McapTrainingRecorder:
    """Binds the training loop's hooks to a :class:`recorders.RunWriter`."""

    def __init__(self, writer: Any, *, run_id: str, setup: RecordSetup) -> None:
        self.writer = writer
        self.run_id = run_id
        self.setup = setup
        self._ep: Any = None
        self._meta: Any = None
        self.last_test_reward: float | None = None
        self.updates = 0
        """Algorithm 1 calls recorded by this command (a resumed run counts from its resume)."""

    def on_episode_start(self, meta: Any) -> None:
        self._meta = meta
        self._ep = self.writer.begin_episode(
            self.setup.episode_meta(
                run_id=self.run_id,
                episode_id=meta.episode,
                seed=meta.seed,
                algo=meta.algo,
                kind=_KIND.get(meta.kind, meta.kind),
                epoch=meta.epoch,
                extra=_episode_extra(meta),
            )
        )

    def on_step(self, frame: Any, decision: Any) -> None:
        self._ep.write_step(
            frame,
            q_values=decision.q_values,
            attention=decision.attention,
            feature=decision.feature,
            **_actor_outputs(decision),
        )

    def on_episode_end(self, summary: Any) -> None:
        self._ep.end(summary)
        if self._meta is not None and self._meta.kind == "eval":
            steps = max(1, summary.steps)
            self.last_test_reward = float(np.mean(summary.reward_per_agent) / steps)
        self._ep = None

    def on_update(self, record: Any) -> None:
        self.updates += 1
        chosen_pos = _positions(record.entry_ids, record.chosen_ids)
        for n in range(record.pn_scores.shape[0]):
            self.writer.write_update(
                agent=n,
                epoch=record.epoch,
                pn_scores=record.pn_scores[n],
                sampling_probs=record.probabilities[n],
                chosen_ids=record.chosen_ids[n],
                beta=record.beta,
                is_weights=record.is_weights[n][chosen_pos[n]],
                dqn_loss=float(record.dqn_loss[n]),
                epsilon=record.epsilon,
                target_loss=float(record.target_loss[n]),
                **_baseline_figures(record, n),
            )

    def on_pn_update(self, record: Any) -> None:
        self.writer.write_pn_update(
            delta_r=record.delta_r, pn_loss=float(record.loss), epoch=record.epoch
        )

    def on_checkpoint(self, epoch: int, agent: str, sha256: str, path: Path) -> None:
        self.writer.write_checkpoint(
            epoch=epoch, agent=checkpoint_agent_id(agent), sha256=sha256, path=str(path)
        )


def _episode_extra(meta: Any) -> dict[str, Any]:
    """ε, and a curriculum's capture distance where the episode ran under one."""
    extra: dict[str, Any] = {"epsilon": float(meta.epsilon)}
    d = getattr(meta, "capture_distance", None)
    if d is not None:
        extra["capture_distance"] = float(d)
    return extra


def _actor_outputs(decision: Any) -> dict[str, Any]:
    """A baseline's per-step action probabilities and values, where it has them."""
    out = {}
    for key in ("action_probs", "values"):
        value = getattr(decision, key, None)
        if value is not None:
            out[key] = value
    return out


def _baseline_figures(record: Any, n: int) -> dict[str, Any]:
    """A baseline update's actor loss, entropy and named figures for pursuer n."""
    if not hasattr(record, "actor_loss"):
        return {}
    return {
        "actor_loss": float(record.actor_loss[n]),
        "entropy": float(record.entropy[n]),
        "losses": {k: float(v[n]) for k, v in record.extra.items()},
    }


def _positions(entry_ids: np.ndarray, chosen_ids: np.ndarray) -> np.ndarray:
    """Column of each chosen entry id in the (G,) arrays."""
    index = {int(e): i for i, e in enumerate(np.asarray(entry_ids).tolist())}
    return np.vectorize(lambda e: index[int(e)], otypes=[np.int64])(chosen_ids)


def _save_state(run_dir: Path, state: Any) -> None:
    import torch

    folder = run_dir / RESUME
    folder.mkdir(exist_ok=True)
    target = folder / f"epoch_{state.epoch:05d}.pt"
    tmp = target.with_suffix(".tmp")
    torch.save(state, tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, target)
    for old in sorted(folder.glob("epoch_*.pt"))[:-2]:
        old.unlink()


def record_training(
    setup: RecordSetup,
    *,
    out: Path,
    algo: str,
    epochs: int,
    resume: bool,
    progress: Any,
    episodes_per_epoch: int = 2,
    max_cap: int | None = None,
    updates_per_epoch: int = DEFAULT_UPDATES_PER_EPOCH,
    test_episodes: int = 1,
    overrides: list[str] | None = None,
    workers: int = 1,
    say: Say = _log_say,
) -> None:
    """Train ``algo`` for ``epochs`` epochs (or continue a stopped run with ``resume``),
    recording everything to the run folder ``out``. ``progress`` is a rich ``Progress``
    (or anything with its ``add_task``/``update`` and context manager); ``say`` tells the
    user what a resume did and the closing line (default: the log)."""
    from pepcrl_tools.agents.train import learner_updates_through, train
    from recorders import RunWriter
    from recorders.writer import lock_run, unlock_run

    sc = setup.scenario
    cfgs = training_configs(
        algo=algo,
        epochs=epochs,
        seed=setup.seed,
        scenario=sc,
        episodes_per_epoch=episodes_per_epoch,
        max_cap=max_cap,
        updates_per_epoch=updates_per_epoch,
        test_episodes=test_episodes,
    )
    cfgs = apply_overrides(cfgs, overrides)
    epochs = cfgs["train"].epochs
    manifest = setup.manifest(
        algo,
        {
            "kind": "training",
            "epochs": epochs,
            **{f"{k}_config": v.to_dict() for k, v in cfgs.items()},
        },
    )
    net_path = setup.net_path
    state = None
    if resume:
        if not out.is_dir():
            raise UserError(f"{out}: no training run to resume (no such folder)")
        # one process at a time: a second --resume would number its log files alike
        lock_run(out)
        try:
            state, cfgs = prepare_resume(out, manifest, cfgs, say=say)
            epochs = cfgs["train"].epochs
            writer = RunWriter.reopen(out, net_xml=net_path, rotate_on_epoch=True)
        finally:
            unlock_run(out)  # the writer holds its own
    else:
        writer = RunWriter(out, manifest=manifest, net_xml=net_path, rotate_on_epoch=True)
    first = 0 if state is None else state.epoch + 1
    ckpt_dir = out / CHECKPOINTS
    with writer, progress:
        task = progress.add_task(
            f"{algo} {setup.map_name} {sc.name}", total=epochs, completed=first, status=""
        )
        rec = McapTrainingRecorder(
            writer, run_id=str(manifest.get("run_id") or out.name), setup=setup
        )

        def on_epoch(epoch: int) -> None:
            r = rec.last_test_reward
            done = learner_updates_through(cfgs["train"], sc.n_pursuers, epoch)
            status = f"{done} updates" + ("" if r is None else f", test reward/step {r:.2f}")
            progress.update(task, completed=epoch + 1, status=status)

        _episode_progress(rec, progress, task, cfgs["train"], first)
        due = cfgs["train"].checkpoint_due

        train(
            setup.make_world,
            train_cfg=cfgs["train"],
            dqn_cfg=cfgs["dqn"],
            pn_cfg=cfgs["pn"],
            cognition_cfg=cfgs["cognition"],
            algo_cfg=cfgs.get("algo"),
            recorder=rec,
            checkpoint_dir=ckpt_dir,
            on_epoch=on_epoch,
            # a resume continues from an epoch with logged checkpoints: only theirs are kept
            on_epoch_end=lambda s: _save_state(out, s) if due(s.epoch) else None,
            resume=state,
            workers=workers,
        )
    say(_training_summary(cfgs["train"], sc.n_pursuers, algo, out), soft_wrap=True)


def _episode_progress(rec: Any, progress: Any, task: Any, train_cfg: Any, first: int) -> None:
    """Move the progress bar within an epoch: a fraction of an epoch per finished episode
    (training and test episodes alike), from the recorder's own episode hooks, so that a
    long epoch shows movement and a sooner ETA, on a terminal and in a log file."""
    tests = train_cfg.eval_episodes if train_cfg.eval_every == 1 else 0
    per_epoch = max(1, train_cfg.episodes_per_epoch + tests)
    seen = {"episodes": 0}
    end = rec.on_episode_end

    def on_episode_end(summary: Any) -> None:
        end(summary)
        seen["episodes"] += 1
        epoch, k = divmod(seen["episodes"], per_epoch)
        if k:  # the epoch's last episode is left to on_epoch (its update and test figures)
            progress.update(
                task,
                completed=round(first + epoch + k / per_epoch, 3),
                status=f"epoch {first + epoch + 1}: episode {k}/{per_epoch}",
            )

    rec.on_episode_end = on_episode_end


def _fills(train_cfg: Any) -> str:
    """What Algorithm 1 waits for, in the words of the options that set it."""
    if train_cfg.learn_start and train_cfg.learn_start < train_cfg.max_cap:
        return f"G holds train.learn_start = {train_cfg.learn_start} entries"
    return f"G fills with --max-cap {train_cfg.max_cap}"


def _training_summary(train_cfg: Any, n_pursuers: int, algo: str, out: Path) -> str:
    """The closing line of a training run: how many learner updates it made, and why
    none when G never filled."""
    from pepcrl_tools.agents.train import first_update_epoch, learner_updates_through

    epochs = train_cfg.epochs
    updates = learner_updates_through(train_cfg, n_pursuers, epochs - 1)
    where = f"run in {out}, checkpoints in {out / CHECKPOINTS}"
    if updates == 0:
        first = first_update_epoch(train_cfg, n_pursuers)
        return (
            f"[yellow]warning:[/] 0 learner updates in {epochs} epochs: {_fills(train_cfg)} "
            f"at epoch {first} ({n_pursuers} pursuers x {train_cfg.episodes_per_epoch} "
            f"episodes per epoch); the checkpoints are untrained. Run at least {first + 1} "
            f"epochs. {where}"
        )
    steps = updates * train_cfg.updates_per_epoch
    return (
        f"trained {algo} for {epochs} epochs ({updates} learner updates, {steps} gradient "
        f"steps per agent); {where}"
    )


