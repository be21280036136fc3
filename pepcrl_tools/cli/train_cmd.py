"""Online training for ``record --algo pepcrl|a-mvp|b-mvp --epochs E``, and evaluation of
a trained checkpoint for ``record --checkpoint RUN[/epoch_K]``.

A training run folder holds:

* ``manifest.json`` with every config (sim, train, DQN, PN, cognition) and the seed;
* ``part-*.mcap`` logs, rotated at every epoch boundary: Algorithm 2's epsilon-greedy
  episodes (kind ``train``, they feed G), the greedy test episodes after each epoch
  (kind ``test``, never in G: the training curves), every learner update, PN update and
  checkpoint hash;
* ``checkpoints/epoch_K/`` one set per epoch (pursuers, cognition, PN);
* ``resume/epoch_K.pt``: the learner's whole state after epoch K (networks, optimizers,
  G, the Algorithm 2 history), written atomically once per epoch, the latest two kept.

``--resume`` finds the last epoch whose checkpoint hashes are in the log, loads its
resume state, checks that the state reproduces those hashes, moves the log files of any
later, unfinished epoch to ``superseded/`` (nothing recorded is deleted) and continues
with the next epoch. Exploration seeds derive from (seed, epoch, episode), so the
continued run is the run that would have happened without the stop.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.progress import Progress

from pepcrl_tools.cli.common import UserError, console
from pepcrl_tools.sim.config import Scenario

if TYPE_CHECKING:
    from pepcrl_tools.cli.record import RecordSetup

CHECKPOINTS = "checkpoints"
RESUME = "resume"
SUPERSEDED = "superseded"
_KIND = {"train": "train", "eval": "test"}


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


# Training defaults of `record --epochs` for pepcrl, a-mvp and b-mvp where they depart
# from the configs' own defaults (Table II's values); README, "Training defaults".
FAMILY_DQN: dict[str, Any] = {"lr": 1e-3, "tau": 0.01}
"""α 1e-3 (Table II: 1e-4) and τ 0.01 (0.001): offline, 1800 steps at Table II's values
left the TD loss at 181 and the greedy SR at 0.50; at these, SR 0.9."""
FAMILY_COGNITION: dict[str, Any] = {"lr": 1e-3}
FAMILY_PN: dict[str, Any] = {"personal_set_size": 40}
"""Draws into each personalized set (PNConfig's 8 are a few dozen junction transitions)."""
FAMILY_MAX_CAP = 240
"""|G| in entries (one pursuer, one episode): 40 episodes at N = 6. The old default,
N x episodes per epoch, replaced G wholesale every epoch."""
DEFAULT_UPDATES_PER_EPOCH = 100


def training_configs(
    *,
    algo: str,
    epochs: int,
    seed: int,
    scenario: Scenario,
    episodes_per_epoch: int,
    max_cap: int | None,
    updates_per_epoch: int,
    test_episodes: int,
) -> dict[str, Any]:
    from pepcrl_tools.agents import registry
    from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig

    family = not registry.is_baseline(algo)
    if max_cap is not None:
        cap = max_cap
    elif family:
        cap = FAMILY_MAX_CAP
    else:
        cap = scenario.n_pursuers * episodes_per_epoch
    train_cfg = TrainConfig(
        algo=algo,  # type: ignore[arg-type]
        epochs=epochs,
        seed=seed,
        episodes_per_epoch=episodes_per_epoch,
        max_cap=cap,
        updates_per_epoch=updates_per_epoch,
        eval_every=1 if test_episodes > 0 else 0,
        eval_episodes=test_episodes,
        checkpoint_every=1,
    )
    dqn_fields = {"eps_decay_epochs": max(1, epochs // 2), **registry.dqn_defaults(algo)}
    if family:
        dqn_fields.update(FAMILY_DQN)
    cfgs: dict[str, Any] = {
        "train": train_cfg,
        # ε falls linearly over the first half of the run, then stays at eps_end
        "dqn": DQNConfig(**dqn_fields),
        "pn": PNConfig(**(FAMILY_PN if family else {})),
        "cognition": CognitionConfig(**(FAMILY_COGNITION if family else {})),
    }
    if registry.is_baseline(algo):
        cfgs["algo"] = registry.config_class(algo)()  # the baseline's own settings
    return cfgs


def _parse_value(raw: str, current: Any, key: str) -> Any:
    """``raw`` as the type of the field's current value (None: 'none' or a number)."""
    text = raw.strip()
    if text.lower() == "none":
        return None
    try:
        if isinstance(current, bool):
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return text.lower() in ("true", "1", "yes")
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float) or current is None:
            return float(text)
        if isinstance(current, tuple):
            return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        kinds = {bool: "true or false", int: "an integer", tuple: "comma-separated integers"}
        kind = kinds.get(type(current), "a number")
        raise UserError(f"--set {key}={raw}: expected {kind}") from None
    return text


_UNIT = ("lam", "eps_start", "eps_end")
"""Fractions the configs do not check themselves (gamma, tau and beta0 they do)."""


def _check_value(key: str, raw: str, name: str, value: Any, default: Any) -> None:
    """What every numeric ``--set`` must satisfy before a config sees it: finite; not
    negative where the default is not; learning rates > 0; fractions in [0, 1]."""
    import math

    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if not math.isfinite(value):
        raise UserError(f"--set {key}={raw}: expected a finite number")
    if (name == "lr" or name.endswith("_lr")) and value <= 0:
        raise UserError(f"--set {key}={raw}: a learning rate must be > 0")
    if name in _UNIT and not 0 <= value <= 1:
        raise UserError(f"--set {key}={raw}: expected a value in [0, 1]")
    if isinstance(default, (int, float)) and default >= 0 and value < 0:
        raise UserError(f"--set {key}={raw}: must be >= 0")


def apply_overrides(cfgs: dict[str, Any], sets: list[str] | None) -> dict[str, Any]:
    """``--set SECTION.FIELD=VALUE`` (repeatable) on the training configs: SECTION is
    train, dqn, pn or cognition; FIELD any field of that config (see ``agents.config``)."""
    import dataclasses

    from pepcrl_tools.sim.config import ConfigError

    out = dict(cfgs)
    for item in sets or []:
        key, sep, raw = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot:
            raise UserError(f"--set {item!r}: expected SECTION.FIELD=VALUE, e.g. dqn.lr=1e-3")
        if section not in out:
            raise UserError(f"--set {key}: unknown section {section!r} ({', '.join(out)})")
        fields = {f.name for f in dataclasses.fields(out[section])}
        if name not in fields:
            raise UserError(
                f"--set {key}: {section} has no field {name!r} ({', '.join(sorted(fields))})"
            )
        value = _parse_value(raw, getattr(out[section], name), key)
        _check_value(key, raw, name, value, getattr(cfgs[section], name))
        try:
            out[section] = dataclasses.replace(out[section], **{name: value})
        except (ConfigError, TypeError, ValueError) as exc:
            raise UserError(f"--set {key}={raw}: {exc}") from None
    return out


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
    progress: Progress,
    episodes_per_epoch: int = 2,
    max_cap: int | None = None,
    updates_per_epoch: int = DEFAULT_UPDATES_PER_EPOCH,
    test_episodes: int = 1,
    overrides: list[str] | None = None,
    workers: int = 1,
) -> None:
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
            state, cfgs = _prepare_resume(out, manifest, cfgs)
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
            on_epoch_end=lambda s: _save_state(out, s),
            resume=state,
            workers=workers,
        )
    console.print(_training_summary(cfgs["train"], sc.n_pursuers, algo, out), soft_wrap=True)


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
            f"[yellow]warning:[/] 0 learner updates in {epochs} epochs: G fills at epoch "
            f"{first} with --max-cap {train_cfg.max_cap} ({n_pursuers} pursuers x "
            f"{train_cfg.episodes_per_epoch} episodes per epoch); the checkpoints are "
            f"untrained. Run at least {first + 1} epochs. {where}"
        )
    steps = updates * train_cfg.updates_per_epoch
    return (
        f"trained {algo} for {epochs} epochs ({updates} learner updates, {steps} gradient "
        f"steps per agent); {where}"
    )


