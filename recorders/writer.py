"""Write pursuit runs to MCAP: a low-level :class:`LogWriter` on a stream you hand it, and
a :class:`RunWriter` that owns a run folder and rotates files.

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
:meth:`EpisodeWriter.end` closes the current chunk, flushes and ``fsync``s the file, so
a process killed at any later moment leaves a file whose prefix holds every finished
episode; the reader recovers them from a file without footer and names the partial one.
Learner records written outside an episode become durable at the next episode end,
checkpoint, :meth:`RunWriter.flush` or close. An exception or KeyboardInterrupt inside
``with RunWriter(...)`` writes an ``/episode/aborted`` marker for the episode in progress
and finishes the file with its index and footer.

Batching
--------
An episode holds up to ``batch_frames`` frames (default 64) and encodes them together,
at the latest at :meth:`EpisodeWriter.end`: the same work in one warm loop costs about
half of encoding each frame between two SUMO steps. Frames are owned by the writer from
``write_step`` on (the world never mutates a frame it returned; don't either); policy
outputs are copied. ``batch_frames=1`` encodes every frame at once.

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

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import struct
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Literal

import numpy as np

from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.types import Capture, EpisodeSummary, StepFrame
from recorders.errors import LogError
from recorders.mcap_writer import McapWriter
from recorders.schema import (
    MESSAGES,
    METADATA_NAME,
    NET_ATTACHMENT,
    NET_MEDIA_TYPE,
    SCHEMA_DATA,
    SCHEMA_VERSION,
    TOPICS,
    encode_background,
    full_name,
    packed_floats,
)

log = logging.getLogger(__name__)

EpisodeKind = Literal["train", "test", "eval"]
_NS = 1_000_000_000
DEFAULT_ROTATE_BYTES = 64 * 1024 * 1024
DEFAULT_CHUNK_BYTES = 1024 * 1024
DEFAULT_BATCH_FRAMES = 64
"""Frames an episode holds before encoding them together (see "Batching")."""
PROFILE = "pepcrl"
LIBRARY = "pepcrl-tools recorders"


@dataclasses.dataclass(frozen=True, kw_only=True)
class EpisodeMeta:
    """Who and what an episode is; written once at its start on ``/episode/meta``."""

    run_id: str
    """The run this episode belongs to."""
    episode_id: int
    """Index of the episode within its run (unique per run)."""
    seed: int
    """The seed the world was reset with."""
    map_name: str
    """Name of the road network (e.g. 'grid3x3')."""
    map_sha256: str
    """sha256 of the network's net.xml bytes."""
    scenario: str
    """'P{N}-E{M}'."""
    n_pursuers: int
    """N."""
    n_evaders: int
    """M."""
    algo: str
    """The policy that drove the pursuers ('greedy', 'pepcrl', ...)."""
    kind: EpisodeKind
    """'train', 'test' or 'eval'."""
    epoch: int = -1
    """Training epoch, -1 if none."""
    detail: str = "full"
    """SimConfig.detail the frames were produced at."""
    sim_config: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """SimConfig.to_dict() of the world."""
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """Anything else worth keeping (JSON-serializable)."""


