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
    map/congested                LineStrips2D per step: only lanes with BV > 10, labelled
    vehicles/pursuers            Points2D per step, static labels and colours
    vehicles/evaders             Points2D per step, grey once captured
    vehicles/background          Points2D per step (logs recorded at full detail only)
    vehicles/trails              LineStrips2D per step: each pursuer's route so far
    targets/lines                LineStrips2D per step: pursuer -> its target evader
    events/captures              Points2D per step: every capture so far
    events/log                   TextLog: episode start, each capture, episode end
    attention/W_g                Tensor (N x M) per step           | attention/none:
    attention/P{n}               BarChart over evaders per step    |   TextDocument placeholder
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
episodes, not at a step); pick it in the time panel to scrub through them. The
blueprint (map left; series, attention, training and the event log right) is sent as
the recording's default, so it is embedded in a saved .rrd.

The reader's objects are used duck-typed: an episode is anything with the array
attributes of ``recorders``' ``EpisodeData``, its metadata anything with the fields of
``EpisodeRef``. Only :func:`view_run` touches the reader itself.
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from analysis.rerun_arrow import strips_array, tensors_array, vectors_array
from pepcrl_tools.sim.network import RoadNetwork

log = logging.getLogger(__name__)

APPLICATION_ID = "pepcrl-tools"
CONGESTED = 10
"""A lane holding more background vehicles than this is congested (paper §V case study)."""

Detail = Literal["full", "agents"]

# --------------------------------------------------------------------- styling
_PURSUER_COLORS = np.array(
    [
        [31, 119, 180],
        [23, 190, 207],
        [44, 160, 44],
        [148, 103, 189],
        [0, 90, 255],
        [120, 200, 255],
        [90, 210, 140],
        [180, 140, 240],
    ],
    dtype=np.uint8,
)
_EVADER_COLORS = np.array(
    [[214, 39, 40], [255, 127, 14], [227, 119, 194], [188, 60, 30], [250, 80, 120]],
    dtype=np.uint8,
)
_CAPTURED = np.array([110, 110, 110], dtype=np.uint8)
_BACKGROUND = np.array([150, 150, 150], dtype=np.uint8)
_ROAD = np.array([70, 70, 78], dtype=np.uint8)
_CAPTURE_MARK = np.array([255, 215, 0], dtype=np.uint8)
_ACTIONS = ("left", "straight", "right")

# Radii below zero are screen points, so the view reads at any zoom.
_R_ROAD, _R_LOAD, _R_JAM = -2.5, -1.2, -3.5
_R_PURSUER, _R_EVADER, _R_BACKGROUND, _R_CAPTURE = -6.0, -6.0, -2.0, -10.0
_R_TRAIL, _R_TARGET = -1.5, -1.0
_DRAW = {
    "roads": 0.0,
    "congestion": 1.0,
    "jams": 1.5,
    "trails": 2.0,
    "targets": 3.0,
    "background": 4.0,
    "captures": 5.0,
    "evaders": 6.0,
    "pursuers": 7.0,
}


def role_colors(count: int, role: Literal["pursuer", "evader"]) -> np.ndarray:
    """uint8 (count, 3): one colour per agent, cool hues for pursuers, warm for evaders."""
    palette = _PURSUER_COLORS if role == "pursuer" else _EVADER_COLORS
    return palette[np.arange(count) % len(palette)]


def packed(colors_K3: np.ndarray) -> np.ndarray:
    """uint32 (K,) 0xRRGGBBAA from uint8 (K, 3): what Rerun stores, with no per-call conversion."""
    c = np.asarray(colors_K3, dtype=np.uint32).reshape(-1, 3)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


def texts(table: np.ndarray, index: np.ndarray) -> pa.Array:
    """A Utf8 column: ``table[index]`` for an object array of strings, built in C."""
    return pa.array(np.asarray(table, dtype=object)[index], type=pa.utf8())


