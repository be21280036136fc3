"""Where cells run: local processes (the default) or Ray tasks.

Both run a cell as child processes of ``record`` (:func:`pepcrl_tools.sweep.cell.run_cell`),
so each libsumo lives in a process of its own and a cell's result does not depend on the
executor. The local executor runs K cells at a time, each in DIR. A Ray task runs its cell
in a scratch folder under its node's Ray temp folder, starting from the cell's unfinished
training folder if the driver sends one, and returns the run folders' files as bytes:
the driver writes them into DIR, so no file system is shared. A Ray worker that dies is
retried by Ray (``max_retries``); on the same node the retry finds the scratch folder and
resumes from the last logged epoch.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pepcrl_tools.sweep.cell import (
    LOGS,
    CellFailed,
    CellResult,
    eval_dir,
    folder_files,
    run_cell,
    train_dir,
    write_folder,
)
from pepcrl_tools.sweep.spec import Cell, SpecError

log = logging.getLogger(__name__)

Done = tuple[Cell, CellResult | None, str | None]
OnStart = Callable[[Cell], None]


class LocalExecutor:
    """K cells at a time, each one's children in this machine's processes."""

    name = "local"

    def __init__(self, workers: int, *, attempts: int = 3) -> None:
        self.workers = workers
        self.attempts = attempts
        self._children: set[subprocess.Popen[bytes]] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()

    def _track(self, _stage: str, proc: subprocess.Popen[bytes]) -> None:
        with self._lock:
            self._children = {p for p in self._children if p.poll() is None}
            self._children.add(proc)
        if self._stop.is_set():
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)

    def _one(self, cell: Cell, out: Path, on_start: OnStart | None) -> CellResult:
        if self._stop.is_set():
            raise CellFailed(f"{cell.id}: not started (the sweep was stopped)")
        if on_start is not None:
            on_start(cell)
        return run_cell(cell, out, attempts=self.attempts, on_child=self._track)

    def run(self, cells: list[Cell], out: Path, on_start: OnStart | None = None) -> Iterator[Done]:
        pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="cell")
        futures: dict[Future[CellResult], Cell] = {
            pool.submit(self._one, c, out, on_start): c for c in cells
        }
        try:
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                for fut in done:
                    try:
                        yield futures[fut], fut.result(), None
                    except CellFailed as exc:
                        yield futures[fut], None, str(exc)
        finally:
            self._stop.set()
            for fut in futures:
                fut.cancel()
            with self._lock:
                for proc in self._children:
                    if proc.poll() is None:
                        with contextlib.suppress(ProcessLookupError):
                            proc.send_signal(signal.SIGINT)
            pool.shutdown(wait=True)


# ------------------------------------------------------------------------------ Ray


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _cell_task(
    cell_dict: dict[str, Any], sweep_id: str, train_files: dict[str, bytes] | None, attempts: int
) -> dict[str, Any]:
    """A Ray task: run one cell in a scratch folder on this node; return its files."""
    import ray

    cell = Cell.from_dict(cell_dict)
    root = Path(ray.get_runtime_context().get_temp_dir()) / "pepcrl-sweep" / sweep_id
    base = root / f"{cell.id}-{cell.fingerprint}"  # a stale folder of other settings is not reused
    base.mkdir(parents=True, exist_ok=True)
    train = train_dir(base, cell)
    if train_files and not train.exists():
        write_folder(train, train_files)
    (base / "task.pid").write_text(str(os.getpid()))
    try:
        result = run_cell(cell, base, attempts=attempts)
    except CellFailed as exc:
        return {"error": str(exc), "logs": _logs(base)}
    result.node = ray.get_runtime_context().get_node_id()
    reply = {
        "result": result.to_dict(),
        "train": folder_files(train) if cell.learns else None,
        "eval": {rule: folder_files(eval_dir(base, cell, rule)) for rule in cell.rules},
        "logs": _logs(base),
    }
    shutil.rmtree(base, ignore_errors=True)
    return reply


def _logs(base: Path) -> dict[str, bytes]:
    folder = base / LOGS
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.log"))} if folder.is_dir() else {}


@dataclass(frozen=True, kw_only=True)
class RayOptions:
    """How ``sweep --ray`` reaches Ray."""

    address: str
    """'auto': start a Ray for this command (or join $RAY_ADDRESS); else a cluster address."""
    workers: int
    """CPUs of a Ray started here (one cell per CPU)."""
    attempts: int = 3
    """Child processes a task may start for its cell; Ray retries a dead worker as often."""
    poll_s: float = 5.0
    """Seconds between checks of the tasks in flight (every ray call has a timeout)."""


def _check_reachable(address: str, timeout_s: float = 10.0) -> None:
    """A cluster's HOST:PORT must accept a connection within ``timeout_s``: ``ray.init``
    would otherwise retry for minutes before it gives up."""
    import socket

    if "://" in address:
        return  # ray:// (Ray Client) and other schemes: left to Ray
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise SpecError(f"--ray {address}: expected auto or HOST:PORT")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise SpecError(f"--ray {address}: no Ray cluster answers there ({exc})") from None


class RayExecutor:
    """Cells as Ray tasks of one CPU each; see the module doc."""

    name = "ray"

    def __init__(self, options: RayOptions, *, sweep_id: str) -> None:
        self.options = options
        self.sweep_id = sweep_id
        self.startup_s = 0.0
        """Seconds ``ray.init`` took (not counted in the sweep's throughput)."""
        self._temp: str | None = None

    def __enter__(self) -> RayExecutor:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        try:
            import ray
        except ImportError:
            raise SpecError(
                "--ray needs the optional extra: pip install 'pepcrl-tools[ray]' (plain ray)"
            ) from None
        t0 = time.monotonic()
        address = self.options.address
        if address == "auto" and not os.environ.get("RAY_ADDRESS"):
            # a short path: Ray's sockets live under it (107 characters at most)
            self._temp = tempfile.mkdtemp(prefix="pepcrl-ray-", dir="/tmp")
            ray.init(
                num_cpus=self.options.workers,
                include_dashboard=False,
                _temp_dir=self._temp,
                log_to_driver=False,
                configure_logging=False,
            )
        else:
            target = os.environ["RAY_ADDRESS"] if address == "auto" else address
            _check_reachable(target)
            try:
                ray.init(address=target, log_to_driver=False, configure_logging=False)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise SpecError(f"--ray {target}: cannot connect ({first})") from None
        self.startup_s = time.monotonic() - t0
        return self

    def __exit__(self, *exc: object) -> None:
        import ray

        with contextlib.suppress(Exception):
            ray.shutdown()
        if self._temp is not None:
            shutil.rmtree(self._temp, ignore_errors=True)

    def run(self, cells: list[Cell], out: Path, on_start: OnStart | None = None) -> Iterator[Done]:
        import ray

        task = ray.remote(num_cpus=1, max_retries=self.options.attempts)(_cell_task)
        refs: dict[Any, Cell] = {}
        try:
            for cell in cells:
                train = train_dir(out, cell)
                files = folder_files(train) if cell.learns and train.is_dir() else None
                if on_start is not None:
                    on_start(cell)
                ref = task.remote(cell.to_dict(), self.sweep_id, files, self.options.attempts)
                refs[ref] = cell
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=self.options.poll_s)
                for ref in ready:
                    cell = refs[ref]
                    try:
                        reply = ray.get(ref, timeout=600)
                    except Exception as exc:  # a task that died more often than retried
                        text = str(exc).strip().splitlines()
                        yield (
                            cell,
                            None,
                            f"{cell.id}: ray task failed ({text[-1] if text else exc})",
                        )
                        continue
                    yield self._land(cell, out, reply)
        finally:
            for ref in refs:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)

    def _land(self, cell: Cell, out: Path, reply: dict[str, Any]) -> Done:
        """Write a task's files into DIR: the training folder (replacing the unfinished
        one it started from, whose files it holds), then the evaluation folders."""
        logs = out / LOGS
        logs.mkdir(parents=True, exist_ok=True)
        for name, data in reply.get("logs", {}).items():
            with open(logs / name, "ab") as fh:
                fh.write(data)
        if "error" in reply:
            return cell, None, str(reply["error"])
        if reply.get("train") is not None:
            write_folder(train_dir(out, cell), reply["train"])
        for rule, files in reply["eval"].items():
            write_folder(eval_dir(out, cell, rule), files)
        result = CellResult(**reply["result"])
        return cell, result, None