def coerce_meta(meta: EpisodeMeta | Mapping[str, Any] | Any) -> EpisodeMeta:
    """Accept an :class:`EpisodeMeta`, a dict or any dataclass with the same fields."""
    if isinstance(meta, EpisodeMeta):
        return meta
    if dataclasses.is_dataclass(meta) and not isinstance(meta, type):
        data = {f.name: getattr(meta, f.name) for f in dataclasses.fields(meta)}
    elif isinstance(meta, Mapping):
        data = dict(meta)
    else:
        raise LogError(f"episode meta: expected a dict or dataclass, got {type(meta).__name__}")
    scenario = data.get("scenario")
    if isinstance(scenario, Scenario):
        data["scenario"] = scenario.name
        data.setdefault("n_pursuers", scenario.n_pursuers)
        data.setdefault("n_evaders", scenario.n_evaders)
    elif isinstance(scenario, str) and ("n_pursuers" not in data or "n_evaders" not in data):
        parsed = Scenario.parse(scenario)
        data.setdefault("n_pursuers", parsed.n_pursuers)
        data.setdefault("n_evaders", parsed.n_evaders)
    cfg = data.get("sim_config")
    if isinstance(cfg, SimConfig):
        data["sim_config"] = cfg.to_dict()
        data.setdefault("detail", cfg.detail)
    elif cfg is None:
        data["sim_config"] = {}
    if data.get("extra") is None:
        data["extra"] = {}
    names = {f.name for f in dataclasses.fields(EpisodeMeta)}
    unknown = set(data) - names
    if unknown:
        extra = dict(data.get("extra") or {})
        extra.update({k: data.pop(k) for k in sorted(unknown)})
        data["extra"] = extra
    try:
        return EpisodeMeta(**data)
    except TypeError as exc:
        raise LogError(f"episode meta: {exc}") from None


def _json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    raise TypeError(f"not JSON-serializable: {type(obj).__name__}")


def _capture_msgs(captures: Any) -> list[Any]:
    cls = MESSAGES["Capture"]
    return [
        cls(step=int(c.step), evader=int(c.evader), capturers=[int(p) for p in c.capturers])
        for c in captures
    ]


def _net_bytes(net_xml: bytes | str | Path | None) -> bytes | None:
    if net_xml is None or isinstance(net_xml, bytes):
        return net_xml
    path = Path(net_xml)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot read the network to attach: {exc.strerror}") from None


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
        self._seq: dict[int, int] = {}
        self._mcap = McapWriter(stream, chunk_size=chunk_size)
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

    def flush(self) -> None:
        """Close the current chunk and push everything to the stream (and disk, if fsync)."""
        self._mcap.flush()
        if self._fsync:
            try:
                os.fsync(self._stream.fileno())
            except (AttributeError, OSError, ValueError):
                pass

    def tell(self) -> int:
        """Bytes written to the stream so far (after the last closed chunk)."""
        return self._stream.tell()

    @property
    def episode_open(self) -> bool:
        return self._episode is not None

    # -- episodes ----------------------------------------------------------------------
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

    def write_checkpoint(self, *, epoch: int, agent: int, sha256: str, path: str | Path) -> None:
        """A saved checkpoint (agent -1 for the PN or a whole-learner file); made durable now."""
        msg = MESSAGES["Checkpoint"](
            epoch=int(epoch), agent=int(agent), sha256=str(sha256), path=str(path)
        )
        self._learner("/learner/checkpoint", msg, int(epoch))
        if self._episode is None:
            self.flush()

    # -- closing -----------------------------------------------------------------------
    def close(self, reason: str = "closed") -> None:
        """Abort an open episode (marker on ``/episode/aborted``), then finish the file."""
        if self._closed:
            return
        if self._episode is not None:
            self._episode.abort(reason)
        self._mcap.finish()
        self._closed = True
        self._stream.flush()
        if self._fsync:
            try:
                os.fsync(self._stream.fileno())
            except (AttributeError, OSError, ValueError):
                pass

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close("closed" if exc_type is None else f"interrupted: {exc_type.__name__}")


