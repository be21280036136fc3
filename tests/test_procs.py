"""Worker start-up and Ctrl-C: children are born ignoring SIGINT, the parent keeps it."""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading

import pytest

from pepcrl_tools.procs import children_ignore_sigint


def _report(conn) -> None:  # type: ignore[no-untyped-def]
    conn.send(signal.getsignal(signal.SIGINT) == signal.SIG_IGN)
    conn.close()


def _child_ignores(inside: bool) -> bool:
    ctx = mp.get_context("spawn")
    parent_end, child_end = ctx.Pipe()
    proc = ctx.Process(target=_report, args=(child_end,))
    if inside:
        with children_ignore_sigint():
            proc.start()
    else:
        proc.start()
    child_end.close()
    try:
        return bool(parent_end.recv())
    finally:
        proc.join(30)


def test_a_child_started_inside_ignores_sigint_and_one_outside_does_not():
    # the signal *mask* does not survive a spawn (checked: an empty mask in the child),
    # which is why the block sets SIG_IGN
    assert _child_ignores(inside=True)
    assert not _child_ignores(inside=False)


def test_a_ctrl_c_during_the_block_reaches_the_parent_after_it():
    before = signal.getsignal(signal.SIGINT)
    reached_after = False
    with pytest.raises(KeyboardInterrupt):
        with children_ignore_sigint():
            # aimed at this thread, as the kernel aims a Ctrl-C at a thread that takes it
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)  # held
            reached_after = True
    assert reached_after
    assert signal.getsignal(signal.SIGINT) is before
