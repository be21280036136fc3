"""The MCAP log format of pepcrl-tools: schemas, writer and the one reader.

Write with :class:`RunWriter` (a run folder) or :class:`LogWriter` (one stream); read
with :func:`open_run`, :func:`episodes_frame` and :func:`steps_frame`. Only this package
knows the schema (:mod:`recorders.schema`). It imports ``pepcrl_tools.sim`` types and
never torch.
"""

from recorders.errors import LogError
from recorders.reader import (
    CheckpointRecord,
    EpisodeData,
    EpisodeRef,
    PNUpdateRecord,
    Run,
    UpdateRecord,
    episodes_frame,
    open_run,
    scan_file,
    steps_frame,
)
from recorders.schema import SCHEMA_VERSION, TOPICS
from recorders.writer import (
    EpisodeMeta,
    EpisodeWriter,
    LogWriter,
    RunWriter,
    coerce_meta,
    map_sha256,
)

__all__ = [
    "SCHEMA_VERSION",
    "TOPICS",
    "CheckpointRecord",
    "EpisodeData",
    "EpisodeMeta",
    "EpisodeRef",
    "EpisodeWriter",
    "LogError",
    "LogWriter",
    "PNUpdateRecord",
    "Run",
    "RunWriter",
    "UpdateRecord",
    "coerce_meta",
    "episodes_frame",
    "map_sha256",
    "open_run",
    "scan_file",
    "steps_frame",
]
