"""Frames as MCAP message records, compiled (issue 17, line 2).

Each recorded frame becomes a ``Step`` message, at detail ``full`` a ``Background``
message, and with a learner's outputs a ``PolicyOutput`` message (encoded by protobuf
beforehand), each an MCAP Message record in the chunk in progress. In Python that is
numpy's batch encoding (:mod:`recorders.step_batch`), one encoded background and one
``McapWriter.add_message`` per message: about 20 us a frame at detail ``agents`` and 30 at
``full``. ``_stepcodec.cpp`` does it in one call per frame, at ``write_step``: it reads
the frame's arrays through numpy's C API, writes the messages with the bytes protobuf
gives (the rules of :mod:`recorders.step_batch`), frames each as an MCAP Message record
with its channel, sequence number and log time, appends them to the episode's records,
and stops after the message that fills the chunk, as the MCAP writer closes a chunk
after it. The records and their index rows go to
:meth:`recorders.mcap_writer.McapWriter.add_records`, which keeps the books
``add_message`` keeps, when the chunk fills or at the episode writer's next drain. The
file's bytes are the same either way (``tests/test_stepcodec.py`` compares whole logs,
and ``benchmarks/same_bytes.sh`` whole runs).

It is built like the world's compiled reads, into the same cache, and obeys the same
switch (:mod:`pepcrl_tools.native`: ``PEPCRL_FASTPATH=auto|on|off``). A frame holding an
array it does not read (a dtype other than float32/float64 for floats or an integer or
bool type for integers, more than two dimensions, not a numpy array) is written by the
Python path, from that message up to the episode writer's next drain.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

from pepcrl_tools import native
from recorders.schema import MESSAGES, _varint, capture_messages

SOURCE = Path(__file__).with_name("_stepcodec.cpp")
ABI = 1
"""What ``abi()`` of a library this module can drive returns."""

_LAYOUT = (
    ("Step", ("episode_id", "step", "sim_time", "pursuers", "evaders", "bv", "captures",
              "teleports", "agent_teleports", "terminated", "truncated")),
    ("Pursuers", ("lane", "pos", "x", "y", "speed", "angle", "action", "reward", "target",
                  "distance")),
    ("Evaders", ("lane", "pos", "x", "y", "speed", "angle", "captured")),
    ("Background", ("episode_id", "step", "x", "y")),
)  # fmt: skip
"""The fields the library writes, in the order of its ``layout()``."""


def schema_layout() -> tuple[tuple[int, ...], ...]:
    """The schema's field numbers of :data:`_LAYOUT` (what ``layout()`` must return)."""
    numbers = []
    for message, fields in _LAYOUT:
        by_name = MESSAGES[message].DESCRIPTOR.fields_by_name
        numbers.append(tuple(by_name[f].number for f in fields))
    return tuple(numbers)


def _open() -> ModuleType:
    import numpy as np

    target = native.build("stepcodec", SOURCE, [Path(np.get_include())], np.__version__)
    lib = native.load("_stepcodec", target, ABI)
    if lib.layout() != schema_layout():
        raise OSError(f"{target} writes other field numbers than the schema's")
    return lib


_HELPER = native.Helper(_open, "the compiled step codec", "encoding frames in Python")
_load = _HELPER.load
library = _HELPER.library
"""The compiled module, or None where it is off or cannot be had (``auto``)."""


def status() -> str:
    """One phrase: how the writer encodes frames (``bench record`` prints it)."""
    return _HELPER.status("compiled", "Python")


_T_CAPTURES = _varint(MESSAGES["Step"].DESCRIPTOR.fields_by_name["captures"].number << 3 | 2)


def capture_tail(frame: Any) -> bytes:
    """The serialized ``captures`` field of a frame's ``Step`` (the library calls this
    for the few frames that have captures)."""
    out = b""
    for msg in capture_messages(frame.captures):
        body = msg.SerializeToString()
        out += _T_CAPTURES + _varint(len(body)) + body
    return out


__all__ = ["ABI", "capture_tail", "library", "schema_layout", "status"]
