"""Evaluate a trained checkpoint: ``record --checkpoint RUN[/epoch_K]``.

:func:`resolve_checkpoint` resolves which checkpoint set the option names (RUN,
RUN/checkpoints, RUN/epoch-K ...) and refuses one that is incomplete or does not match the
hashes in its run's log; :func:`checkpoint_policy_factory` returns a picklable factory
that loads that set's policy in each worker; :func:`checkpoint_info` is what the
evaluation's manifest says of it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from pepcrl_tools.errors import UserError
from pepcrl_tools.recording import CHECKPOINTS
from pepcrl_tools.sim.config import Scenario


def checkpoint_policy_factory(path: Path, scenario: Scenario) -> tuple[Any, str]:
    """A picklable factory for ``record``'s workers, and the algorithm's label, for the
    checkpoint set ``path`` that :func:`resolve_checkpoint` returned."""
    import functools

    from pepcrl_tools.agents.registry import load_policy

    policy = load_policy(path)
    if (policy.n_pursuers, policy.n_evaders) != (scenario.n_pursuers, scenario.n_evaders):
        raise UserError(
            f"{path}: trained for P{policy.n_pursuers}-E{policy.n_evaders}, not {scenario.name}"
        )
    algo = str(getattr(policy, "algo", None) or _algo_of(path))
    return functools.partial(_load_checkpoint_policy, str(path)), algo


def checkpoint_info(checkpoint: Path, path: Path) -> dict[str, Any]:
    """What an evaluation's manifest says of its checkpoint: ``--checkpoint`` as given,
    the epoch of the set ``path`` it resolved to, and how many learner updates
    (Algorithm 1 calls) trained it, from the spec it stores; ``report`` marks rows whose
    checkpoint had none."""
    from pepcrl_tools.agents.checkpoint import read_state_file
    from pepcrl_tools.agents.config import TrainConfig
    from pepcrl_tools.agents.train import learner_updates_through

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


def resolve_checkpoint(checkpoint: Path) -> Path:
    """The checkpoint set that ``--checkpoint`` names: RUN (its last epoch),
    RUN/checkpoints, or one epoch as RUN/epoch-K, RUN/epoch_K, RUN/checkpoints/epoch_K
    or the folder on disk, RUN/checkpoints/epoch_0000K. The set must be complete: a
    retrain that did not finish, or an epoch whose files do not match the hashes in the
    run's log, is refused. The check reads the whole training log, so an evaluation
    resolves its checkpoint once and passes the set on."""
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
