"""Scanning one log file: its complete episodes, problems, damage and channel statistics.

:func:`scan_file` walks a file once (:mod:`recorders.mcap_walk`), pairs each episode's
meta with its summary, names partial and damaged episodes in ``problems``, and can hand
each complete episode's step messages to a collector in the same pass.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from recorders.decode import _Parts
from recorders.errors import LogError
from recorders.mcap_walk import _NS, Damage, _check_version, _read_bytes, _Walk, _walk
from recorders.records import ChannelStats, EpisodeRef, FileInfo, _captures
from recorders.schema import (
    MESSAGES,
    METADATA_NAME,
)


def scan_file(
    path: str | Path, *, collect: Callable[[EpisodeRef, _Parts], Any] | None = None
) -> FileInfo:
    """Scan one log file. Raises :class:`LogError` if it is not MCAP, not ours, or from a
    newer schema major. A file that merely ends early is not an error, and neither is a
    damaged chunk: the episodes with a message in it are dropped and named, with the byte
    range, in ``problems`` and ``damaged``; every other episode is kept.

    With ``collect``, the step messages of each episode are gathered in the same pass and
    ``collect(ref, parts)`` of every complete episode lands in ``FileInfo.collected``."""
    path = Path(path)
    step_cls = MESSAGES["Step"]
    last = [-1]
    data = _read_bytes(path)
    info = FileInfo(path=path, size=len(data))
    open_ep: dict[str, Any] = {}
    after: list[Damage] = []
    """The damage met since the last episode began (its messages may be orphans)."""
    versions: list[str] = []
    meta_cls, sum_cls, abort_cls = (
        MESSAGES["EpisodeMeta"],
        MESSAGES["EpisodeSummary"],
        MESSAGES["EpisodeAborted"],
    )
    w = _Walk(verify=True)

    def on_damage(d: Damage) -> None:
        if d.what != "chunk":
            return
        if open_ep:
            open_ep["damage"] = d
            d.episodes.append(int(open_ep["meta"].episode_id))
        after[:] = [d]

    def orphan(episode_id: int) -> None:
        """A message of an episode whose meta was in a damaged chunk."""
        if after and episode_id not in after[0].episodes:
            after[0].episodes.append(episode_id)

    def on_message(topic: str, log_time: int, _seq: int, body: memoryview) -> None:
        if log_time > last[0]:
            last[0] = log_time
        st = info.channels.get(topic)
        if st is None:
            st = info.channels[topic] = ChannelStats(topic=topic)
        st.messages += 1
        st.bytes += len(body)
        if topic == "/episode/step":
            info.step_frames += 1
            if open_ep:
                open_ep["frames"] += 1
                open_ep["bytes_end"] = w.chunk_at[1]
                if collect is not None and "damage" not in open_ep:
                    raw = bytes(body)
                    msg = step_cls.FromString(raw)
                    if msg.episode_id == open_ep["meta"].episode_id:
                        open_ep["parts"].steps.append(msg)
                        open_ep["parts"].bodies.append(raw)
            elif after:
                orphan(int(step_cls.FromString(bytes(body)).episode_id))
        elif topic == "/episode/meta":
            meta = meta_cls.FromString(bytes(body))
            _check_version(path, meta.schema_version, f"episode {meta.episode_id}")
            versions.append(meta.schema_version)
            if open_ep and "damage" not in open_ep:
                info.problems.append(
                    f"{path}: episode {open_ep['meta'].episode_id} dropped: "
                    f"no summary before episode {meta.episode_id} began"
                )
            open_ep.clear()
            after.clear()
            open_ep.update(
                meta=meta,
                frames=0,
                clock0=log_time // _NS,
                parts=_Parts(),
                bytes_start=w.chunk_at[0],
                bytes_end=w.chunk_at[1],
            )
        elif topic == "/episode/summary":
            summ = sum_cls.FromString(bytes(body))
            if not open_ep or open_ep["meta"].episode_id != summ.episode_id:
                if after:
                    orphan(int(summ.episode_id))
                else:
                    info.problems.append(
                        f"{path}: summary of episode {summ.episode_id} without meta"
                    )
                return
            if "damage" not in open_ep:
                open_ep["bytes_end"] = w.chunk_at[1]
                ref = _ref(path, open_ep, summ, log_time // _NS)
                info.episodes.append(ref)
                if collect is not None:
                    info.collected.append((ref, collect(ref, open_ep["parts"])))
            open_ep.clear()
        elif topic == "/episode/aborted":
            ab = abort_cls.FromString(bytes(body))
            if open_ep and open_ep["meta"].episode_id == ab.episode_id:
                m = open_ep["meta"]
                if "damage" not in open_ep:
                    info.problems.append(
                        f"{path}: partial episode {ab.episode_id} ({m.kind}, {m.algo}) dropped: "
                        f"{ab.reason} after {open_ep['frames']} frames"
                    )
                open_ep.clear()
            elif after:
                orphan(int(ab.episode_id))

    w.on_damage = on_damage
    try:
        _walk(path, data, on_message, w=w)
    except LogError:
        raise
    except Exception as exc:  # a protobuf payload that does not parse in a sound chunk
        raise LogError(f"{path}: corrupt log: {type(exc).__name__}: {exc}") from None
    info.damaged = w.damaged
    meta = w.metadata.get(METADATA_NAME)
    if meta is None:
        if w.cut_at is not None and w.cut_at <= 4096 and not info.channels:
            raise LogError(f"{path}: log file cut off before its header was complete")
        if not versions:
            raise LogError(
                f"{path}: an MCAP file, but not a pepcrl log (no {METADATA_NAME} metadata)"
            )
        # the file's metadata record is damaged: the episodes name their own version
        meta = {"schema_version": versions[0], "run_id": info.episodes[0].run_id
                if info.episodes else ""}  # fmt: skip
        if not any(d.what == "metadata" for d in w.damaged):
            w.damaged.append(
                Damage(start=8, end=8, reason=f"no {METADATA_NAME} metadata", what="metadata")
            )
    info.schema_version = meta.get("schema_version", "")
    _check_version(path, info.schema_version, "file")
    info.run_id = meta.get("run_id", "")
    info.has_net = w.net_xml is not None
    info.complete = w.complete
    info.cut_at = w.cut_at
    info.last_clock = last[0] // _NS if last[0] >= 0 else -1
    if open_ep and "damage" not in open_ep:
        m = open_ep["meta"]
        why = "the file ends before its summary" if not w.complete else "no summary"
        info.problems.append(
            f"{path}: partial episode {m.episode_id} ({m.kind}, {m.algo}) dropped: "
            f"{why}, {open_ep['frames']} of its frames on disk"
        )
    info.problems.extend(d.describe(path) for d in w.damaged)
    if not w.complete:
        cut = w.cut_at if w.cut_at is not None else info.size
        where = (
            f"ends after {info.size} bytes"
            if cut >= info.size
            else f"truncated at byte {cut} of {info.size}"
        )
        info.problems.append(
            f"{path}: {where} without a footer (the writer did not close it); "
            f"{len(info.episodes)} complete episodes recovered"
        )
    return info


def _counts(values: Any, n: int) -> np.ndarray:
    """int32 (n,) per-agent counts of a summary; zeros where the file predates them."""
    out = np.array(values, dtype=np.int32)
    return out if out.size == n else np.zeros(n, np.int32)


def _ref(path: Path, ep: dict[str, Any], summ: Any, clock_end: int) -> EpisodeRef:
    m = ep["meta"]
    return EpisodeRef(
        run_id=m.run_id,
        episode_id=int(m.episode_id),
        file=path,
        kind=m.kind,
        epoch=int(m.epoch),
        seed=int(m.seed),
        map_name=m.map_name,
        map_sha256=m.map_sha256,
        scenario=m.scenario,
        n_pursuers=int(m.n_pursuers),
        n_evaders=int(m.n_evaders),
        algo=m.algo,
        steps=int(summ.steps),
        success=bool(summ.success),
        reward_per_agent=np.array(summ.reward_per_agent, dtype=np.float32),
        captures=_captures(summ.captures),
        teleports=int(summ.teleports),
        agent_teleports=int(summ.agent_teleports),
        detail=m.detail,
        sim_config=json.loads(m.sim_config_json) if m.sim_config_json else {},
        extra=json.loads(m.extra_json) if m.extra_json else {},
        wall_time_s=float(summ.wall_time_s),
        pursuer_still_steps=_counts(summ.pursuer_still_steps, int(m.n_pursuers)),
        evader_still_steps=_counts(summ.evader_still_steps, int(m.n_evaders)),
        collisions=int(summ.collisions),
        agent_collisions=int(summ.agent_collisions),
        background_unjams=int(summ.background_unjams),
        sumo_warnings=int(summ.sumo_warnings),
        schema_version=m.schema_version,
        frames=int(ep["frames"]),
        clock_start=int(ep["clock0"]),
        clock_end=int(clock_end),
        byte_start=int(ep.get("bytes_start", 0)),
        byte_end=int(ep.get("bytes_end", 0)),
    )
