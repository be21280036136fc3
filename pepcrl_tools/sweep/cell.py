"""Running one cell in a folder: its training run, then its evaluation, each as a child
process of ``python -m pepcrl_tools.cli.main record ...`` (one libsumo per process; a
child that dies takes nothing of the caller with it).

Where a cell stands is read from its folders, with the rules of ``record --resume``:

* training ``BASE/<id>.train``: done when the log vouches for the last epoch's
  checkpoints and no file is cut short; otherwise, when some epoch's checkpoints are
  logged, the run continues with ``record --resume`` (which sets the unfinished
  epoch's parts aside under ``superseded/``); a folder with no completed epoch is moved
  to ``BASE/.superseded/`` (never deleted) and the run starts afresh;
* evaluation ``BASE/<id>.eval`` (under the cell's own capture rule; ``<id>.eval-<rule>``
  under each further rule of ``[eval] capture``, one after another): it exists only once
  finished. It is recorded in
  ``BASE/.staging/<id>.eval`` and renamed into place when the child exits with 0; a
  staging folder that a kill left behind goes to ``BASE/.superseded/``.

A child killed by a signal (or failing otherwise, except for bad input: exit code 2) is
run again, up to ``attempts`` times, and the training run resumes from its last
logged epoch: the result is the run an uninterrupted command would have recorded.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pepcrl_tools.sweep.spec import Cell

log = logging.getLogger(__name__)

STAGING = ".staging"
SUPERSEDED = ".superseded"
LOGS = ".logs"
TrainState = Literal["none", "empty", "partial", "done"]
USAGE_EXIT = 2
"""``record``'s exit code for bad input: running it again would not help."""
STOPPED = frozenset({130, 143, -signal.SIGINT, -signal.SIGTERM})
"""Exit codes of a child stopped by Ctrl-C or SIGTERM: the sweep is being stopped, so
the cell is not run again (a SIGKILL, -9, is a crash and is)."""


class CellFailed(RuntimeError):
    """A cell's child process failed for good: the reason in one line."""


@dataclass(kw_only=True)
class CellResult:
    """What a finished cell reports to the driver."""

    id: str
    """The cell's id."""
    train_s: float = 0.0
    """Wall seconds spent training by this call (0 when it was done before)."""
    eval_s: float = 0.0
    """Wall seconds spent evaluating by this call."""
    episodes: int = 0
    """Episodes this call recorded (training, test and evaluation)."""
    attempts: int = 0
    """Child processes started by this call."""
    checkpoints: dict[str, str] = field(default_factory=dict)
    """The last epoch's checkpoint sha256 by agent id (empty for a heuristic)."""
    node: str = ""
    """The Ray node that ran the cell ('' for a local run)."""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def train_dir(base: Path, cell: Cell) -> Path:
    return base / f"{cell.id}.train"


def eval_dir(base: Path, cell: Cell, rule: str | None = None) -> Path:
    """The evaluation folder under ``rule`` (None: the cell's first): ``<id>.eval`` under
    the cell's own capture rule, ``<id>.eval-<rule>`` under another (``[eval] capture``)."""
    rule = cell.rules[0] if rule is None else rule
    suffix = "" if rule == cell.capture else f"-{rule}"
    return base / f"{cell.id}.eval{suffix}"


def eval_dirs(base: Path, cell: Cell) -> list[Path]:
    """Every evaluation folder of the cell, one per capture rule it is evaluated under."""
    return [eval_dir(base, cell, rule) for rule in cell.rules]


def finished(base: Path, cell: Cell) -> bool:
    """Every evaluation folder of the cell is in place (each is renamed there complete)."""
    return all(p.is_dir() for p in eval_dirs(base, cell))


def training_state(run: Path, epochs: int) -> tuple[TrainState, int]:
    """(state, last logged epoch or -1) of a training folder (module doc)."""
    from recorders import LogError, open_run

    if not run.exists():
        return "none", -1
    if not (run / "manifest.json").is_file():
        return "empty", -1
    try:
        opened = open_run(run)
    except LogError:
        return "empty", -1
    logged = {c.epoch for c in opened.checkpoints()}
    last = max(logged, default=-1)
    if last < 0:
        return "empty", -1
    if last >= epochs - 1 and not opened.problems:
        return "done", last
    return "partial", last


def last_checkpoints(run: Path) -> dict[str, str]:
    """The logged sha256 of the last epoch's checkpoint files, by agent id."""
    from recorders import open_run

    records = list(open_run(run).checkpoints())
    if not records:
        return {}
    last = max(r.epoch for r in records)
    return {str(r.agent): r.sha256 for r in records if r.epoch == last}


def _set_aside(path: Path, base: Path) -> Path:
    dest_dir = base / SUPERSEDED
    dest_dir.mkdir(parents=True, exist_ok=True)
    dest = dest_dir / path.name
    k = 0
    while dest.exists():
        k += 1
        dest = dest_dir / f"{path.name}.{k}"
    shutil.move(str(path), dest)
    log.info("moved %s to %s", path, dest)
    return dest


