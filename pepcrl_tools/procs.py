"""Worker-process hygiene shared by every pool of the toolkit (episode recording and
training rollouts): a worker ignores Ctrl-C, which the terminal sends to the whole
process group and which is the parent's to handle, stops on SIGTERM, and exits as soon
as its parent does, even after a SIGKILL. And the sections that keep an interrupt out of
the log writer's bookkeeping (:func:`defer_interrupt`, :func:`section`,
:func:`hold_sigint`). Imports nothing of ours."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

MAIN_THREAD = threading.main_thread().ident
"""Signal handlers run in the main thread only, so only its sections count."""


class _Sections:
    """How deep the main thread is in the log writer's calls, and the exception a signal
    handler left for the outermost one to raise as it returns."""

    __slots__ = ("depth", "pending")

    def __init__(self) -> None:
        self.depth = 0
        self.pending: BaseException | None = None


SECTIONS = _Sections()
"""A handler that raises (``pepcrl_tools.runner.interrupt_handlers``) does so between any
two bytecodes of the main thread. Inside the log writer that can fall between a record
and its index entry, or between the compiled step codec's return and the count of the
records it holds; the abort that follows would then finish the file with a chunk and
its index that disagree. So the writer's calls from the main thread are sections
(:func:`section`, ``EpisodeWriter.write_step`` among them), and a handler asks
:func:`defer_interrupt` before it raises."""


def defer_interrupt(exc: BaseException) -> bool:
    """For a signal handler about to raise ``exc``: True where the main thread is inside
    a writer section, which then raises ``exc`` as it returns, the writer whole (the
    first exception deferred is kept, later ones dropped); False: raise it now."""
    s = SECTIONS
    if s.depth and threading.get_ident() == MAIN_THREAD:
        if s.pending is None:
            s.pending = exc
        return True
    return False


def raise_deferred() -> None:
    """Raise the exception a handler deferred, if any (the outermost section's end)."""
    s = SECTIONS
    exc, s.pending = s.pending, None
    if exc is not None:
        raise exc


def _deferring_sigint(signum: int, frame: object) -> None:
    """Python's default SIGINT handler, but asking :func:`defer_interrupt` first."""
    exc = KeyboardInterrupt()
    if defer_interrupt(exc):
        return
    raise exc


class _Holds:
    count = 0


def hold_sigint() -> bool:
    """Taken by a log writer as it opens: where the main thread's SIGINT handler is
    Python's default (a script or notebook that records without the CLI), it is swapped
    for one that defers to the writer's sections as the CLI's does, until the last
    writer that took a hold releases it (:func:`release_sigint`). Another handler, or a
    call from another thread, is left alone. Returns whether a hold was taken."""
    if threading.get_ident() != MAIN_THREAD:
        return False
    if _Holds.count == 0:
        if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            return False
        signal.signal(signal.SIGINT, _deferring_sigint)
    elif signal.getsignal(signal.SIGINT) is not _deferring_sigint:
        return False  # (someone set their own handler since: theirs stays)
    _Holds.count += 1
    return True


def release_sigint() -> None:
    """Give back a hold :func:`hold_sigint` took; the last one puts Python's default
    handler back, unless someone set another handler meanwhile."""
    _Holds.count = max(0, _Holds.count - 1)
    if _Holds.count == 0 and threading.get_ident() == MAIN_THREAD:
        if signal.getsignal(signal.SIGINT) is _deferring_sigint:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def section(func: F) -> F:
    """Decorator: ``func``, called from the main thread, runs as a writer section (an
    interrupt that arrives meanwhile is raised when it returns). Elsewhere, as is."""

    @functools.wraps(func)
    def run(*args: Any, **kwargs: Any) -> Any:
        if threading.get_ident() != MAIN_THREAD:
            return func(*args, **kwargs)
        s = SECTIONS
        s.depth += 1
        try:
            return func(*args, **kwargs)
        finally:
            s.depth -= 1
            if s.pending is not None and not s.depth:
                raise_deferred()

    return run  # type: ignore[return-value]


def die_with_parent(parent_pid: int) -> None:
    """Make this process exit as soon as ``parent_pid`` does: Linux's PR_SET_PDEATHSIG
    where available, and a thread watching the parent pid everywhere (it also covers a
    parent that died before the prctl call)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def quiet_worker(parent_pid: int) -> None:
    """Call first in a worker process: SIGINT ignored, SIGTERM ends it, and it dies
    with its parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent_pid)


@contextlib.contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """Start worker processes inside this block: they are born ignoring SIGINT, so a
    Ctrl-C that reaches the process group while they import (seconds, before
    :func:`quiet_worker` runs) raises nothing in them.

    A spawned child inherits the parent's signal *dispositions* (SIG_IGN survives exec)
    but not its signal mask, so the block sets SIGINT to SIG_IGN. It also blocks SIGINT
    in this thread first: Linux never discards a blocked signal as ignored, so a Ctrl-C
    that arrives meanwhile stays pending and reaches the parent's own handler when the
    block ends. The mask is this thread's: in a parent with other threads, a Ctrl-C the
    kernel hands to one of them during the block (the few milliseconds it takes to start
    the processes) is ignored. Off the main thread (where no handler can be set) only the
    mask applies.
    """
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    main = threading.current_thread() is threading.main_thread()
    old_handler = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, old_handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