def _prepare_resume(out: Path, manifest: dict[str, Any], cfgs: dict[str, Any]) -> tuple[Any, dict]:
    """Load the last complete epoch's state after checking it against the log."""
    import torch

    from recorders import open_run
    from recorders.reader import read_manifest

    if not (out / "manifest.json").is_file():
        raise UserError(f"{out}: no training run to resume (no manifest.json)")
    old, problems = read_manifest(out / "manifest.json")
    if problems:
        raise UserError(problems[0])
    if old.get("kind") not in (None, "training"):
        raise UserError(f"{out}: a {old.get('kind')} run, not a training run to resume")
    for key in ("algo", "map_sha256", "scenario", "seed", "sim_config", "n_background"):
        if key in old and json.dumps(old[key], sort_keys=True) != json.dumps(
            manifest.get(key), sort_keys=True
        ):
            raise UserError(f"{out}: --resume with a different {key} than the run was started with")
    from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig

    classes: dict[str, Any] = {
        "train": TrainConfig,
        "dqn": DQNConfig,
        "pn": PNConfig,
        "cognition": CognitionConfig,
    }
    if "algo_config" in old:
        from pepcrl_tools.agents import registry

        classes["algo"] = registry.config_class(str(old["algo"]))
    lacking = [f"{k}_config" for k in classes if not isinstance(old.get(f"{k}_config"), dict)]
    if lacking:
        raise UserError(f"{out}/manifest.json: no {lacking[0]}; not a training run's manifest")
    try:
        cfgs = {k: classes[k].from_dict(old[f"{k}_config"]) for k in classes}
    except (TypeError, ValueError, AttributeError) as exc:
        raise UserError(f"{out}/manifest.json: a config that does not load: {exc}") from None
    run = open_run(out)
    logged: dict[int, dict[int, str]] = {}
    files_of: dict[int, set[Path]] = {}
    for c in run.checkpoints():
        logged.setdefault(c.epoch, {})[c.agent] = c.sha256
        files_of.setdefault(c.epoch, set()).add(Path(c.file))
    states = {int(p.stem.split("_")[1]): p for p in (out / RESUME).glob("epoch_*.pt")}
    usable = sorted(e for e in states if e in logged)
    if not usable:
        raise UserError(f"{out}: no completed epoch to resume from (no checkpoint and state pair)")
    epoch = usable[-1]
    state = torch.load(states[epoch], weights_only=False)
    check = out / RESUME / "verify"
    shutil.rmtree(check, ignore_errors=True)
    entries = state.learner.save_checkpoint(check, epoch)
    got = {checkpoint_agent_id(a): sha for a, sha, _ in entries}
    shutil.rmtree(check, ignore_errors=True)
    if got != logged[epoch]:
        raise UserError(
            f"{out}: resume state of epoch {epoch} does not match its logged checkpoints"
        )
    # episodes and records of later epochs are set aside, never deleted
    dest = out / SUPERSEDED
    dest.mkdir(exist_ok=True)
    moved = []
    for ref_file in _files_after(out, max(files_of[epoch])):
        shutil.move(str(ref_file), _free(dest / ref_file.name))
        moved.append(ref_file.name)
    if moved:
        console.print(f"resume: moved {', '.join(moved)} (epochs after {epoch}) to {SUPERSEDED}/")
    _seal_kept(run, max(files_of[epoch]), dest)
    console.print(f"resume: continuing after epoch {epoch}")
    return state, cfgs