class EpisodeWriter:
    """The handle of one open episode; made by ``begin_episode``."""

    def __init__(self, log: LogWriter, meta: EpisodeMeta, clock0: int) -> None:
        self._log = log
        self.meta = meta
        self._clock0 = clock0
        self._last_step = -1
        self.frames = 0
        self._done = False
        self._n = int(meta.n_pursuers)
        self._m = int(meta.n_evaders)
        self._id = int(meta.episode_id)
        self._pending: list[tuple[StepFrame, Any, Any, Any, Any]] = []

    def write_step(
        self,
        frame: StepFrame,
        q_values: np.ndarray | None = None,
        attention: np.ndarray | None = None,
        feature: np.ndarray | None = None,
        action_probs: np.ndarray | None = None,
        values: np.ndarray | None = None,
    ) -> None:
        """Record one frame (step 0 is the reset state) and the policy's optional outputs:
        ``q_values`` (N, 3), ``attention`` W_g (N, M), ``feature`` F (D,), an actor's
        ``action_probs`` (N, 3) and a critic's ``values`` (N,) (schema 1.2)."""
        if self._done:
            raise LogError(f"episode {self._id} has already ended")
        step = int(frame.step)
        if step <= self._last_step:
            raise LogError(f"episode {self._id}: step {step} after step {self._last_step}")
        n, m = self._n, self._m
        if frame.pursuer_lane.shape != (n,) or frame.evader_lane.shape != (m,):
            raise LogError(
                f"episode {self._id}: frame has {frame.pursuer_lane.shape[0]} pursuers and "
                f"{frame.evader_lane.shape[0]} evaders, meta says {n} and {m}"
            )
        q = a = f = None
        if q_values is not None:
            q = np.array(q_values, np.float32)
            if q.ndim != 2 or q.shape[0] != n:
                raise LogError(f"episode {self._id}: q_values shape {q.shape}, want ({n}, A)")
        if attention is not None:
            a = np.array(attention, np.float32)
            if a.shape != (n, m):
                raise LogError(f"episode {self._id}: attention shape {a.shape}, want {(n, m)}")
        if feature is not None:
            f = np.array(feature, np.float32).ravel()
        extra = None
        if action_probs is not None or values is not None:
            pr = None if action_probs is None else np.array(action_probs, np.float32)
            v = None if values is None else np.array(values, np.float32).ravel()
            if pr is not None and (pr.ndim != 2 or pr.shape[0] != n):
                raise LogError(f"episode {self._id}: action_probs shape {pr.shape}, want ({n}, A)")
            if v is not None and v.shape != (n,):
                raise LogError(f"episode {self._id}: values shape {v.shape}, want ({n},)")
            extra = (pr, v)
        self._pending.append((frame, q, a, f, extra))
        self._last_step = step
        self.frames += 1
        self._log._now = self._clock0 + step
        if len(self._pending) >= self._log.batch_frames:
            self._drain()

    def _drain(self) -> None:
        """Encode the frames held since the last drain (in one warm loop)."""
        pending, self._pending = self._pending, []
        for frame, q, a, f, extra in pending:
            self._encode(frame, q, a, f, extra)

    def _encode(
        self,
        frame: StepFrame,
        q: np.ndarray | None,
        a: np.ndarray | None,
        f: np.ndarray | None,
        extra: tuple[np.ndarray | None, np.ndarray | None] | None = None,
    ) -> None:
        step = int(frame.step)
        # dicts for the submessages and one tolist per array: protobuf builds the nested
        # messages in C (about half the time of building Pursuers/Evaders objects first)
        pxy = np.asarray(frame.pursuer_xy, np.float32).reshape(-1, 2).T.tolist()
        exy = np.asarray(frame.evader_xy, np.float32).reshape(-1, 2).T.tolist()
        fields: dict[str, Any] = {
            "episode_id": self._id,
            "step": step,
            "sim_time": float(frame.sim_time),
            "pursuers": {
                "lane": frame.pursuer_lane.tolist(),
                "pos": frame.pursuer_pos.tolist(),
                "x": pxy[0],
                "y": pxy[1],
                "speed": frame.pursuer_speed.tolist(),
                "angle": frame.pursuer_angle.tolist(),
                "action": frame.pursuer_action.tolist(),
                "reward": frame.pursuer_reward.tolist(),
                "target": frame.pursuer_target.tolist(),
                "distance": frame.pursuer_distance.tolist(),
            },
            "evaders": {
                "lane": frame.evader_lane.tolist(),
                "pos": frame.evader_pos.tolist(),
                "x": exy[0],
                "y": exy[1],
                "speed": frame.evader_speed.tolist(),
                "angle": frame.evader_angle.tolist(),
                "captured": frame.evader_captured.tolist(),
            },
            "bv": frame.bv.tolist(),
            "teleports": int(frame.teleports),
            "agent_teleports": int(frame.agent_teleports),
            "terminated": bool(frame.terminated),
            "truncated": bool(frame.truncated),
        }
        if frame.captures:
            fields["captures"] = _capture_msgs(frame.captures)
        msg = MESSAGES["Step"](**fields)
        clock = self._clock0 + step
        log = self._log
        log._write("/episode/step", msg, clock)
        if frame.background_xy is not None:
            bg = encode_background(self._id, step, frame.background_xy)
            log._write_bytes("/episode/background", bg, clock)
        if q is not None or a is not None or f is not None or extra is not None:
            pol = MESSAGES["PolicyOutput"](episode_id=self._id, step=step)
            if extra is not None:
                pr, v = extra
                if pr is not None:
                    pol.action_probs.extend(pr.ravel().tolist())
                    pol.action_probs_columns = pr.shape[1]
                if v is not None:
                    pol.values.extend(v.tolist())
            if q is not None:
                pol.q_values.extend(q.ravel().tolist())
                pol.q_columns = q.shape[1]
            if a is not None:
                pol.attention.extend(a.ravel().tolist())
                pol.attention_columns = a.shape[1]
            if f is not None:
                pol.feature.extend(f.tolist())
            log._write("/episode/policy", pol, clock)

    def end(self, summary: EpisodeSummary) -> None:
        """Write the summary; the episode is durable on disk when this returns."""
        if self._done:
            raise LogError(f"episode {self._id} has already ended")
        self._drain()
        last = self._clock0 + max(self._last_step, 0)
        msg = MESSAGES["EpisodeSummary"](
            episode_id=self._id,
            steps=int(summary.steps),
            success=bool(summary.success),
            captures=_capture_msgs(summary.captures),
            reward_per_agent=np.asarray(summary.reward_per_agent, np.float32).ravel().tolist(),
            teleports=int(summary.teleports),
            agent_teleports=int(summary.agent_teleports),
            wall_time_s=float(summary.wall_time_s) if self._log.wall_times else 0.0,
            pursuer_still_steps=np.asarray(summary.pursuer_still_steps, np.int64).tolist(),
            evader_still_steps=np.asarray(summary.evader_still_steps, np.int64).tolist(),
            collisions=int(summary.collisions),
            agent_collisions=int(summary.agent_collisions),
            background_unjams=int(summary.background_unjams),
            sumo_warnings=int(summary.sumo_warnings),
        )
        self._log._write("/episode/summary", msg, last)
        self._done = True
        self._log._episode_done(self, last)
        self._log.flush()

    def abort(self, reason: str = "aborted") -> None:
        """Mark the episode as partial (it is then skipped by readers and named as dropped)."""
        if self._done:
            return
        self._drain()
        last = self._clock0 + max(self._last_step, 0)
        msg = MESSAGES["EpisodeAborted"](
            episode_id=self._id, frames_written=self.frames, reason=reason
        )
        self._log._write("/episode/aborted", msg, last)
        self._done = True
        self._log._episode_done(self, last)
        self._log.flush()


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


