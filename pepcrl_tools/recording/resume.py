"""``record --resume``: continue an interrupted training run from its last complete epoch.

:func:`prepare_resume` finds the last epoch whose checkpoint hashes are in the log,
loads its resume state, checks that the state reproduces those hashes, moves the log
files of any later, unfinished epoch to ``superseded/`` (nothing recorded is deleted),
closes a kept file a crash left without its footer, and returns the state to continue
from. What it did is told through ``say`` (the CLI prints it).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pepcrl_tools.errors import UserError
from pepcrl_tools.recording import RESUME, SUPERSEDED
from pepcrl_tools.recording.configs import stored_configs

Say = Callable[..., None]
"""Tells the user one line (``say(text, soft_wrap=...)``); the CLI passes rich's print."""


def prepare_resume(
    out: Path, manifest: dict[str, Any], cfgs: dict[str, Any], *, say: Say
) -> tuple[Any, dict]:
    """Load the last complete epoch's state after checking it against the log."""
    import torch

    from pepcrl_tools.agents.registry import checkpoint_agent_id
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
    cfgs = stored_configs(old, f"{out}/manifest.json")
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
        say(f"resume: moved {', '.join(moved)} (epochs after {epoch}) to {SUPERSEDED}/")
    _seal_kept(run, max(files_of[epoch]), dest, say)
    say(f"resume: continuing after epoch {epoch}")
    return state, cfgs


def _free(path: Path) -> Path:
    """``path``, or ``path.1``, ``path.2``... if a file of that name was set aside before."""
    k, out = 0, path
    while out.exists():
        k += 1
        out = path.with_name(f"{path.name}.{k}")
    return out


def _seal_kept(run: Any, kept: Path, superseded: Path, say: Say) -> None:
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
    say(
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
