"""Write pursuit runs to MCAP: a low-level :class:`LogWriter` on a stream you hand it, and
a :class:`RunWriter` that owns a run folder and rotates files.

The writer's parts live beside it and are all still imported from here:
:mod:`recorders.meta` (``EpisodeMeta``), :mod:`recorders.episode_writer`
(``EpisodeWriter``: batching and encoding frames) and :mod:`recorders.run_writer`
(``RunWriter``, the run folder's lock and rotation).

File layout
-----------
Every file stands alone: MCAP header, a ``pepcrl.log`` metadata record (schema version,
run id, part number), the map's ``net.xml`` as an attachment, then zstd chunks holding the
channels of :data:`recorders.schema.TOPICS`. Each channel's schema is the full protobuf
``FileDescriptorSet``. Files are written by :class:`recorders.mcap_writer.McapWriter`,
which gives the bytes of the reference ``mcap`` writer with less Python per message.

Time
----
``log_time`` and ``publish_time`` are a deterministic *run step clock*, not wall time:
one second (1e9 ns) per decision step, counted from the start of the run over all
episodes. An episode whose first frame is at clock ``c`` writes its meta and step 0 at
``c``, step ``s`` at ``c + s``, its summary at ``c + T``; the next episode starts at
``c + T + 1``. Learner records carry the clock at the moment they are written. The same
inputs therefore give byte-identical files; wall-clock figures appear only in episode
summaries (``wall_time_s``, which ``wall_times=False`` zeroes) and in the manifest.

Crash safety
------------
:meth:`LogWriter.begin_episode` closes the chunk holding the episode's meta (so a
killed process leaves enough on disk to name the partial episode), and
:meth:`EpisodeWriter.end` closes the current chunk and writes it to the file before it
returns, so a process killed at any later moment leaves a file whose prefix holds every
finished episode; the reader recovers them from a file without footer and names the
partial one. The ``fsync`` that makes an ended episode survive a power cut as well
starts at its end and runs on the writer's thread (below); :meth:`LogWriter.flush`,
close and the next episode's end wait for it. Learner records written outside an
episode become durable at the next episode end, checkpoint, :meth:`RunWriter.flush` or
close. An exception or KeyboardInterrupt inside ``with RunWriter(...)`` writes an
``/episode/aborted`` marker for the episode in progress and finishes the file with its
index and footer. The writer's calls from the main thread are sections
(:func:`pepcrl_tools.procs.section`): a signal handler that asks
:func:`pepcrl_tools.procs.defer_interrupt` before it raises, as the CLI's does, has its
exception raised as the writer's call returns, never between a record and its index
entry (which would leave the aborted file's last chunk and its index disagreeing).
Where the main thread's SIGINT handler is Python's default (a script or notebook that
records without the CLI), an open writer swaps it for one that asks the same, and the
last writer to close puts the default back (:func:`pepcrl_tools.procs.hold_sigint`); a
handler of the program's own is left alone.

Encoding and the writer's thread
--------------------------------
Where the compiled step codec can be had (:mod:`recorders.stepcodec`, on by default,
``PEPCRL_FASTPATH=off`` turns it off), :meth:`EpisodeWriter.write_step` turns each frame
into MCAP message records at once (its ``Step``, ``Background`` and policy messages), and
the frame is the writer's no longer. Otherwise an episode holds up to ``batch_frames``
frames (default 256) and encodes them together, at the latest at
:meth:`EpisodeWriter.end`: their ``Step`` messages built by numpy for the whole batch
(:mod:`recorders.step_batch`), with the bytes protobuf gives. Frames are owned by the
writer from ``write_step`` on (the world never mutates a frame it returned; don't
either); policy outputs are copied. Neither the codec nor the batch size changes a byte
of the log. A chunk that fills inside an episode is compressed (zstd), checksummed and
written on the MCAP writer's one worker thread while the episode goes on, in chunk
order; whatever writes the file itself waits for it first, so the bytes are those of
one thread (``background=False`` writes every chunk on the calling thread). An error
writing a chunk there is raised on the calling thread by the episode's end at the
latest, and nothing after it is written.

Rotation rule
-------------
A run folder holds ``manifest.json`` and ``part-00000.mcap``, ``part-00001.mcap``, ...
Files rotate only between records, never inside an episode: before an episode begins or
a learner record is written while no episode is open, a new file is started when the
current one (holding at least one finished episode or learner record) already has
``rotate_bytes`` on disk (default 64 MiB), or, with ``rotate_on_epoch=True``, when the
new record's epoch (>= 0) is not among the epochs already in the file. So a long run
makes files of about ``rotate_bytes`` each (one per training epoch with
``rotate_on_epoch``), an episode is never split, and each learner record lands in the
file open when it is written.
"""

