"""One recorded episode as one Rerun recording, built from the log alone.

The map comes from the log's attached ``net.xml``; everything that changes over time
is sent in bulk with ``send_columns`` on two timelines, ``step`` (sequence) and
``sim_time`` (duration, seconds). Styling that never changes (lane shapes, labels,
series names and colours) is logged once as static data.

Entity layout (``P{n}`` pursuer n, ``E{m}`` evader m)::

    episode/info                 TextDocument, static: run, map, scenario, policy, outcome
    map/roads                    LineStrips2D, static: every lane's shape
    map/junctions                Points2D, static
    map/congestion               LineStrips2D: static shapes, per-step colour and width by BV
    map/congested                LineStrips2D per step: only lanes with BV > 10
    map/congested_labels         Points2D per step: white "lane: count" at those lanes
    map/legend/*                 static: the load ramp, the agents' marks, a target line
    vehicles/pursuers            Points2D per step (discs), static colours
    vehicles/pursuer_rims        Points2D per step: the discs' white rims
    vehicles/evaders             Points2D per step, grey once captured
    vehicles/evader_holes        Points2D per step: the dark centre that makes a ring
    vehicles/labels              Points2D per step: one white label per group of agents
    vehicles/background          Points2D per step (logs recorded at full detail only)
    vehicles/trails              LineStrips2D per step: each pursuer's route so far
    targets/lines                LineStrips2D per step: pursuer -> its target evader
    events/captures              Points2D per step: every capture so far
    events/log                   TextLog: episode start, each capture, episode end
    attention/W_g                Tensor (N x M) per step           | attention/none:
    attention/P{n}               BarChart over evaders per step    |   TextDocument placeholder
    attention/grid/*             W_g as a heat map: cells, values, axes, colour scale
    series/reward                Scalars, one series per pursuer
    series/return                Scalars, cumulative reward per pursuer
    series/distance              Scalars, distance to target per pursuer
    series/q/P{n}                Scalars: Q(left), Q(straight), Q(right)   (when logged)
    series/pi/P{n}               Scalars: a baseline actor's π(left), π(straight), π(right)
    series/value                 Scalars: a baseline critic's value per pursuer
    series/captured              Scalars: evaders captured so far
    series/congested_lanes       Scalars: lanes above the congestion threshold
    training/P{n}/pn_scores      BarChart over G per learner update (timeline ``update``)
    training/P{n}/sampling_probs BarChart over G per learner update
    training/P{n}/chosen         BarChart: how often each experience of G was chosen
    training/P{n}/beta|dqn_loss|epsilon  Scalars per update (a baseline adds actor_loss,
                                 entropy and its named figures)

Training views live on their own ``update`` timeline (learner updates happen between
episodes, not at a step); pick it in the time panel to scrub through them; the bar
charts of the last one are also at the episode's first step. The blueprint (tab
"episode": map left, series, attention and the event log right; tab "training": the
learner's charts, full size) opens paused at step 0 and is sent as the recording's
default, so it is embedded in a saved .rrd.

The reader's objects are used duck-typed: an episode is anything with the array
attributes of ``recorders``' ``EpisodeData``, its metadata anything with the fields of
``EpisodeRef``. Only :func:`view_run` touches the reader itself.

The code is split by concern: ``rerun_style`` (colours, radii), ``rerun_base`` (episode
metadata and the stream helpers), ``rerun_scene`` (the map), ``rerun_legend`` (its key),
``rerun_series`` (attention and series), ``rerun_training`` (learner updates),
``rerun_blueprint`` (layout), ``rerun_serve`` (the web viewer). This module puts them
together and keeps the old import paths.
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import rerun as rr

from analysis.rerun_base import EpisodeInfo, LoggerBase, ViewStats
from analysis.rerun_blueprint import episode_blueprint, make_blueprint, plan_stats
from analysis.rerun_legend import LegendParts
from analysis.rerun_scene import SceneParts
from analysis.rerun_series import SeriesParts
from analysis.rerun_style import (
    APPLICATION_ID,
    CONGESTED,
    Detail,
    load_colors,
    packed,
    role_colors,
    texts,
)
from analysis.rerun_training import TrainingParts, _bin
from pepcrl_tools.sim.network import RoadNetwork

__all__ = [
    "APPLICATION_ID",
    "CONGESTED",
    "Detail",
    "EpisodeInfo",
    "EpisodeLogger",
    "LoggerBase",
    "RunView",
    "ViewStats",
    "_bin",
    "episode_blueprint",
    "episode_to_rerun",
    "load_colors",
    "log_episode_recording",
    "make_blueprint",
    "packed",
    "plan_stats",
    "recording_id_for",
    "role_colors",
    "select_episode",
    "texts",
    "training_updates",
    "view_run",
]

log = logging.getLogger(__name__)


class EpisodeLogger(SceneParts, LegendParts, SeriesParts, TrainingParts):
    """Sends one episode (and optionally its training updates) into a recording stream."""

    # -- the whole episode
    def log_episode(self, net: RoadNetwork, ep: Any, info: EpisodeInfo) -> ViewStats:
        start = time.perf_counter()
        self._step = np.asarray(ep.step, dtype=np.int64)
        self._sim_time = np.asarray(ep.sim_time, dtype=np.float64)
        self._indexes = [
            rr.TimeColumn("step", sequence=self._step),
            rr.TimeColumn("sim_time", duration=self._sim_time),
        ]
        self._log_info(info, ep)
        self._log_map(net, np.asarray(ep.bv))
        self._log_legend(net)
        self._log_vehicles(ep, net)
        self._log_targets(ep)
        self._log_captures(ep, info)
        self._log_attention(ep, info)
        self._log_series(ep)
        self.stats.seconds += time.perf_counter() - start
        return self.stats


# ------------------------------------------------------------- one recording
def recording_id_for(info: EpisodeInfo) -> str:
    """Stable id per (run, episode): reopening the same episode replaces its recording."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"pepcrl:{info.run_id}:{info.episode_id}"))


