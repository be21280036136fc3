"""The map half of the view: roads, congestion, vehicles, trails, targets, captures."""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from analysis.rerun_arrow import strips_array
from analysis.rerun_base import EpisodeInfo, LoggerBase
from analysis.rerun_style import (
    _BACKGROUND,
    _CAPTURE_MARK,
    _CAPTURED,
    _DRAW,
    _LABEL,
    _R_BACKGROUND,
    _R_CAPTURE,
    _R_EVADER,
    _R_HOLE,
    _R_JAM,
    _R_LABEL,
    _R_PURSUER,
    _R_RIM,
    _R_ROAD,
    _R_TARGET,
    _R_TRAIL,
    _ROAD,
    _VIEW_BACKGROUND,
    load_colors,
    packed,
    role_colors,
    texts,
)
from pepcrl_tools.sim.network import RoadNetwork


class SceneParts(LoggerBase):
    """Logs the spatial entities (``map/``, ``vehicles/``, ``targets/``, ``events/``)."""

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
                colors=[235, 30, 30], radii=_R_JAM, show_labels=False, draw_order=_DRAW["jams"]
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
        # ... and their labels in white at the lane's middle point (red text is unreadable)
        mid = np.array([ln.shape[len(ln.shape) // 2] for ln in net.lanes], dtype=np.float32)
        self._static(
            "map/congested_labels",
            rr.Points2D.from_fields(
                colors=_LABEL, radii=_R_LABEL, show_labels=True, draw_order=_DRAW["labels"]
            ),
        )
        self._columns(
            "map/congested_labels",
            rr.Points2D.columns(positions=mid[ll], labels=labels).partition(
                np.bincount(tt, minlength=t1)
            ),
        )

    def _log_vehicles(self, ep: Any, net: RoadNetwork | None = None) -> None:
        p_xy = np.asarray(ep.pursuer_xy, dtype=np.float32)
        e_xy = np.asarray(ep.evader_xy, dtype=np.float32)
        t1, n = p_xy.shape[:2]
        m = e_xy.shape[1]
        p_colors = role_colors(n, "pursuer")
        # Pursuers are discs with a white rim, evaders rings (a disc with a dark hole):
        # told apart by shape, not only by colour. Labels are white, in vehicles/labels.
        self._static(
            "vehicles/pursuers",
            rr.Points2D.from_fields(
                labels=[f"P{i}" for i in range(n)],
                colors=p_colors,
                radii=_R_PURSUER,
                show_labels=False,
                draw_order=_DRAW["pursuers"],
            ),
        )
        p_positions = rr.Points2D.columns(positions=p_xy.reshape(-1, 2)).partition(np.full(t1, n))
        self._columns("vehicles/pursuers", p_positions)
        self._static(
            "vehicles/pursuer_rims",
            rr.Points2D.from_fields(colors=_LABEL, radii=_R_RIM, draw_order=_DRAW["rims"]),
        )
        self._columns("vehicles/pursuer_rims", p_positions)
        self._static(
            "vehicles/evaders",
            rr.Points2D.from_fields(
                labels=[f"E{i}" for i in range(m)],
                radii=_R_EVADER,
                show_labels=False,
                draw_order=_DRAW["evaders"],
            ),
        )
        self._static(
            "vehicles/evader_holes",
            rr.Points2D.from_fields(
                colors=np.array(_VIEW_BACKGROUND, np.uint8),
                radii=_R_HOLE,
                draw_order=_DRAW["holes"],
            ),
        )
        self._columns(
            "vehicles/evader_holes",
            rr.Points2D.columns(positions=e_xy.reshape(-1, 2)).partition(np.full(t1, m)),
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
        self._log_labels(p_xy, e_xy, captured)
        self._log_trails(ep, p_xy, p_colors, net)

    def _log_labels(self, p_xy: np.ndarray, e_xy: np.ndarray, captured: np.ndarray) -> None:
        """White labels, one per group of agents closer than ``label_merge_m``.

        Agents that overlap on the map share one label ("P1 P4 E0") at the first
        member's position, rather than printing their labels over each other. A
        captured evader's label says when it was caught.
        """
        t1, n = p_xy.shape[:2]
        m = e_xy.shape[1]
        first = np.where(captured.any(axis=0), captured.argmax(axis=0), -1)
        names = [f"P{i}" for i in range(n)] + [
            f"E{e} caught @{int(self._step[first[e]])}" if first[e] >= 0 else f"E{e}"
            for e in range(m)
        ]
        names_caught = names[n:]
        names_free = [f"E{e}" for e in range(m)]
        xy = np.concatenate([p_xy, e_xy], axis=1).astype(np.float64)  # (T, K, 2)
        k = n + m
        # labels are some 15 characters wide: on a big map, merge over a share of it
        merge = max(self.label_merge_m, 0.06 * self._map_extent)
        near = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=3) < merge
        reach = near.astype(np.int32)
        for _ in range(max(1, int(np.ceil(np.log2(max(k, 2)))))):  # transitive closure
            reach = (reach @ reach > 0).astype(np.int32)
        root = reach.argmax(axis=2)  # (T, K): the lowest index in each agent's group
        lead = root == np.arange(k)[None]
        tt, kk = np.nonzero(lead)
        cache: dict[tuple[int, ...], str] = {}
        text = []
        for t, r in zip(tt.tolist(), kk.tolist(), strict=True):
            members = tuple(np.flatnonzero(root[t] == r).tolist())
            caught = tuple(e for e in range(m) if captured[t, e])
            key = (*members, -1, *caught)
            label = cache.get(key)
            if label is None:
                parts = [
                    names[j]
                    if j < n
                    else (names_caught if captured[t, j - n] else names_free)[j - n]
                    for j in members
                ]
                label = cache[key] = " ".join(parts)
            text.append(label)
        self._static(
            "vehicles/labels",
            rr.Points2D.from_fields(
                colors=_LABEL, radii=_R_LABEL, show_labels=True, draw_order=_DRAW["labels"]
            ),
        )
        self._columns(
            "vehicles/labels",
            rr.Points2D.columns(positions=xy[tt, kk].astype(np.float32), labels=text).partition(
                lead.sum(axis=1)
            ),
        )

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
                show_labels=False,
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