def _free(path: Path) -> Path:
    """``path``, or ``path.1``, ``path.2``... if a file of that name was set aside before."""
    k, out = 0, path
    while out.exists():
        k += 1
        out = path.with_name(f"{path.name}.{k}")
    return out


def _seal_kept(run: Any, kept: Path, superseded: Path) -> None:
    """A kept log part that a crash left without its footer (the crash came after its
    last checkpoint, before the next epoch began) is closed: its original goes to
    ``superseded/`` and a copy of its whole records, closed with a footer, takes its
    place, so the continued run no longer reads as cut short."""
    from recorders.writer import sealed

    info = next((f for f in run.files if f.path == kept), None)
    if info is None or info.complete or info.cut_at is None:
        return
    data = kept.read_bytes()
    original = _free(superseded / kept.name)
    shutil.copy2(kept, original)
    tmp = kept.with_suffix(".mcap.tmp")
    tmp.write_bytes(sealed(data, info.cut_at))
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, kept)
    console.print(
        f"resume: closed {kept.name}, cut at byte {info.cut_at} by the crash "
        f"(its original is in {SUPERSEDED}/)",
        soft_wrap=True,
    )


def _files_after(run_dir: Path, last_kept: Path) -> list[Path]:
    """Log parts numbered after ``last_kept``, the file holding the resumed epoch's
    checkpoints. Files rotate at every epoch boundary, so later parts hold only epochs
    after it (and whatever a crash cut short)."""

    def number(p: Path) -> int:
        tail = p.stem.rsplit("-", 1)[-1]
        return int(tail) if tail.isdigit() else -1

    keep = number(last_kept)
    return sorted((p for p in run_dir.glob("part-*.mcap") if number(p) > keep), key=number)