LOCK_NAME = ".lock"
_HELD: dict[Path, list[Any]] = {}
"""Run folders this process holds the lock of: resolved path -> [fd, holders]."""


def lock_run(run_dir: str | Path) -> None:
    """Take the run folder's lock (``RUN/.lock``, an exclusive ``flock``), or raise a
    one-line :class:`LogError` if another process holds it: two ``--resume`` of one run
    at once would number their files alike. Reentrant within a process; the kernel
    drops the lock when the process dies, so a crash never leaves a stale lock."""
    key = Path(run_dir).resolve()
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        return
    path = key / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise LogError(f"{run_dir}: cannot lock the run folder ({exc.strerror})") from None
    try:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        finally:
            os.close(fd)
        raise LogError(
            f"{run_dir}: another pepcrl-tools process (pid {other}) is recording into this "
            "run; wait for it to end"
        ) from None
    except ImportError:  # no flock on this platform: no lock
        pass
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
    _HELD[key] = [fd, 1]


def unlock_run(run_dir: str | Path) -> None:
    """Release one hold of :func:`lock_run` (the last one closes the lock)."""
    key = Path(run_dir).resolve()
    held = _HELD.get(key)
    if held is None:
        return
    held[1] -= 1
    if held[1] <= 0:
        del _HELD[key]
        with contextlib.suppress(OSError):
            os.close(held[0])