def log_episode_recording(
    rec: rr.RecordingStream,
    net: RoadNetwork,
    ep: Any,
    info: EpisodeInfo,
    *,
    updates: Sequence[Any] = (),
    detail: Detail = "full",
) -> ViewStats:
    """Log the episode (and its learner updates, if any) into ``rec``."""
    logger = EpisodeLogger(rec, detail=detail)
    rec.send_recording_name(f"{info.map_name} {info.scenario} {info.algo} ep{info.episode_id}")
    rec.send_property(
        "episode",
        rr.AnyValues(
            run_id=info.run_id,
            episode_id=info.episode_id,
            kind=info.kind,
            epoch=info.epoch,
            seed=info.seed,
            map_name=info.map_name,
            scenario=info.scenario,
            algo=info.algo,
            steps=info.steps,
            success=info.success,
        ),
    )
    logger.log_episode(net, ep, info)
    if updates:
        logger.log_updates(updates)
    return logger.stats


Sink = Literal["save", "spawn", "serve"]


def episode_to_rerun(
    net: RoadNetwork,
    ep: Any,
    info: EpisodeInfo,
    *,
    sink: Sink = "save",
    path: str | Path | None = None,
    updates: Iterable[Any] | None = None,
    detail: Detail = "full",
) -> tuple[ViewStats, rr.RecordingStream, str | None]:
    """Build the recording of one episode and send it to a file, a spawned viewer or a server.

    Returns the stats, the (flushed) stream, and for ``serve`` the gRPC URL. The
    blueprint goes with the data: embedded in the .rrd, or sent as the default.
    """
    start = time.perf_counter()
    records = list(updates) if updates is not None else []
    blueprint = episode_blueprint(ep, records, detail=detail)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id_for(info))
    url: str | None = None
    if sink == "save":
        if path is None:
            raise ValueError("sink 'save' needs a path")
        rec.save(path, default_blueprint=blueprint)
    elif sink == "spawn":
        rec.spawn(default_blueprint=blueprint)
    elif sink == "serve":
        url = rec.serve_grpc(default_blueprint=blueprint)
    else:
        raise ValueError(f"unknown sink {sink!r}")
    stats = log_episode_recording(rec, net, ep, info, updates=records, detail=detail)
    rec.flush()
    if sink == "save":
        rec.disconnect()
    stats.seconds = time.perf_counter() - start
    return stats, rec, url


