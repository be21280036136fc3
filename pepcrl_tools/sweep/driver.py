"""The sweep folder and its driver: the manifest, each cell's state, and the loop that
hands pending cells to an executor.

``DIR/sweep.json`` lists every cell ever planned into DIR (id, fingerprint, its two
``record`` commands) and the last spec run there. ``DIR/.cells/<id>.json`` holds a
cell's state as the driver last wrote it (running, finished or failed, with times and
the error). The run folders themselves, ``DIR/<id>.train`` and ``DIR/<id>.eval`` (and
``DIR/<id>.eval-<rule>`` for each further ``[eval] capture`` rule), are the truth: a cell
is finished when all its evaluation folders exist (each is renamed into place only when
complete). One driver at a time holds ``DIR/.sweep.lock``; a cell
marked running while no driver holds the lock was interrupted and is pending again.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

from pepcrl_tools.sweep.cell import (
    CellResult,
    eval_dir,
    finished,
    train_dir,
    training_state,
)
from pepcrl_tools.sweep.cost import longest_first
from pepcrl_tools.sweep.spec import Cell, SpecError, SweepSpec

log = logging.getLogger(__name__)

MANIFEST = "sweep.json"
STATES = ".cells"
LOCK = ".sweep.lock"
FORMAT = 1
CellStatus = Literal["finished", "running", "failed", "pending"]


class SweepBusy(SpecError):
    """Another driver holds the sweep folder."""


@dataclass(frozen=True, kw_only=True)
class Plan:
    """What a sweep command will do in DIR."""

    cells: list[Cell]
    """The spec's cells, in order."""
    todo: list[Cell]
    """Those not finished yet."""
    new: list[Cell]
    """Those not in DIR's manifest before (all of them for a new DIR)."""


class Executor(Protocol):
    """Runs cells: yields (cell, result or error text) as each one ends."""

    name: str

    def run(
        self, cells: list[Cell], out: Path, on_start: Callable[[Cell], None] | None = None
    ) -> Iterator[tuple[Cell, CellResult | None, str | None]]: ...


