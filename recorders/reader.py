"""Read pursuit logs back: the one loader that knows the schema.

``open_run(path)`` takes a run folder (``manifest.json`` + ``*.mcap``) or one ``.mcap``
file. It lists the *complete* episodes (meta and summary both on disk) and says in
``problems`` what it dropped: partial episodes (named), files cut short, corrupt files.

The file walker (:mod:`recorders.mcap_walk`) reads MCAP records itself rather than
through ``mcap.reader``, so it can tell a file that merely ends early (a crash: every
record before the cut is kept) from one that is damaged, and recover from damage one
chunk at a time. A chunk that fails its CRC or decompression, or a record that does not
parse, is skipped up to the next chunk found after it: only the episodes with a message
in the skipped range are dropped, and ``FileInfo.damaged`` and ``problems`` name them
with the byte range. Damage that costs no message is reported too: a message index
that does not match its chunk, an attachment (the map) or a summary section that fails
its CRC. Opened alone, a file that is not MCAP, not ours, or from a newer schema major
raises a one-line :class:`LogError` naming it; in a run folder the file goes into
``problems`` and the other files' episodes are kept.

This module is the reader's one import path; the code lives, by concern, in
:mod:`recorders.mcap_walk` (the MCAP record walker and damage), :mod:`recorders.records`
(the dataclasses handed out), :mod:`recorders.scan` (one file's episodes and problems),
:mod:`recorders.decode` (step messages to arrays), :mod:`recorders.run` (``open_run``,
``Run``, the manifest) and :mod:`recorders.tables` (the Polars frames).
"""

from __future__ import annotations

from recorders.decode import _build, _EpisodeCollector, _Parts
from recorders.mcap_walk import MAGIC, Damage, Visitor, _footer, _walk
from recorders.records import (
    ChannelStats,
    CheckpointRecord,
    EpisodeData,
    EpisodeRef,
    FileInfo,
    PNUpdateRecord,
    UpdateRecord,
)
from recorders.run import Run, open_run, read_manifest
from recorders.scan import scan_file
from recorders.tables import EPISODE_SCHEMA, STEP_SCHEMA, episodes_frame, steps_frame

__all__ = [
    "EPISODE_SCHEMA",
    "MAGIC",
    "STEP_SCHEMA",
    "ChannelStats",
    "CheckpointRecord",
    "Damage",
    "EpisodeData",
    "EpisodeRef",
    "FileInfo",
    "PNUpdateRecord",
    "Run",
    "UpdateRecord",
    "Visitor",
    "_EpisodeCollector",
    "_Parts",
    "_build",
    "_footer",
    "_walk",
    "episodes_frame",
    "open_run",
    "read_manifest",
    "scan_file",
    "steps_frame",
]
