"""What every verb shares: one-line errors with exit code 2, and the rich console."""

from __future__ import annotations

import contextlib
import errno
import functools
from collections.abc import Callable, Iterator
from typing import Any, NoReturn, TypeVar

import typer
from rich.console import Console

from pepcrl_tools.errors import UserError

console = Console()
err_console = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])


def fail(message: str) -> NoReturn:
    """Print ``error: message`` on stderr and exit with code 2."""
    first = str(message).strip().splitlines()[0] if str(message).strip() else "failed"
    err_console.print(f"[bold red]error:[/] {first}", highlight=False, soft_wrap=True, markup=True)
    raise typer.Exit(code=2)


def user_error_types() -> tuple[type[BaseException], ...]:
    """Exception types that mean bad input rather than a bug in this program."""
    from pepcrl_tools.sim.config import ConfigError
    from pepcrl_tools.sim.network import NetworkError

    types: list[type[BaseException]] = [UserError, ConfigError, NetworkError]
    with contextlib.suppress(ImportError):
        from recorders.errors import LogError

        types.append(LogError)
    with contextlib.suppress(ImportError):
        from pepcrl_tools.agents.checkpoint import CheckpointError

        types.append(CheckpointError)
    return tuple(types)


_ENVIRONMENT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES})
"""OS errors that say the machine refuses (a full disk, no permission), not a bug."""


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn bad-input exceptions raised inside the block into a one-line error, exit 2;
    likewise a full disk or a refused write anywhere (a checkpoint, a plot, a cache)."""
    try:
        yield
    except user_error_types() as exc:
        fail(str(exc))
    except OSError as exc:
        if exc.errno not in _ENVIRONMENT_ERRNOS:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        fail(f"{where}{exc.strerror or exc}; files finished before it are kept")


def cli_errors(func: F) -> F:
    """Decorator form of :func:`user_errors` for typer commands. It also installs the one
    interrupt path (:func:`pepcrl_tools.runner.interrupt_handlers`): Ctrl-C and SIGTERM
    end the command with one line, exit code 128 + the signal (130 for Ctrl-C), after
    the command's ``with`` blocks have closed their files and stopped their workers."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from pepcrl_tools.runner import Interrupted, interrupt_handlers

        try:
            with interrupt_handlers(), user_errors():
                return func(*args, **kwargs)
        except Interrupted as exc:
            err_console.print(f"interrupted ({exc})", highlight=False, soft_wrap=True)
            raise typer.Exit(code=128 + exc.signum) from None

    return wrapper  # type: ignore[return-value]


class LineProgress:
    """Progress for a console that is not a terminal (a log file, CI, a pipe): a plain
    line at the first step, then at most every ``every_s`` seconds, and at the end, each
    with the count, the task's status, the time so far and an ETA. It takes the calls of
    :class:`rich.progress.Progress` that the commands make."""

    def __init__(self, out: Console | None = None, *, every_s: float | None = None) -> None:
        import os

        self.out = out or console
        if every_s is None:  # PEPCRL_PROGRESS_EVERY=SECONDS sets the pace (default 10)
            try:
                every_s = float(os.environ.get("PEPCRL_PROGRESS_EVERY", "10"))
            except ValueError:
                every_s = 10.0
        self.every_s = every_s
        self._tasks: dict[int, dict[str, Any]] = {}

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        for task_id, t in self._tasks.items():
            if t["printed"] != t["completed"]:
                self._print(task_id)

    def add_task(
        self, description: str, total: float | None = None, completed: float = 0, **fields: Any
    ) -> int:
        import time

        task_id = len(self._tasks)
        self._tasks[task_id] = {
            "description": description, "total": total, "completed": completed,
            "start": completed, "t0": time.monotonic(), "last": None, "printed": None,
            "fields": dict(fields),
        }  # fmt: skip
        return task_id

    def update(
        self,
        task_id: int,
        *,
        advance: float = 0,
        completed: float | None = None,
        total: float | None = None,
        **fields: Any,
    ) -> None:
        import time

        t = self._tasks[task_id]
        if completed is not None:
            t["completed"] = completed
        t["completed"] += advance
        if total is not None:
            t["total"] = total
        t["fields"].update(fields)
        now = time.monotonic()
        done = t["total"] is not None and t["completed"] >= t["total"]
        if t["last"] is None or done or now - t["last"] >= self.every_s:
            if t["completed"] != t["printed"]:
                self._print(task_id)

    def _print(self, task_id: int) -> None:
        import time

        t = self._tasks[task_id]
        now = time.monotonic()
        t["last"], t["printed"] = now, t["completed"]
        elapsed = now - t["t0"]
        made = t["completed"] - t["start"]
        total = t["total"]
        done = t["completed"]
        shown = f"{done:g}" if float(done).is_integer() else f"{done:.1f}"
        count = shown + (f"/{total:g}" if total is not None else "")
        eta = ""
        left = t["fields"].get("eta_s")  # a caller's own estimate of the time left
        if left is None and total is not None and made > 0 and t["completed"] < total:
            left = elapsed / made * (total - t["completed"])
        if left is not None and t["completed"] != total:
            eta = f", ETA {_clock(left)}"
        status = str(t["fields"].get("status") or "")
        self.out.print(
            f"{t['description']}: {count}{' ' + status if status else ''}, "
            f"{_clock(elapsed)} elapsed{eta}",
            highlight=False,
            soft_wrap=True,
        )


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