def checkpoint_policy_factory(checkpoint: Path, scenario: Scenario) -> tuple[Any, str]:
    """A picklable factory for ``record``'s workers, and the algorithm's label."""
    import functools

    path = _checkpoint_dir(checkpoint)
    from pepcrl_tools.agents.registry import load_policy

    policy = load_policy(path)
    if (policy.n_pursuers, policy.n_evaders) != (scenario.n_pursuers, scenario.n_evaders):
        raise UserError(
            f"{path}: trained for P{policy.n_pursuers}-E{policy.n_evaders}, not {scenario.name}"
        )
    algo = str(getattr(policy, "algo", None) or _algo_of(path))
    return functools.partial(_load_checkpoint_policy, str(path)), algo


def checkpoint_info(checkpoint: Path) -> dict[str, Any]:
    """What an evaluation's manifest says of its checkpoint: the path, its epoch, and
    how many learner updates (Algorithm 1 calls) trained it, from the spec it stores;
    ``report`` marks rows whose checkpoint had none."""
    from pepcrl_tools.agents.checkpoint import read_state_file
    from pepcrl_tools.agents.config import TrainConfig
    from pepcrl_tools.agents.train import learner_updates_through

    path = _checkpoint_dir(checkpoint)
    _, meta = read_state_file(path / "cognition.ckpt")
    spec = meta.get("spec", {})
    info: dict[str, Any] = {"checkpoint": str(checkpoint), "checkpoint_epoch": meta.get("epoch")}
    try:
        train_cfg = TrainConfig.from_dict(spec["train"])
        info["checkpoint_updates"] = learner_updates_through(
            train_cfg, int(spec["n_pursuers"]), int(meta["epoch"])
        )
    except (KeyError, TypeError, ValueError):
        info["checkpoint_updates"] = None  # a checkpoint of another algorithm's format
    return info


def _algo_of(path: Path) -> str:
    from pepcrl_tools.agents.checkpoint import read_state_file

    _, meta = read_state_file(path / "cognition.ckpt")
    return str(meta.get("spec", {}).get("train", {}).get("algo", "pepcrl"))


_EPOCH_NAME = re.compile(r"^epoch[-_]?0*(\d+)$")


def _epoch_of(name: str) -> int | None:
    """K of ``epoch-K``, ``epoch_K``, ``epoch_0000K`` or ``epochK``; None otherwise."""
    m = _EPOCH_NAME.match(name)
    return int(m.group(1)) if m else None


def _run_of(p: Path) -> Path:
    """The run folder above a checkpoints/ folder or an epoch folder."""
    if _epoch_of(p.name) is not None:
        p = p.parent
    return p.parent if p.name == CHECKPOINTS else p