def read_manifest(out: Path) -> dict[str, Any] | None:
    path = out / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SpecError(f"{path}: not a readable sweep manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise SpecError(f"{path}: not a sweep manifest of format {FORMAT}")
    return data


def recorded_cells(out: Path) -> list[Cell]:
    data = read_manifest(out)
    if data is None:
        raise SpecError(f"{out}: not a sweep folder (no {MANIFEST})")
    return [Cell.from_dict(c) for c in data.get("cells", [])]


def plan(spec: SweepSpec, out: Path) -> Plan:
    """Compare the spec with DIR: one line of SpecError where a cell of the same id was
    recorded with other settings (a changed spec); new cells extend DIR."""
    cells = spec.cells()
    if out.exists() and not out.is_dir():
        raise SpecError(f"{out}: exists and is not a folder")
    data = read_manifest(out) if out.is_dir() else None
    if data is None and out.is_dir() and any(p.name != LOCK for p in out.iterdir()):
        raise SpecError(f"{out}: a folder that is not a sweep (no {MANIFEST}); pick a new --out")
    old = {c["id"]: c for c in (data or {}).get("cells", [])}
    for cell in cells:
        before = old.get(cell.id)
        if before is not None and before.get("fingerprint") != cell.fingerprint:
            what = _difference(Cell.from_dict(before), cell)
            raise SpecError(
                f"{out}: cell {cell.id} was recorded with other settings ({what}); "
                "restore the spec or use a new --out"
            )
    new = [c for c in cells if c.id not in old]
    todo = [c for c in cells if not finished(out, c)]
    return Plan(cells=cells, todo=todo, new=new)


def _difference(a: Cell, b: Cell) -> str:
    for stage, x, y in (
        ("training", a.train_args, b.train_args),
        ("eval", a.eval_args, b.eval_args),
    ):
        if x == y:
            continue
        if x is None or y is None:
            return f"{stage}: {'none' if x is None else 'some'} before"
        xs, ys = _options(x), _options(y)
        for key in sorted(set(xs) | set(ys)):
            if xs.get(key) != ys.get(key):
                return f"{stage} {key} {xs.get(key, '-')} -> {ys.get(key, '-')}"
    return "commands differ"


def _options(args: tuple[str, ...]) -> dict[str, str]:
    out: dict[str, str] = {}
    items = list(args[1:])
    i = 0
    while i < len(items):
        key = items[i]
        value = items[i + 1] if i + 1 < len(items) and not items[i + 1].startswith("--") else ""
        out[key] = (out[key] + " " + value) if key in out else value
        i += 2 if value else 1
    return out


def write_manifest(out: Path, spec: SweepSpec, cells: list[Cell], spec_file: str) -> None:
    """Add ``cells`` to DIR's manifest (the old ones stay as they were)."""
    data = read_manifest(out) or {"format": FORMAT, "cells": []}
    known = {c["id"] for c in data["cells"]}
    data["cells"] += [c.to_dict() for c in cells if c.id not in known]
    data["spec"] = spec.to_dict()
    data["spec_file"] = spec_file
    _write_json(out / MANIFEST, data)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_state(out: Path, cell: Cell, state: str, **fields: Any) -> None:
    path = out / STATES / f"{cell.id}.json"
    old = read_state(out, cell)
    _write_json(path, {**old, "state": state, **fields})


def read_state(out: Path, cell: Cell) -> dict[str, Any]:
    path = out / STATES / f"{cell.id}.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


@contextlib.contextmanager
def sweep_lock(out: Path) -> Iterator[None]:
    """Hold ``DIR/.sweep.lock`` (exclusive flock) or raise SweepBusy in one line."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise SweepBusy(
                f"{out}: another sweep (pid {other}) is running in this folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)


def lock_held(out: Path) -> bool:
    import fcntl

    path = out / LOCK
    if not path.exists():
        return False
    fd = os.open(path, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


@dataclass(frozen=True, kw_only=True)
class CellRow:
    """One line of ``sweep DIR --status``."""

    cell: Cell
    status: CellStatus
    detail: str
    """Epochs logged, seconds taken, or the error."""


def status(out: Path) -> list[CellRow]:
    """Every cell of DIR's manifest: finished, running, failed or pending."""
    cells = recorded_cells(out)
    running = lock_held(out)
    rows = []
    for cell in cells:
        state = read_state(out, cell)
        train_state, last = (
            training_state(train_dir(out, cell), cell.epochs) if cell.learns else ("done", -1)
        )
        epochs = f"epoch {last + 1}/{cell.epochs}" if cell.learns else "no training"
        if finished(out, cell):
            took = state.get("result", {})
            secs = float(took.get("train_s", 0)) + float(took.get("eval_s", 0))
            rows.append(
                CellRow(cell=cell, status="finished", detail=f"{secs:.0f} s" if secs else "")
            )
        elif state.get("state") == "running" and running:
            # a Ray cell's folders are on its node until it ends: queued or running there
            where = (
                "submitted to Ray (queued or running)" if state.get("executor") == "ray" else epochs
            )
            rows.append(CellRow(cell=cell, status="running", detail=where))
        elif state.get("state") == "failed":
            rows.append(CellRow(cell=cell, status="failed", detail=str(state.get("error", ""))))
        else:
            what = "interrupted, " + epochs if train_state == "partial" else ""
            if not cell.learns or train_state in ("none",):
                what = ""
            elif train_state == "done":
                left = [r for r in cell.rules if not eval_dir(out, cell, r).is_dir()]
                what = "trained, not evaluated"
                if len(left) < len(cell.rules):
                    what += " under " + ", ".join(left)
            rows.append(CellRow(cell=cell, status="pending", detail=what))
    return rows


@dataclass(kw_only=True)
class Outcome:
    """What one sweep command did."""

    finished: list[CellResult] = field(default_factory=list)
    failed: list[tuple[Cell, str]] = field(default_factory=list)
    wall_s: float = 0.0
    """Wall seconds from the first cell handed out to the last one back."""

    @property
    def episodes(self) -> int:
        return sum(r.episodes for r in self.finished)


def run_sweep(
    spec: SweepSpec,
    out: Path,
    executor: Executor,
    *,
    spec_file: str = "",
    on_done: Callable[[Cell, CellResult | None, str | None], None] | None = None,
    on_start: Callable[[Cell], None] | None = None,
) -> Outcome:
    """Run every unfinished cell of ``spec`` in ``out`` on ``executor``; ``on_start`` and
    ``on_done`` are told as each cell starts and ends."""
    with sweep_lock(out):
        p = plan(spec, out)
        write_manifest(out, spec, p.cells, spec_file)
        outcome = Outcome()
        if not p.todo:
            return outcome

        def started(cell: Cell) -> None:
            write_state(out, cell, "running", executor=executor.name, started=time.time(),
                        error=None)  # fmt: skip
            if on_start is not None:
                on_start(cell)

        t0 = time.monotonic()
        try:
            for cell, result, error in executor.run(longest_first(p.todo), out, started):
                if result is not None:
                    write_state(out, cell, "finished", ended=time.time(), result=result.to_dict())
                    outcome.finished.append(result)
                else:
                    write_state(out, cell, "failed", ended=time.time(), error=error)
                    outcome.failed.append((cell, error or "failed"))
                if on_done is not None:
                    on_done(cell, result, error)
        finally:
            outcome.wall_s = time.monotonic() - t0
        return outcome