def load_colors(bv_TL: np.ndarray, threshold: int = CONGESTED) -> tuple[np.ndarray, np.ndarray]:
    """Per-lane colour and radius from background counts: green -> amber, congested red."""
    level = np.clip(np.asarray(bv_TL, dtype=np.int64), 0, threshold + 1)
    ramp = np.linspace(0.0, 1.0, threshold + 1)[:, None]
    low, high = np.array([60.0, 160.0, 90.0]), np.array([240.0, 170.0, 40.0])
    lut = np.vstack([low + (high - low) * ramp, [[235.0, 30.0, 30.0]]]).astype(np.uint8)
    radius = np.where(level > threshold, _R_JAM, _R_LOAD).astype(np.float32)
    return lut[level], radius


# ------------------------------------------------------------------ metadata
@dataclass(frozen=True, kw_only=True)
class EpisodeInfo:
    """What the view shows about an episode, read from the reader's ``EpisodeRef``."""

    episode_id: int = 0
    kind: str = "eval"
    epoch: int = -1
    seed: int = 0
    map_name: str = "?"
    scenario: str = "?"
    algo: str = "?"
    steps: int = 0
    success: bool = False
    captures: tuple[tuple[int, int, tuple[int, ...]], ...] = ()
    run_id: str = ""
    wall_time_s: float | None = None

    @classmethod
    def from_ref(cls, ref: Any, **extra: Any) -> EpisodeInfo:
        def get(name: str, default: Any) -> Any:
            value = getattr(ref, name, default)
            return default if value is None else value

        caps = []
        for cap in get("captures", ()):
            if isinstance(cap, tuple | list):
                step, evader, capturers = cap
            else:  # a record object
                step, evader, capturers = cap.step, cap.evader, cap.capturers
            caps.append((int(step), int(evader), tuple(int(c) for c in capturers)))
        wall = get("wall_time_s", None)
        return cls(
            episode_id=int(get("episode_id", 0)),
            kind=str(get("kind", "eval")),
            epoch=int(get("epoch", -1)),
            seed=int(get("seed", 0)),
            map_name=str(get("map_name", "?")),
            scenario=str(get("scenario", "?")),
            algo=str(get("algo", "?")),
            steps=int(get("steps", 0)),
            success=bool(get("success", False)),
            captures=tuple(caps),
            run_id=str(get("run_id", "")),
            wall_time_s=float(wall) if wall else None,
            **extra,
        )


@dataclass(kw_only=True)
class ViewStats:
    """What went into a recording: rows sent per entity path, and the time it took."""

    rows: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    has_attention: bool = False
    has_q_values: bool = False
    has_action_probs: bool = False
    has_values: bool = False
    has_background: bool = False
    has_training: bool = False