from __future__ import annotations

import hashlib
import logging
import struct
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from pepcrl_tools.procs import hold_sigint, release_sigint, section
from pepcrl_tools.sim.types import Capture
from recorders import stepcodec
from recorders.episode_writer import EpisodeWriter
from recorders.errors import LogError
from recorders.mcap_writer import McapWriter, fsync
from recorders.meta import EpisodeKind, EpisodeMeta, _json, _net_bytes, coerce_meta
from recorders.schema import (
    MESSAGES,
    METADATA_NAME,
    NET_ATTACHMENT,
    NET_MEDIA_TYPE,
    SCHEMA_DATA,
    SCHEMA_VERSION,
    TOPICS,
    full_name,
    packed_floats,
)

log = logging.getLogger(__name__)

_NS = 1_000_000_000
DEFAULT_ROTATE_BYTES = 64 * 1024 * 1024
DEFAULT_CHUNK_BYTES = 1024 * 1024
DEFAULT_BATCH_FRAMES = 256
"""Frames an episode holds before encoding them together (see "Batching")."""
PROFILE = "pepcrl"
LIBRARY = "pepcrl-tools recorders"


class LogWriter:
    """One MCAP log file on a stream it is handed (a file object or ``BytesIO``).

    It does not close the stream. ``clock`` is the run step clock to start from, so a
    :class:`RunWriter` keeps log times increasing across rotated files.
    """

    def __init__(
        self,
        stream: IO[bytes],
        *,
        net_xml: bytes | str | Path | None = None,
        run_id: str = "",
        part: int = 0,
        clock: int = 0,
        chunk_size: int = DEFAULT_CHUNK_BYTES,
        fsync: bool = False,
        wall_times: bool = True,
        batch_frames: int = DEFAULT_BATCH_FRAMES,
        background: bool = True,
    ) -> None:
        self._stream = stream
        self.batch_frames = max(1, int(batch_frames))
        self._fsync = fsync
        self.wall_times = wall_times
        self.clock = clock
        self._now = clock
        """Clock of the latest frame (learner records written mid-episode carry it)."""
        self.run_id = run_id
        self.episodes_ended = 0
        self.epochs: set[int] = set()
        """Epochs of the episodes and learner records in this file (-1 for none)."""
        self.learner_records = 0
        self.next_update = 0
        """The number ``write_update`` gives an update passed without one."""
        self.next_pn_update = 0
        self._episode: EpisodeWriter | None = None
        self._closed = False
        self._sigint_held = hold_sigint()
        """Whether this writer took Python's default SIGINT handler over (procs)."""
        self._seq: dict[int, int] = {}
        self._mcap = McapWriter(stream, chunk_size=chunk_size, background=background)
        self._codec = stepcodec.library()
        """The compiled step codec, or None (:mod:`recorders.stepcodec`)."""
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        self._mcap.add_metadata(
            METADATA_NAME,
            {"schema_version": SCHEMA_VERSION, "run_id": run_id, "part": str(part)},
        )
        net = _net_bytes(net_xml)
        if net is not None:
            self._mcap.add_attachment(
                create_time=0, log_time=0, name=NET_ATTACHMENT, media_type=NET_MEDIA_TYPE, data=net
            )
        self._channels: dict[str, int] = {}
        for topic, message in TOPICS.items():
            schema_id = self._mcap.register_schema(full_name(message), "protobuf", SCHEMA_DATA)
            self._channels[topic] = self._mcap.register_channel(topic, "protobuf", schema_id)

    # -- low level ---------------------------------------------------------------------
    def _write(self, topic: str, msg: Any, clock: int) -> None:
        self._write_bytes(topic, msg.SerializeToString(), clock)

    def _write_bytes(self, topic: str, data: bytes, clock: int) -> None:
        if self._closed:
            raise LogError("log writer is closed")
        channel = self._channels[topic]
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        t = clock * _NS
        self._mcap.add_message(channel, log_time=t, data=data, publish_time=t, sequence=seq)

    @section
    def flush(self) -> None:
        """Close the current chunk and push everything to the stream, and to disk if
        fsync (waiting for an fsync an episode's end left running)."""
        self._mcap.flush()
        fd = self._fileno()
        if fd is not None:
            self._mcap.wait_synced()
            fsync(fd)

    def _flush_episode(self) -> None:
        """An episode's end: its chunk closed and written to the stream (a killed process
        keeps it), then, if fsync, the fsync that makes it survive a power cut, on the
        writer's thread (:meth:`flush`, :meth:`close` and the next episode's end wait
        for it)."""
        self._mcap.flush()
        fd = self._fileno()
        if fd is not None:
            self._mcap.wait_synced()  # (at most one fsync in flight)
            self._mcap.sync_later(fd)

    def _fileno(self) -> int | None:
        """The stream's file descriptor where fsync is on and it has one."""
        if not self._fsync:
            return None
        try:
            return self._stream.fileno()
        except (AttributeError, OSError, ValueError):
            return None

    def tell(self) -> int:
        """Bytes written to the stream so far (after the last closed chunk)."""
        self._mcap.wait()
        return self._stream.tell()

    @property
    def episode_open(self) -> bool:
        return self._episode is not None

    # -- episodes ----------------------------------------------------------------------
    @section
    def begin_episode(self, meta: EpisodeMeta | Mapping[str, Any] | Any) -> EpisodeWriter:
        """Start an episode; write its frames with the returned handle."""
        if self._episode is not None:
            raise LogError(
                f"episode {self._episode.meta.episode_id} is still open; end or abort it first"
            )
        m = coerce_meta(meta)
        msg = MESSAGES["EpisodeMeta"](
            schema_version=SCHEMA_VERSION,
            run_id=m.run_id,
            episode_id=int(m.episode_id),
            seed=int(m.seed),
            map_name=m.map_name,
            map_sha256=m.map_sha256,
            scenario=m.scenario,
            n_pursuers=int(m.n_pursuers),
            n_evaders=int(m.n_evaders),
            algo=m.algo,
            kind=m.kind,
            epoch=int(m.epoch),
            detail=m.detail,
            sim_config_json=_json(dict(m.sim_config)),
            extra_json=_json(dict(m.extra)),
        )
        self._write("/episode/meta", msg, self.clock)
        # Close the chunk now (no fsync): a process killed mid-episode still leaves the
        # meta on disk, so the reader can name the partial episode it drops.
        self._mcap.flush()
        self._episode = EpisodeWriter(self, m, self.clock)
        return self._episode

    def _episode_done(self, ep: EpisodeWriter, last_clock: int) -> None:
        self._episode = None
        self.clock = self._now = last_clock + 1
        self.episodes_ended += 1
        self.epochs.add(ep.meta.epoch)

    # -- learner -----------------------------------------------------------------------
    @property
    def has_records(self) -> bool:
        """Any finished episode or learner record in this file."""
        return self.episodes_ended > 0 or self.learner_records > 0

    def _learner(self, topic: str, msg: Any, epoch: int) -> None:
        self._learner_bytes(topic, msg.SerializeToString(), epoch)

    def _learner_bytes(self, topic: str, data: bytes, epoch: int) -> None:
        if self._episode is not None:  # keep the file in log-time order
            self._episode._drain()
            self._write_bytes(topic, data, self._now)
        else:
            self._write_bytes(topic, data, self.clock)
        self.learner_records += 1
        if epoch >= 0:
            self.epochs.add(epoch)

    @section
    def write_update(
        self,
        *,
        agent: int,
        pn_scores: np.ndarray,
        sampling_probs: np.ndarray,
        chosen_ids: np.ndarray,
        beta: float,
        is_weights: np.ndarray,
        dqn_loss: float,
        epsilon: float,
        epoch: int = -1,
        update: int | None = None,
        target_loss: float = 0.0,
        actor_loss: float = 0.0,
        entropy: float = 0.0,
        losses: dict[str, float] | None = None,
    ) -> None:
        """One agent's prioritized-replay DQN update (Algorithm 2): the PN's scores over all
        of G (|G|,), the sampling probabilities (|G|,), the chosen experience ids (K,), β,
        the IS weights (K,), the DQN (TD) loss, ε and the W_g target-selection loss; for
        the baselines also the actor loss, the policy entropy and ``losses``, further named
        figures of the update (schema 1.2). The TD or critic loss goes in ``dqn_loss``.
        ``update`` defaults to one more than the
        last update number written."""
        if update is None:
            update = self.next_update
        self.next_update = max(self.next_update, int(update) + 1)
        head = MESSAGES["LearnerUpdate"](
            update=int(update),
            epoch=int(epoch),
            agent=int(agent),
            chosen_ids=np.asarray(chosen_ids, np.int64).ravel().tolist(),
            beta=float(beta),
            dqn_loss=float(dqn_loss),
            epsilon=float(epsilon),
            target_loss=float(target_loss),
            actor_loss=float(actor_loss),
            entropy=float(entropy),
            loss_names=list(losses or {}),
            loss_values=[float(v) for v in (losses or {}).values()],
        ).SerializeToString()
        # the |G|-long arrays go straight from numpy to wire bytes
        data = (
            head
            + packed_floats("LearnerUpdate", "pn_scores", pn_scores)
            + packed_floats("LearnerUpdate", "sampling_probs", sampling_probs)
            + packed_floats("LearnerUpdate", "is_weights", is_weights)
        )
        self._learner_bytes("/learner/update", data, int(epoch))

    @section
    def write_pn_update(
        self,
        *,
        delta_r: np.ndarray,
        pn_loss: float,
        epoch: int = -1,
        update: int | None = None,
    ) -> None:
        """One update of the prioritization network (Algorithm 1): Δr targets (N,) and loss."""
        if update is None:
            update = self.next_pn_update
        self.next_pn_update = max(self.next_pn_update, int(update) + 1)
        msg = MESSAGES["PNUpdate"](
            update=int(update),
            epoch=int(epoch),
            delta_r=np.asarray(delta_r, np.float32).ravel().tolist(),
            pn_loss=float(pn_loss),
        )
        self._learner("/learner/pn", msg, int(epoch))

    @section
    def write_checkpoint(self, *, epoch: int, agent: int, sha256: str, path: str | Path) -> None:
        """A saved checkpoint (agent -1 for the PN or a whole-learner file); made durable now."""
        msg = MESSAGES["Checkpoint"](
            epoch=int(epoch), agent=int(agent), sha256=str(sha256), path=str(path)
        )
        self._learner("/learner/checkpoint", msg, int(epoch))
        if self._episode is None:
            self.flush()

    # -- closing -----------------------------------------------------------------------
    @section
    def close(self, reason: str = "closed") -> None:
        """Abort an open episode (marker on ``/episode/aborted``), then finish the file."""
        if self._closed:
            return
        try:
            if self._episode is not None:
                self._episode.abort(reason)
            self._mcap.finish()
            self._closed = True
            self._stream.flush()
            fd = self._fileno()
            if fd is not None:
                fsync(fd)
        finally:
            if self._sigint_held:
                self._sigint_held = False
                release_sigint()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close("closed" if exc_type is None else f"interrupted: {exc_type.__name__}")