class _GuardedFile:
    """A log file that turns a failed write (a full disk, say) into one-line
    :class:`LogError` naming the file, and refuses every write after the first failure,
    so what is on disk stays a clean prefix the reader recovers."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh = open(path, "xb")  # noqa: SIM115 - closed in close()
        self.failed: str | None = None

    def _fail(self, exc: OSError) -> LogError:
        self.failed = exc.strerror or str(exc)
        return LogError(
            f"{self.path}: cannot write ({self.failed}); the episodes finished before it "
            "are kept"
        )

    def write(self, data: bytes) -> int:
        if self.failed is not None:
            raise LogError(f"{self.path}: not written after an earlier error ({self.failed})")
        try:
            return self._fh.write(data)
        except OSError as exc:
            raise self._fail(exc) from None

    def flush(self) -> None:
        if self.failed is not None:
            return
        try:
            self._fh.flush()
        except OSError as exc:
            raise self._fail(exc) from None

    def tell(self) -> int:
        return self._fh.tell()

    def fileno(self) -> int:
        return self._fh.fileno()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._fh.close()


class RunWriter:
    """A run folder: ``manifest.json`` plus rotated ``part-NNNNN.mcap`` files.

    ``manifest`` is stored as given, with ``schema_version`` and ``format`` added. The
    folder must not already hold a run (nothing recorded is ever overwritten); to add to
    a recorded run use :meth:`reopen`. See the module docstring for the rotation rule and
    crash safety.
    """

    def __init__(
        self,
        run_dir: str | Path,
        *,
        manifest: Mapping[str, Any],
        net_xml: bytes | str | Path | None = None,
        rotate_bytes: int = DEFAULT_ROTATE_BYTES,
        rotate_on_epoch: bool = False,
        chunk_size: int = DEFAULT_CHUNK_BYTES,
        fsync: bool = True,
        wall_times: bool = True,
        batch_frames: int = DEFAULT_BATCH_FRAMES,
    ) -> None:
        self.run_dir = Path(run_dir)
        self._batch_frames = batch_frames
        if self.run_dir.exists():
            if not self.run_dir.is_dir():
                raise LogError(f"{self.run_dir}: exists and is not a folder")
            if (self.run_dir / "manifest.json").exists() or any(self.run_dir.glob("*.mcap")):
                raise LogError(f"{self.run_dir}: already holds a recorded run; pick a new folder")
        net = _net_bytes(net_xml)
        manifest = dict(manifest)
        manifest.setdefault("format", "pepcrl-log")
        manifest["schema_version"] = SCHEMA_VERSION
        if net is not None:
            manifest.setdefault("map_sha256", map_sha256(net))
        manifest.setdefault("run_id", str(manifest.get("run_id") or self.run_dir.name))
        try:
            text = json.dumps(
                manifest, indent=2, sort_keys=True, default=_json_default, allow_nan=False
            )
        except ValueError as exc:  # NaN or infinity somewhere in the configs
            raise LogError(f"{self.run_dir}: the manifest would hold {exc}") from None
        made_dir = not self.run_dir.exists()
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise LogError(
                f"{self.run_dir}: cannot create the run folder ({exc.strerror or exc})"
            ) from None
        lock_run(self.run_dir)
        tmp = self.run_dir / "manifest.json.tmp"
        try:
            tmp.write_text(text)
            os.replace(tmp, self.run_dir / "manifest.json")
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            self._made_dir = made_dir
            self._undo_start()
            raise LogError(
                f"{self.run_dir}: cannot write the manifest ({exc.strerror or exc})"
            ) from None
        self._configure(
            manifest, net, rotate_bytes=rotate_bytes, rotate_on_epoch=rotate_on_epoch,
            chunk_size=chunk_size, fsync=fsync, wall_times=wall_times,
        )  # fmt: skip
        self._new_run = True
        self._made_dir = made_dir

    def _configure(
        self,
        manifest: dict[str, Any],
        net: bytes | None,
        *,
        rotate_bytes: int,
        rotate_on_epoch: bool,
        chunk_size: int,
        fsync: bool,
        wall_times: bool,
        part: int = -1,
        clock: int = 0,
        counters: tuple[int, int] = (0, 0),
    ) -> None:
        self._net = net
        self.manifest = manifest
        self.run_id = str(manifest.get("run_id") or self.run_dir.name)
        self.rotate_bytes = rotate_bytes
        self.rotate_on_epoch = rotate_on_epoch
        self._chunk_size = chunk_size
        self._fsync = fsync
        self._wall_times = wall_times
        self._part = part
        self._file: _GuardedFile | None = None
        self._log: LogWriter | None = None
        self._clock = clock
        self._counters = counters
        self.files: list[Path] = []
        self._closed = False
        self._new_run = False
        self._made_dir = False
        self._recorded = False
        """A finished episode or a learner record went to one of this writer's files."""

    @classmethod
    def reopen(
        cls,
        run_dir: str | Path,
        *,
        net_xml: bytes | str | Path | None = None,
        rotate_bytes: int = DEFAULT_ROTATE_BYTES,
        rotate_on_epoch: bool = False,
        chunk_size: int = DEFAULT_CHUNK_BYTES,
        fsync: bool = True,
        wall_times: bool = True,
        batch_frames: int = DEFAULT_BATCH_FRAMES,
    ) -> RunWriter:
        """Add to a recorded run (e.g. a resumed training): new files are numbered after
        the last part, the run clock and the update numbers continue after the last
        record found. Nothing already in the folder is changed, the manifest included; a
        file cut short by a crash stays as it is (the reader recovers it)."""
        from recorders.reader import open_run

        run_dir = Path(run_dir)
        if not (run_dir / "manifest.json").is_file():
            raise LogError(f"{run_dir}: no recorded run to reopen (no manifest.json)")
        lock_run(run_dir)
        try:
            run = open_run(run_dir)
        except BaseException:
            unlock_run(run_dir)
            raise
        parts = [int(p.stem.split("-")[-1]) for p in run_dir.glob("part-*.mcap")
                 if p.stem.split("-")[-1].isdigit()]  # fmt: skip
        clock = max((f.last_clock for f in run.files), default=-1) + 1
        counters = (
            max((u.update for u in run.updates()), default=-1) + 1,
            max((u.update for u in run.pn_updates()), default=-1) + 1,
        )
        self = cls.__new__(cls)
        self.run_dir = run_dir
        self._batch_frames = batch_frames
        self._configure(
            dict(run.manifest), _net_bytes(net_xml), rotate_bytes=rotate_bytes,
            rotate_on_epoch=rotate_on_epoch, chunk_size=chunk_size, fsync=fsync,
            wall_times=wall_times, part=max(parts, default=-1), clock=clock, counters=counters,
        )  # fmt: skip
        return self

    # -- files -------------------------------------------------------------------------
    def _open_next(self) -> LogWriter:
        counters = self._counters
        if self._log is not None:
            counters = (self._log.next_update, self._log.next_pn_update)
            self._counters = counters
        self._close_file("rotated")
        self._part += 1
        path = self.run_dir / f"part-{self._part:05d}.mcap"
        try:
            self._file = _GuardedFile(path)
        except OSError as exc:
            raise LogError(f"{path}: cannot create the log file ({exc.strerror})") from None
        self.files.append(path)
        self._log = LogWriter(
            self._file,  # type: ignore[arg-type]
            net_xml=self._net,
            run_id=self.run_id,
            part=self._part,
            clock=self._clock,
            chunk_size=self._chunk_size,
            fsync=self._fsync,
            wall_times=self._wall_times,
            batch_frames=self._batch_frames,
        )
        self._log.next_update, self._log.next_pn_update = counters
        log.debug("recording to %s", path)
        return self._log

    def _close_file(self, reason: str) -> None:
        try:
            if self._log is not None:
                self._recorded = self._recorded or self._log.has_records
                if self._file is not None and self._file.failed is not None:
                    pass  # a file that failed a write gets nothing more: it stays a prefix
                else:
                    self._log.close(reason)
                self._clock = self._log.clock
        finally:
            self._log = None
            if self._file is not None:
                self._file.close()
                self._file = None

    def _current(self) -> LogWriter:
        if self._closed:
            raise LogError(f"{self.run_dir}: run writer is closed")
        return self._log if self._log is not None else self._open_next()

    # -- API ---------------------------------------------------------------------------
    def _rotating(self, epoch: int) -> LogWriter:
        """The file to write to, after rotating if the rule says so (module docstring)."""
        cur = self._current()
        if not cur.episode_open and cur.has_records:
            if cur.tell() >= self.rotate_bytes or (
                self.rotate_on_epoch and epoch >= 0 and cur.epochs and epoch not in cur.epochs
            ):
                cur = self._open_next()
        return cur

    def begin_episode(self, meta: EpisodeMeta | Mapping[str, Any] | Any) -> EpisodeWriter:
        """Start an episode (in a new file if the rotation rule says so)."""
        m = coerce_meta(meta)
        return self._rotating(m.epoch).begin_episode(m)

    def write_update(self, **kwargs: Any) -> None:
        """See :meth:`LogWriter.write_update`."""
        self._rotating(int(kwargs.get("epoch", -1))).write_update(**kwargs)

    def write_pn_update(self, **kwargs: Any) -> None:
        """See :meth:`LogWriter.write_pn_update`."""
        self._rotating(int(kwargs.get("epoch", -1))).write_pn_update(**kwargs)

    def write_checkpoint(self, **kwargs: Any) -> None:
        """See :meth:`LogWriter.write_checkpoint`."""
        self._rotating(int(kwargs.get("epoch", -1))).write_checkpoint(**kwargs)

    def flush(self) -> None:
        """Make everything written so far durable (closes the current chunk)."""
        if self._log is not None:
            self._log.flush()

    def close(self, reason: str = "closed", *, failed: bool = False) -> None:
        """Abort an open episode with ``reason`` and finish the current file.

        ``failed`` (an exception ends the ``with`` block): a new run in which nothing was
        recorded yet (no finished episode, no learner record) is removed again, so the
        folder does not block a retry; anything recorded is kept, always."""
        if self._closed:
            return
        self._closed = True
        try:
            self._close_file(reason)
        finally:
            if failed and self._new_run and not self._recorded:
                self._undo_start()
            unlock_run(self.run_dir)

    def _undo_start(self) -> None:
        """Remove what a start that recorded nothing made: its empty log files, the
        manifest, the lock, and the folder if this writer created it and it is empty."""
        made = [*getattr(self, "files", []), self.run_dir / "manifest.json"]
        for path in [*made, self.run_dir / LOCK_NAME]:
            with contextlib.suppress(OSError):
                path.unlink()
        unlock_run(self.run_dir)
        if getattr(self, "_made_dir", False):
            with contextlib.suppress(OSError):
                self.run_dir.rmdir()
        log.info("nothing was recorded: removed the run folder's start in %s", self.run_dir)

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close("closed")
        else:
            self.close(f"interrupted: {exc_type.__name__}", failed=True)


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