def _load_prctl() -> Callable[..., int] | None:
    """libc's prctl, looked up once in the parent: the child between fork and exec must
    not search for libraries (find_library spawns processes, and the parent has threads)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL("libc.so.6", use_errno=True).prctl  # type: ignore[no-any-return]
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG


def record_command(args: tuple[str, ...] | list[str]) -> list[str]:
    """The child's command line: this interpreter running the CLI's ``main``."""
    return [sys.executable, "-m", "pepcrl_tools.cli.main", *args]


ChildHook = Callable[[str, "subprocess.Popen[bytes]"], None]
"""Called with (stage, process) right after a child starts: 'train' or 'eval'."""


def _run_child(args: list[str], log_path: Path, stage: str, on_child: ChildHook | None) -> int:
    log_path.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "200", **_one_thread_each()}
    with open(log_path, "ab") as out:
        out.write(f"$ record {' '.join(args[1:])}\n".encode())
        out.flush()
        # SIGINT stays the child's: record closes its files and exits with 130
        proc = subprocess.Popen(
            record_command(args),
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            preexec_fn=_die_with_parent,
        )
        if on_child is not None:
            on_child(stage, proc)
        try:
            return proc.wait()
        except BaseException:
            # the caller was interrupted: stop the child the way Ctrl-C would
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            raise


THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""One BLAS/OpenMP thread per child, as Ray gives a task of one CPU: each cell is one
process on one core, and K cells with a thread per core each would oversubscribe."""


def _one_thread_each() -> dict[str, str]:
    return {name: "1" for name in THREAD_VARS if name not in os.environ}


def _last_line(log_path: Path) -> str:
    try:
        lines = [ln for ln in log_path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no output"
    errors = [ln for ln in lines if ln.startswith("error:")]
    return (errors or lines or ["no output"])[-1].strip()


def _episodes(run: Path) -> int:
    from recorders import LogError, open_run

    try:
        return len(open_run(run).episodes)
    except LogError:
        return 0


def run_cell(
    cell: Cell,
    base: Path,
    *,
    attempts: int = 3,
    on_child: ChildHook | None = None,
) -> CellResult:
    """Bring ``cell`` to finished inside ``base`` (module doc); CellFailed if a child
    fails for good."""
    base.mkdir(parents=True, exist_ok=True)
    logs = base / LOGS
    result = CellResult(id=cell.id)
    train = train_dir(base, cell)
    if cell.learns:
        assert cell.train_args is not None
        while True:
            state, last = training_state(train, cell.epochs)
            if state == "done":
                break
            if result.attempts >= attempts:
                raise CellFailed(
                    f"{cell.id}: training still unfinished after {attempts} attempts "
                    f"(last logged epoch {last}): {_last_line(logs / f'{cell.id}.train.log')}"
                )
            if state == "empty":
                _set_aside(train, base)
            args = [*cell.train_args, "--workers", str(cell.train_workers), "--out", str(train)]
            if state == "partial":
                args.append("--resume")
            before = _episodes(train) if state == "partial" else 0
            t0 = time.monotonic()
            result.attempts += 1
            code = _run_child(args, logs / f"{cell.id}.train.log", "train", on_child)
            result.train_s += time.monotonic() - t0
            result.episodes += max(0, _episodes(train) - before)
            if code in STOPPED:
                raise CellFailed(f"{cell.id}: stopped (training exit code {code})")
            if code == USAGE_EXIT:
                raise CellFailed(f"{cell.id}: {_last_line(logs / f'{cell.id}.train.log')}")
            if code != 0:
                log.warning("%s: training child exited with %s; resuming", cell.id, code)
        result.checkpoints = last_checkpoints(train)
    for rule in cell.rules:
        _evaluate(cell, base, rule, train, result, attempts, on_child)
    return result


def _evaluate(
    cell: Cell,
    base: Path,
    rule: str,
    train: Path,
    result: CellResult,
    attempts: int,
    on_child: ChildHook | None,
) -> None:
    """The cell's evaluation under ``rule``, unless its folder is in place already."""
    final = eval_dir(base, cell, rule)
    if final.is_dir():
        return
    logs = base / LOGS
    log_path = logs / f"{final.name}.log"
    staging = base / STAGING / final.name
    tries = 0
    while True:
        if staging.exists():
            _set_aside(staging, base)
        staging.parent.mkdir(parents=True, exist_ok=True)
        args = [*cell.eval_args_for(rule), "--workers", str(cell.eval_workers),
                "--out", str(staging)]  # fmt: skip
        if cell.learns:
            args += ["--checkpoint", str(train)]
        t0 = time.monotonic()
        tries += 1
        result.attempts += 1
        code = _run_child(args, log_path, "eval", on_child)
        result.eval_s += time.monotonic() - t0
        if code == 0:
            break
        if code in STOPPED:
            raise CellFailed(f"{cell.id}: stopped (evaluation exit code {code})")
        if code == USAGE_EXIT or tries >= attempts:
            raise CellFailed(f"{cell.id}: {_last_line(log_path)}")
        log.warning("%s: evaluation child exited with %s; running it again", final.name, code)
    result.episodes += _episodes(staging)
    os.replace(staging, final)


def folder_files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (lock files aside) as {relative path: bytes}."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != ".lock":
            out[p.relative_to(folder).as_posix()] = p.read_bytes()
    return out


def write_folder(folder: Path, files: dict[str, bytes]) -> None:
    """Write ``files`` ({relative path: bytes}) into a new ``folder``, fsync'ed, then
    rename it into place (an existing folder of that name is replaced)."""
    tmp = folder.with_name(folder.name + ".incoming")
    if tmp.exists():
        shutil.rmtree(tmp)
    for rel, data in files.items():
        target = tmp / rel
        if ".." in Path(rel).parts or Path(rel).is_absolute():
            raise ValueError(f"refusing a file outside its folder: {rel}")
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(target, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    tmp.mkdir(parents=True, exist_ok=True)
    if folder.exists():
        old = folder.with_name(folder.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(folder, old)
        os.replace(tmp, folder)
        shutil.rmtree(old)
    else:
        os.replace(tmp, folder)