def sealed(data: bytes, cut_at: int) -> bytes:
    """The records of a file cut short at byte ``cut_at`` (the reader's ``cut_at``: every
    record before it is whole), written again as a closed file with its summary section
    and footer: the same header, metadata, attachments, schemas, channels and messages
    in the same order, chunked where the original was. ``--resume`` puts it in place of a
    cut file it keeps (the original goes to ``superseded/``), so the run reads as closed
    and third-party checks (``rerun mcap check``) pass."""
    import io

    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    if data[:8] != b"\x89MCAP0\r\n" or not 8 <= cut_at <= len(data):
        raise LogError("cannot seal: not the start of an MCAP file")
    out = io.BytesIO()
    w = McapWriter(out)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}

    def copy(rec: Any) -> None:
        if isinstance(rec, Header):
            w.start(profile=rec.profile, library=rec.library)
        elif isinstance(rec, Metadata):
            w.add_metadata(rec.name, dict(rec.metadata))
        elif isinstance(rec, Attachment):
            w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
        elif isinstance(rec, Schema) and rec.id not in schemas:
            schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
        elif isinstance(rec, Channel) and rec.id not in channels:
            channels[rec.id] = w.register_channel(
                rec.topic, rec.message_encoding, schemas.get(rec.schema_id, 0),
                dict(rec.metadata),
            )  # fmt: skip
        elif isinstance(rec, Message):
            w.add_message(
                channels[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence
            )

    reader = StreamReader(io.BytesIO(data[:cut_at]), emit_chunks=True)
    try:
        for rec in reader.records:
            if isinstance(rec, Chunk):
                for inner in breakup_chunk(rec):
                    copy(inner)
                w.flush()
            else:
                copy(rec)
    except (McapError, EOFError, struct.error):
        pass  # the end of the whole records
    w.finish()
    return out.getvalue()


def map_sha256(net_xml: bytes) -> str:
    return hashlib.sha256(net_xml).hexdigest()


# the run folder's names, from the module they live in (imported last: it imports
# LogWriter from here)
from recorders.run_writer import (  # noqa: E402
    LOCK_NAME,
    RunWriter,
    _GuardedFile,  # noqa: F401 (the file guard tests patch it here)
    lock_run,
    unlock_run,
)

__all__ = [
    "LOCK_NAME",
    "Capture",
    "EpisodeKind",
    "EpisodeMeta",
    "EpisodeWriter",
    "LogWriter",
    "RunWriter",
    "coerce_meta",
    "lock_run",
    "map_sha256",
    "sealed",
    "unlock_run",
]
