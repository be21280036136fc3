"""What every verb shares: one-line errors with exit code 2, and the rich console."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any, NoReturn, TypeVar

import typer
from rich.console import Console

console = Console()
err_console = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])


class UserError(Exception):
    """Bad input from the user: reported as one line, exit code 2, no traceback."""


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


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn bad-input exceptions raised inside the block into a one-line error, exit 2."""
    try:
        yield
    except user_error_types() as exc:
        fail(str(exc))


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
