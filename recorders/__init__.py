"""The MCAP log format of pepcrl-tools: schemas, writer and the one reader.

Write::

    with RunWriter(run_dir, manifest=manifest, net_xml=net_path_or_bytes) as w:
        ep = w.begin_episode(meta)          # dict or EpisodeMeta
        ep.write_step(frame, q_values=..., attention=..., feature=...)
        ep.end(summary)                     # durable on disk from here
        w.write_update(agent=..., pn_scores=..., ...)   # /learner/update
        w.write_pn_update(delta_r=..., pn_loss=...)     # /learner/pn
        w.write_checkpoint(epoch=..., agent=..., sha256=..., path=...)

``LogWriter(stream)`` is the same for one file on a stream you own (tests use
``BytesIO``). Read::

    run = open_run(path)                    # run folder or one .mcap file
    run.episodes, run.problems, run.manifest, run.network_xml()
    data = run.load_episode(run.episodes[0])            # numpy arrays over frames
    run.updates(), run.pn_updates(), run.checkpoints()
    episodes_frame(paths), steps_frame(paths)            # Polars LazyFrames

Modules: :mod:`recorders.schema` (the messages: the only module that knows them),
:mod:`recorders.writer` (format, time base, crash safety, rotation) on
:mod:`recorders.mcap_writer`, and the reader: :mod:`recorders.reader` (its one import
path, and damage and truncation handling) over :mod:`recorders.mcap_walk`,
:mod:`recorders.records`, :mod:`recorders.scan`, :mod:`recorders.decode`,
:mod:`recorders.run` and :mod:`recorders.tables`; :mod:`recorders.encodings` (the
encoding benchmark's candidates).

May import: ``pepcrl_tools.sim``'s types and configs (no libsumo), mcap, protobuf,
zstandard, numpy and Polars; never torch, ``pepcrl_tools.agents``, the runner, the CLI,
``analysis`` or ``maps``.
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
