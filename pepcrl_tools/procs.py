"""Worker-process hygiene shared by every pool of the toolkit (episode recording and
training rollouts): a worker ignores Ctrl-C, which the terminal sends to the whole
process group and which is the parent's to handle, stops on SIGTERM, and exits as soon
as its parent does, even after a SIGKILL. Imports nothing of ours."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator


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