# ------------------------------------------------------------------- from a log
@dataclass(kw_only=True)
class RunView:
    """The outcome of :func:`view_run`: what was shown and how long each part took."""

    info: EpisodeInfo
    stats: ViewStats
    load_seconds: float
    log_seconds: float
    problems: list[str]
    available: list[int]
    url: str | None = None
    updates: int = 0
    out: Path | None = None
    stream: Any = None
    """The recording stream; keep it alive while serving."""


def select_episode(run: Any, episode: int | None) -> Any:
    """The ref of episode id ``episode`` (default: the first complete one) or a LogError."""
    from recorders import LogError

    refs = list(run.episodes)
    if not refs:
        dropped = f" ({len(run.problems)} problem(s): {run.problems[0]})" if run.problems else ""
        raise LogError(f"{run.path}: no complete episode to show{dropped}")
    if episode is None:
        return refs[0]
    for ref in refs:
        if int(ref.episode_id) == int(episode):
            return ref
    ids = sorted(int(r.episode_id) for r in refs)
    shown = _ranges(ids)
    raise LogError(f"{run.path}: no complete episode {episode} (complete episodes: {shown})")


def _ranges(ids: Sequence[int]) -> str:
    parts: list[str] = []
    start = prev = None
    for i in ids:
        if start is None:
            start = prev = i
        elif i == prev + 1:  # type: ignore[operator]
            prev = i
        else:
            parts.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = i
    if start is not None:
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(parts)


def training_updates(run: Any, ref: Any) -> list[Any]:
    """Learner updates recorded beside an episode of a training file: same file, same epoch.

    Evaluation files carry none, so this is empty for them. Only the episode's own file
    is read (a run folder may hold hundreds).
    """
    from recorders import open_run

    file = getattr(ref, "file", None)
    source = run
    if file is not None and len(getattr(run, "files", ())) > 1 and Path(file).is_file():
        source = open_run(file)
    try:
        records = source.updates()
    except AttributeError:
        return []
    epoch = int(getattr(ref, "epoch", -1))
    out = []
    for u in records:
        if file is not None and getattr(u, "file", file) != file:
            continue
        if epoch >= 0 and int(getattr(u, "epoch", epoch)) not in (epoch, -1):
            continue
        out.append(u)
    return out


def view_run(
    path: str | Path,
    *,
    episode: int | None = None,
    sink: Sink = "save",
    out: str | Path | Callable[[EpisodeInfo], Path] | None = None,
    detail: Detail = "full",
) -> RunView:
    """Open a run folder or .mcap file through the reader and show one episode in Rerun.

    ``out`` (for ``sink="save"``) may be a function of the chosen episode's info.
    """
    from recorders import LogError, open_run

    t0 = time.perf_counter()
    run = open_run(path)
    ref = select_episode(run, episode)
    net = RoadNetwork.from_bytes(run.network_xml(), name=f"{path}:net.xml")
    ep = run.load_episode(ref)
    updates = training_updates(run, ref)
    load_seconds = time.perf_counter() - t0
    bv = np.asarray(ep.bv)
    if bv.ndim != 2 or bv.shape[1] != net.n_lanes:
        raise LogError(
            f"{path}: episode {ref.episode_id} has BV for {bv.shape[-1]} lanes "
            f"but the attached map has {net.n_lanes}"
        )
    info = EpisodeInfo.from_ref(ref)
    target = Path(out(info)) if callable(out) else (Path(out) if out is not None else None)
    stats, rec, url = episode_to_rerun(
        net, ep, info, sink=sink, path=target, updates=updates, detail=detail
    )
    log.debug(
        "%s episode %d: read %.3f s, %d entities built in %.3f s",
        path,
        info.episode_id,
        load_seconds,
        len(stats.rows),
        stats.seconds,
    )
    return RunView(
        info=info,
        stats=stats,
        load_seconds=load_seconds,
        log_seconds=stats.seconds,
        problems=list(run.problems),
        available=[int(r.episode_id) for r in run.episodes],
        url=url,
        updates=len(updates),
        out=target,
        stream=rec,
    )