# ------------------------------------------------------------------- logging
class EpisodeLogger:
    """Sends one episode (and optionally its training updates) into a recording stream."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        detail: Detail = "full",
        congested: int = CONGESTED,
        trail_stride: int = 5,
    ) -> None:
        self.rec = rec
        self.detail = detail
        self.congested = congested
        self.trail_stride = max(1, int(trail_stride))
        self.stats = ViewStats()
        self._indexes: list[rr.TimeColumn] = []
        self._step = np.zeros(0, dtype=np.int64)
        self._sim_time = np.zeros(0)

    # -- helpers
    def _static(self, path: str, *archetypes: Any) -> None:
        self.rec.log(path, *archetypes, static=True)
        self.stats.rows.setdefault(path, 0)

    def _columns(self, path: str, columns: Iterable[Any], rows: np.ndarray | None = None) -> None:
        """Send columns on the episode timelines; ``rows`` picks a subset of frames."""
        if rows is None:
            indexes = self._indexes
            n = len(self._step)
        else:
            indexes = [
                rr.TimeColumn("step", sequence=self._step[rows]),
                rr.TimeColumn("sim_time", duration=self._sim_time[rows]),
            ]
            n = int(np.size(self._step[rows]))
        if n == 0:
            return
        self.rec.send_columns(path, indexes=indexes, columns=columns)
        self.stats.rows[path] = self.stats.rows.get(path, 0) + n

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
        self._log_vehicles(ep, net)
        self._log_targets(ep)
        self._log_captures(ep, info)
        self._log_attention(ep, info)
        self._log_series(ep)
        self.stats.seconds += time.perf_counter() - start
        return self.stats

    def _log_info(self, info: EpisodeInfo, ep: Any) -> None:
        n = np.shape(ep.pursuer_xy)[1]
        m = np.shape(ep.evader_xy)[1]
        outcome = "all evaders captured" if info.success else "truncated"
        lines = [
            f"# Episode {info.episode_id}",
            "",
            f"* run: `{info.run_id or '?'}`  kind: {info.kind}"
            + (f"  epoch: {info.epoch}" if info.epoch >= 0 else ""),
            f"* map: **{info.map_name}**  scenario: **{info.scenario}** "
            f"({n} pursuers, {m} evaders)",
            f"* policy: **{info.algo}**  seed: {info.seed}",
            f"* outcome: {outcome} after {len(self._step) - 1} steps",
        ]
        for step, evader, capturers in info.captures:
            who = ", ".join(f"P{c}" for c in capturers) or "?"
            lines.append(f"  * step {step}: E{evader} captured by {who}")
        self._static("episode/info", rr.TextDocument("\n".join(lines), media_type="text/markdown"))

    def _log_map(self, net: RoadNetwork, bv_TL: np.ndarray) -> None:
        shapes = [np.asarray(ln.shape, dtype=np.float32) for ln in net.lanes]
        lengths = np.array([len(s) for s in shapes], dtype=np.int64)
        strips = strips_array(np.concatenate(shapes), lengths)
        self._static(
            "map/roads",
            rr.LineStrips2D(
                strips,
                radii=_R_ROAD,
                colors=_ROAD,
                labels=[ln.id for ln in net.lanes],
                show_labels=False,
                draw_order=_DRAW["roads"],
            ),
        )
        if net.junction_xy is not None and len(net.junction_xy):
            self._static(
                "map/junctions",
                rr.Points2D(
                    np.asarray(net.junction_xy, dtype=np.float32),
                    radii=-3.0,
                    colors=_ROAD,
                    labels=list(net.junctions),
                    show_labels=False,
                    draw_order=_DRAW["roads"],
                ),
            )
        # Congestion: static shapes, per-step colour and width.
        t1, n_lanes = bv_TL.shape
        if n_lanes != net.n_lanes:
            raise ValueError(f"log has BV for {n_lanes} lanes but its map has {net.n_lanes}")
        self._static(
            "map/congestion",
            rr.LineStrips2D(
                strips,
                labels=[ln.id for ln in net.lanes],
                show_labels=False,
                draw_order=_DRAW["congestion"],
            ),
        )
        colors, radii = load_colors(bv_TL, self.congested)
        lanes = np.full(t1, n_lanes)
        self._columns(
            "map/congestion",
            rr.LineStrips2D.columns(colors=packed(colors), radii=radii.reshape(-1)).partition(
                lanes
            ),
        )
        # Congested lanes alone, labelled with their lane id and count, so they stand out.
        tt, ll = np.nonzero(bv_TL > self.congested)
        self._static(
            "map/congested",
            rr.LineStrips2D.from_fields(
                colors=[235, 30, 30], radii=_R_JAM, show_labels=True, draw_order=_DRAW["jams"]
            ),
        )
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        pts = np.concatenate(shapes)
        n_pts = lengths[ll]
        owner = np.repeat(np.arange(len(ll)), n_pts)
        within = np.arange(int(n_pts.sum())) - np.repeat(np.cumsum(n_pts) - n_pts, n_pts)
        jam_pts = pts[starts[ll][owner] + within].reshape(-1, 2)
        # "lane: count" labels, formatted once per distinct (lane, count) pair
        ids = [ln.id for ln in net.lanes]
        pair = ll.astype(np.int64) * 65536 + bv_TL[tt, ll].astype(np.int64)
        uniq, inverse = np.unique(pair, return_inverse=True)
        names = np.array([f"{ids[int(u) >> 16]}: {int(u) & 0xFFFF}" for u in uniq], dtype=object)
        labels = texts(names, inverse.reshape(-1))
        self._columns(
            "map/congested",
            rr.LineStrips2D.columns(strips=strips_array(jam_pts, n_pts), labels=labels).partition(
                np.bincount(tt, minlength=t1)
            ),
        )

    def _log_vehicles(self, ep: Any, net: RoadNetwork | None = None) -> None:
        p_xy = np.asarray(ep.pursuer_xy, dtype=np.float32)
        e_xy = np.asarray(ep.evader_xy, dtype=np.float32)
        t1, n = p_xy.shape[:2]
        m = e_xy.shape[1]
        p_colors = role_colors(n, "pursuer")
        self._static(
            "vehicles/pursuers",
            rr.Points2D.from_fields(
                labels=[f"P{i}" for i in range(n)],
                colors=p_colors,
                radii=_R_PURSUER,
                show_labels=True,
                draw_order=_DRAW["pursuers"],
            ),
        )
        self._columns(
            "vehicles/pursuers",
            rr.Points2D.columns(positions=p_xy.reshape(-1, 2)).partition(np.full(t1, n)),
        )
        self._static(
            "vehicles/evaders",
            rr.Points2D.from_fields(
                labels=[f"E{i}" for i in range(m)],
                radii=_R_EVADER,
                show_labels=True,
                draw_order=_DRAW["evaders"],
            ),
        )
        captured = np.asarray(ep.evader_captured, dtype=bool)
        e_colors = np.where(captured[..., None], _CAPTURED, role_colors(m, "evader")[None])
        self._columns(
            "vehicles/evaders",
            rr.Points2D.columns(positions=e_xy.reshape(-1, 2), colors=packed(e_colors)).partition(
                np.full(t1, m)
            ),
        )
        background = getattr(ep, "background_xy", None)
        if self.detail == "full" and background is not None:
            frames = [np.zeros((0, 2), np.float32) if b is None else b for b in background]
            counts = np.array([len(b) for b in frames], dtype=np.int64)
            if counts.sum():
                self._static(
                    "vehicles/background",
                    rr.Points2D.from_fields(
                        radii=_R_BACKGROUND, colors=_BACKGROUND, draw_order=_DRAW["background"]
                    ),
                )
                flat = np.concatenate(frames).astype(np.float32, copy=False).reshape(-1, 2)
                self._columns(
                    "vehicles/background",
                    rr.Points2D.columns(positions=flat).partition(counts),
                )
                self.stats.has_background = True
        self._log_trails(ep, p_xy, p_colors, net)

    def _log_trails(
        self, ep: Any, p_xy: np.ndarray, colors: np.ndarray, net: RoadNetwork | None = None
    ) -> None:
        """Each pursuer's route so far, one strip per pursuer per step.

        A strip keeps the frames where the pursuer changed lane (both sides of the
        junction), every ``trail_stride``-th frame while it drives a curved lane, and
        the current position: on straight lanes that is the exact route, and the data
        stays far below T^2 points.
        """
        t1, n = p_xy.shape[:2]
        lane = np.asarray(ep.pursuer_lane, dtype=np.int64)
        frames = np.arange(t1)
        keep = np.zeros((t1, n), dtype=bool)
        keep[0] = True
        change = lane[1:] != lane[:-1]
        keep[1:] |= change
        keep[:-1] |= change
        if net is not None:
            curved = np.array([len(ln.shape) > 2 for ln in net.lanes] + [True], dtype=bool)
            on_curve = curved[np.where((lane >= 0) & (lane < net.n_lanes), lane, net.n_lanes)]
        else:
            on_curve = np.ones((t1, n), dtype=bool)
        keep |= on_curve & (frames % self.trail_stride == 0)[:, None]
        n_keys = np.cumsum(keep, axis=0)  # keys at or before t, per pursuer
        lengths = (n_keys + ~keep).reshape(-1)  # (t, k) row-major: step-major, pursuer-minor
        # key frames of pursuer k, padded: table[k, i] is its i-th key frame
        table = np.zeros((n, int(n_keys[-1].max())), dtype=np.int64)
        for k in range(n):
            ks = np.flatnonzero(keep[:, k])
            table[k, : len(ks)] = ks
        total = int(lengths.sum())
        row = np.repeat(np.arange(t1 * n), lengths)
        start = np.cumsum(lengths) - lengths
        within = np.arange(total) - start[row]
        t_of, k_of = row // n, row % n
        is_key = within < n_keys.reshape(-1)[row]
        frame = np.where(is_key, table[k_of, np.minimum(within, table.shape[1] - 1)], t_of)
        strips = strips_array(p_xy[frame, k_of], lengths)
        self._static(
            "vehicles/trails",
            rr.LineStrips2D.from_fields(
                colors=colors,
                radii=_R_TRAIL,
                labels=[f"P{i}" for i in range(n)],
                show_labels=False,
                draw_order=_DRAW["trails"],
            ),
        )
        self._columns(
            "vehicles/trails", rr.LineStrips2D.columns(strips=strips).partition(np.full(t1, n))
        )

    def _log_targets(self, ep: Any) -> None:
        p_xy = np.asarray(ep.pursuer_xy, dtype=np.float32)
        e_xy = np.asarray(ep.evader_xy, dtype=np.float32)
        target = np.asarray(ep.pursuer_target, dtype=np.int64)
        t1, n = target.shape
        m = e_xy.shape[1]
        valid = (target >= 0) & (target < m)
        tt, nn = np.nonzero(valid)
        seg = np.stack([p_xy[tt, nn], e_xy[tt, target[tt, nn]]], axis=1)  # (K, 2, 2)
        counts = valid.sum(axis=1)
        colors = packed(role_colors(n, "pursuer"))[nn]
        names = np.array([f"P{a}->E{b}" for a in range(n) for b in range(m)], dtype=object)
        labels = texts(names, nn * m + target[tt, nn])
        self._static(
            "targets/lines",
            rr.LineStrips2D.from_fields(
                radii=_R_TARGET, show_labels=False, draw_order=_DRAW["targets"]
            ),
        )
        self._columns(
            "targets/lines",
            rr.LineStrips2D.columns(
                strips=strips_array(seg.reshape(-1, 2), np.full(len(seg), 2)),
                colors=colors,
                labels=labels,
            ).partition(counts),
        )

    def _log_captures(self, ep: Any, info: EpisodeInfo) -> None:
        e_xy = np.asarray(ep.evader_xy, dtype=np.float32)
        captured = np.asarray(ep.evader_captured, dtype=bool)
        t1, m = captured.shape
        first = np.where(captured.any(axis=0), captured.argmax(axis=0), -1)
        tt, mm = np.nonzero(captured)
        # each marker stays where the evader was caught
        where = e_xy[np.maximum(first[mm], 0), mm]
        labels = texts(np.array([f"E{e} caught @{first[e]}" for e in range(m)], object), mm)
        self._static(
            "events/captures",
            rr.Points2D.from_fields(
                colors=_CAPTURE_MARK,
                radii=_R_CAPTURE,
                show_labels=True,
                draw_order=_DRAW["captures"],
            ),
        )
        counts = captured.sum(axis=1)
        if counts.sum():
            self._columns(
                "events/captures",
                rr.Points2D.columns(positions=where, labels=labels).partition(counts),
            )
        # the text log: start, captures (from the summary, else from the flags), end
        steps = self._step
        entries: list[tuple[int, str, str]] = [
            (
                0,
                f"episode {info.episode_id} start: {info.map_name} {info.scenario} "
                f"{info.algo} seed {info.seed}",
                "INFO",
            ),
        ]
        caps = list(info.captures)
        if not caps:
            caps = [(int(steps[first[e]]), e, ()) for e in range(m) if first[e] >= 0]
        step_to_row = {int(s): i for i, s in enumerate(steps.tolist())}
        for step, evader, capturers in caps:
            who = ", ".join(f"P{c}" for c in capturers) or "a pursuer"
            entries.append(
                (step_to_row.get(step, len(steps) - 1), f"E{evader} captured by {who}", "WARN")
            )
        outcome = "success: all evaders captured" if info.success else "truncated"
        entries.append(
            (len(steps) - 1, f"episode end after {int(steps[-1])} steps ({outcome})", "INFO")
        )
        entries.sort(key=lambda e: e[0])
        rows = np.array([e[0] for e in entries], dtype=np.int64)
        self._columns(
            "events/log",
            rr.TextLog.columns(text=[e[1] for e in entries], level=[e[2] for e in entries]),
            rows=rows,
        )

    def _log_attention(self, ep: Any, info: EpisodeInfo) -> None:
        attention = getattr(ep, "attention", None)
        if attention is None:
            self._static(
                "attention/none",
                rr.TextDocument(
                    f"The policy of this episode (**{info.algo}**) has no group attention "
                    "W_g, so there is nothing to show here. Episodes of `pepcrl` and "
                    "`a-mvp` log W_g at every step.",
                    media_type="text/markdown",
                ),
            )
            return
        w = np.asarray(attention, dtype=np.float32)  # (T1, N, M)
        t1, n, m = w.shape
        self.stats.has_attention = True
        self._columns(
            "attention/W_g",
            rr.Tensor.columns(data=tensors_array(w, ["pursuer", "evader"])),
        )
        colors = role_colors(n, "pursuer")
        for k in range(n):
            path = f"attention/P{k}"
            # (BarChart.from_fields cannot hold a colour without values, so it rides along)
            self._columns(
                path,
                rr.BarChart.columns(
                    values=tensors_array(w[:, k]), color=np.full(t1, packed(colors[k])[0])
                ),
            )

    def _scalars(
        self,
        path: str,
        values_TK: np.ndarray,
        names: Sequence[str],
        colors: np.ndarray | None = None,
    ) -> None:
        values = np.asarray(values_TK, dtype=np.float64)
        t1, k = values.shape
        self._static(
            path,
            rr.SeriesLines(names=list(names), colors=colors if colors is not None else None),
        )
        self._columns(
            path,
            rr.Scalars.columns(scalars=values.reshape(-1)).partition(np.full(t1, k)),
        )

    def _log_series(self, ep: Any) -> None:
        reward = np.asarray(ep.pursuer_reward, dtype=np.float64)
        t1, n = reward.shape
        names = [f"P{i}" for i in range(n)]
        colors = role_colors(n, "pursuer")
        self._scalars("series/reward", reward, names, colors)
        self._scalars("series/return", np.cumsum(reward, axis=0), names, colors)
        self._scalars("series/distance", np.asarray(ep.pursuer_distance), names, colors)
        q = getattr(ep, "q_values", None)
        if q is not None:
            q = np.asarray(q, dtype=np.float64)
            self.stats.has_q_values = True
            for k in range(n):
                self._scalars(f"series/q/P{k}", q[:, k, :], _ACTIONS[: q.shape[2]])
        probs = getattr(ep, "action_probs", None)  # a baseline's actor (schema 1.2)
        if probs is not None:
            probs = np.asarray(probs, dtype=np.float64)
            self.stats.has_action_probs = True
            for k in range(n):
                self._scalars(f"series/pi/P{k}", probs[:, k, :], _ACTIONS[: probs.shape[2]])
        values = getattr(ep, "values", None)  # a baseline's critic (schema 1.2)
        if values is not None:
            self.stats.has_values = True
            self._scalars("series/value", np.asarray(values, dtype=np.float64), names, colors)
        captured = np.asarray(ep.evader_captured, dtype=bool).sum(axis=1)
        self._scalars("series/captured", captured[:, None], ["captured"])
        jams = (np.asarray(ep.bv) > self.congested).sum(axis=1)
        self._scalars("series/congested_lanes", jams[:, None], [f"lanes > {self.congested}"])

    # -- learner updates
    def log_updates(
        self, updates: Iterable[Any], *, max_bars: int = 1000, max_charts: int = 400
    ) -> int:
        """Training views on the ``update`` timeline; returns how many records were shown.

        G can hold 10^5 experiences and a run thousands of updates, so the bar charts are
        bounded: at most ``max_charts`` updates per agent (evenly spaced, the last one
        always) and at most ``max_bars`` bars, each a bin of ``width`` consecutive
        experiences of G (mean PN score, summed sampling probability, chosen count).
        The scalars (beta, DQN loss, epsilon) keep every update.
        """
        start = time.perf_counter()
        by_agent: dict[int, list[Any]] = {}
        for u in updates:
            by_agent.setdefault(int(getattr(u, "agent", 0)), []).append(u)
        total = 0
        notes: list[str] = []
        for agent, records in sorted(by_agent.items()):
            records.sort(key=lambda u: int(getattr(u, "update", 0)))
            upd = np.array([int(getattr(u, "update", i)) for i, u in enumerate(records)])
            base = f"training/P{agent}"
            color = role_colors(agent + 1, "pursuer")[agent]
            pick = np.arange(len(records))
            if len(records) > max_charts:
                pick = np.unique(np.linspace(0, len(records) - 1, max_charts).round().astype(int))
            shown = [records[i] for i in pick]
            chart_index = [rr.TimeColumn("update", sequence=upd[pick])]
            scores = [np.asarray(getattr(u, "pn_scores", ()), np.float32) for u in shown]
            probs = [np.asarray(getattr(u, "sampling_probs", ()), np.float32) for u in shown]
            chosen = [np.asarray(getattr(u, "chosen_ids", ()), np.int64) for u in shown]
            g_max = max(
                [len(x) for x in scores + probs]
                + [int(c.max()) + 1 for c in chosen if len(c)]
                + [0]
            )
            width = max(1, -(-g_max // max_bars))
            bars = {
                "pn_scores": [_bin(x, width, "mean") for x in scores],
                "sampling_probs": [_bin(x, width, "sum") for x in probs],
                "chosen": [
                    np.bincount(c[c >= 0] // width, minlength=-(-max(len(x), 1) // width)).astype(
                        np.float32
                    )
                    for c, x in zip(chosen, scores, strict=True)
                ],
            }
            for name, rows in bars.items():
                if not any(len(r) for r in rows):
                    continue
                path = f"{base}/{name}"
                tint = _CAPTURE_MARK if name == "chosen" else color
                self.rec.send_columns(
                    path,
                    indexes=chart_index,
                    columns=rr.BarChart.columns(
                        values=vectors_array(rows), color=np.full(len(rows), packed(tint)[0])
                    ),
                )
                self.stats.rows[path] = len(rows)
            index = [rr.TimeColumn("update", sequence=upd)]
            extra = sorted({k for u in records for k in getattr(u, "losses", {})})
            for name in ("beta", "dqn_loss", "epsilon", "actor_loss", "entropy", *extra):
                if name in extra:
                    vals = np.array([float(u.losses.get(name, np.nan)) for u in records])
                else:
                    vals = np.array([float(getattr(u, name, np.nan)) for u in records])
                if name in ("actor_loss", "entropy") and not np.any(vals):
                    continue  # the PEPCRL family and DQN have no actor
                if np.all(np.isnan(vals)):
                    continue
                path = f"{base}/{name}"
                self.rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=vals))
                self.stats.rows[path] = len(vals)
            total += len(records)
            notes.append(
                f"* P{agent}: {len(records)} updates, bar charts for {len(shown)}; "
                f"|G| up to {g_max}, "
                + ("one bar per experience" if width == 1 else f"one bar per {width} experiences")
            )
        if notes:
            self._static(
                "training/about",
                rr.TextDocument(
                    "# Learner updates\n\nPick the `update` timeline to scrub through them. "
                    "Bars: mean PN score, summed sampling probability and times chosen, over "
                    "the experiences of G in order.\n\n" + "\n".join(notes),
                    media_type="text/markdown",
                ),
            )
        self.stats.has_training = total > 0
        self.stats.seconds += time.perf_counter() - start
        return total


def _bin(values: np.ndarray, width: int, how: Literal["mean", "sum"]) -> np.ndarray:
    """Consecutive bins of ``width`` values: their mean or sum (the last bin may be short)."""
    x = np.asarray(values, dtype=np.float32)
    if width <= 1 or len(x) == 0:
        return x
    bins = -(-len(x) // width)
    padded = np.zeros(bins * width, dtype=np.float64)
    padded[: len(x)] = x
    sums = padded.reshape(bins, width).sum(axis=1)
    if how == "sum":
        return sums.astype(np.float32)
    counts = np.full(bins, width, dtype=np.float64)
    counts[-1] = len(x) - width * (bins - 1)
    return (sums / counts).astype(np.float32)


# ------------------------------------------------------------------ blueprint
def make_blueprint(
    n_pursuers: int, stats: ViewStats, *, training_agents: Sequence[int] = ()
) -> rrb.Blueprint:
    """Map on the left; series, attention and the event log on the right."""
    scene = rrb.Spatial2DView(
        name="map",
        origin="/",
        contents=["+ /map/**", "+ /vehicles/**", "+ /targets/**", "+ /events/captures"],
        background=[24, 24, 28],
    )
    series = rrb.Tabs(
        rrb.TimeSeriesView(name="reward", origin="/series/reward"),
        rrb.TimeSeriesView(name="return", origin="/series/return"),
        rrb.TimeSeriesView(name="distance to target", origin="/series/distance"),
        *(
            [
                rrb.TimeSeriesView(name=f"Q P{k}", origin=f"/series/q/P{k}")
                for k in range(n_pursuers)
            ]
            if stats.has_q_values
            else []
        ),
        *(
            [
                rrb.TimeSeriesView(name=f"π P{k}", origin=f"/series/pi/P{k}")
                for k in range(n_pursuers)
            ]
            if stats.has_action_probs
            else []
        ),
        *([rrb.TimeSeriesView(name="value", origin="/series/value")] if stats.has_values else []),
        rrb.TimeSeriesView(
            name="captures & congestion",
            contents=["+ /series/captured", "+ /series/congested_lanes"],
        ),
        name="series",
    )
    if stats.has_attention:
        attention: rrb.Container | rrb.View = rrb.Tabs(
            rrb.TensorView(name="W_g", origin="/attention/W_g"),
            rrb.Grid(
                *[
                    rrb.BarChartView(name=f"W_g P{k}", origin=f"/attention/P{k}")
                    for k in range(n_pursuers)
                ],
                name="per pursuer",
            ),
            name="attention",
        )
    else:
        attention = rrb.TextDocumentView(name="attention", origin="/attention/none")
    right: list[rrb.Container | rrb.View] = [series, attention]
    if training_agents:
        right.append(
            rrb.Tabs(
                *[
                    rrb.Vertical(
                        rrb.BarChartView(name="PN scores", origin=f"/training/P{a}/pn_scores"),
                        rrb.BarChartView(
                            name="sampling prob.", origin=f"/training/P{a}/sampling_probs"
                        ),
                        rrb.BarChartView(name="chosen", origin=f"/training/P{a}/chosen"),
                        name=f"training P{a}",
                    )
                    for a in training_agents
                ],
                rrb.TextDocumentView(name="about", origin="/training/about"),
                name="training",
            )
        )
    right.append(
        rrb.Tabs(
            rrb.TextLogView(name="events", origin="/events/log"),
            rrb.TextDocumentView(name="episode", origin="/episode/info"),
            name="log",
        )
    )
    shares = [3.0, 2.5, 1.5, 1.5][: len(right)]
    if training_agents:
        shares = [3.0, 2.0, 2.0, 1.2]
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Vertical(*right, row_shares=shares), column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


# ------------------------------------------------------------- one recording
def recording_id_for(info: EpisodeInfo) -> str:
    """Stable id per (run, episode): reopening the same episode replaces its recording."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"pepcrl:{info.run_id}:{info.episode_id}"))


def _agents_of(updates: Sequence[Any]) -> list[int]:
    return sorted({int(getattr(u, "agent", 0)) for u in updates})


def plan_stats(ep: Any, updates: Sequence[Any] = (), *, detail: Detail = "full") -> ViewStats:
    """What the recording will hold, known before logging so the blueprint can go first."""
    return ViewStats(
        has_attention=getattr(ep, "attention", None) is not None,
        has_q_values=getattr(ep, "q_values", None) is not None,
        has_action_probs=getattr(ep, "action_probs", None) is not None,
        has_values=getattr(ep, "values", None) is not None,
        has_background=detail == "full" and getattr(ep, "background_xy", None) is not None,
        has_training=bool(updates),
    )


def episode_blueprint(
    ep: Any, updates: Sequence[Any] = (), *, detail: Detail = "full"
) -> rrb.Blueprint:
    n = int(np.shape(ep.pursuer_xy)[1])
    return make_blueprint(
        n, plan_stats(ep, updates, detail=detail), training_agents=_agents_of(updates)
    )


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