def _existing(run: Path) -> list[tuple[int, Path]]:
    """(epoch, folder) of every checkpoint set on disk under ``run``, by epoch."""
    found = []
    for base in (run / CHECKPOINTS, run):
        for d in base.glob("epoch*"):
            k = _epoch_of(d.name)
            if k is not None and d.is_dir() and (d / "cognition.ckpt").is_file():
                found.append((k, d))
    return sorted(found)


def _listing(found: list[tuple[int, Path]]) -> str:
    if not found:
        return "there are no checkpoints"
    names = [f"epoch-{k}" for k, _ in found]
    shown = names if len(names) <= 6 else [*names[:3], "...", *names[-2:]]
    return "checkpoints: " + ", ".join(shown)


def _checkpoint_dir(checkpoint: Path) -> Path:
    """The checkpoint set that ``--checkpoint`` names: RUN (its last epoch),
    RUN/checkpoints, or one epoch as RUN/epoch-K, RUN/epoch_K, RUN/checkpoints/epoch_K
    or the folder on disk, RUN/checkpoints/epoch_0000K. The set must be complete: a
    retrain that did not finish, or an epoch whose files do not match the hashes in the
    run's log, is refused."""
    p = Path(checkpoint)
    if (p / "cognition.ckpt").is_file():
        return _check_complete(p, _run_of(p))
    k = _epoch_of(p.name)
    run = _run_of(p)
    if not run.exists():
        raise UserError(f"{checkpoint}: checkpoint not found ({run} does not exist)")
    found = _existing(run)
    if k is not None:
        for epoch, folder in found:
            if epoch == k:
                return _check_complete(folder, run)
        raise UserError(f"{checkpoint}: no checkpoint of epoch {k} in {run}; {_listing(found)}")
    if not p.exists():
        raise UserError(f"{checkpoint}: checkpoint not found; {_listing(found)} in {run}")
    if not found:
        raise UserError(f"{p}: no checkpoint set (expected RUN, RUN/checkpoints or RUN/epoch-K)")
    return _check_complete(found[-1][1], run)


def _check_complete(folder: Path, run: Path) -> Path:
    import hashlib

    from recorders import LogError, open_run
    from recorders.reader import read_manifest

    has_manifest = (run / "manifest.json").is_file()
    manifest = read_manifest(run / "manifest.json")[0] if has_manifest else {}
    if manifest.get("kind") == "retrain" and not (run / "retrain.json").is_file():
        raise UserError(
            f"{run}: the retrain did not finish (no retrain.json); its checkpoints may be "
            "partial: run retrain again"
        )
    if not manifest or not any(run.glob("*.mcap")):
        return folder  # a checkpoint folder on its own: nothing to check it against
    try:
        logged = {Path(c.path).name: c.sha256 for c in open_run(run).checkpoints()
                  if Path(c.path).parent.name == folder.name}  # fmt: skip
    except LogError:
        return folder
    files = sorted(folder.glob("*.ckpt"))
    if not logged:
        raise UserError(
            f"{folder}: not in the run's log; the run stopped while writing it. "
            f"{_listing([e for e in _existing(run) if e[1] != folder])}"
        )
    for f in files:
        if logged.get(f.name) not in (None, hashlib.sha256(f.read_bytes()).hexdigest()):
            raise UserError(f"{f}: does not match the sha256 in the run's log")
    missing = sorted(set(logged) - {f.name for f in files})
    if missing:
        raise UserError(f"{folder}: missing {', '.join(missing)}")
    return folder


class _CheckpointPolicy:
    """Adapts a loaded PEPCRL policy to the runner's Policy protocol (greedy, ε = 0)."""

    def __init__(self, path: str) -> None:
        import torch

        from pepcrl_tools.agents.registry import load_policy

        torch.set_num_threads(1)
        self._policy = load_policy(Path(path))
        self.name = _algo_of(Path(path))

    def reset(self, seed: int) -> None:
        self._policy.reset(seed)

    def act(self, frame: Any) -> Any:
        return self._policy.act(frame, epsilon=0.0)


def _load_checkpoint_policy(path: str, network: Any, scenario: Scenario) -> _CheckpointPolicy:
    del network, scenario
    return _CheckpointPolicy(path)
