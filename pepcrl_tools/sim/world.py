"""The pursuit world on libsumo (paper §II, Table I).

One :class:`PursuitWorld` drives SUMO in-process through libsumo (one simulation
per process; never the TraCI socket). An episode:

1. ``reset(seed)`` (re)loads the network with SUMO's ``--seed`` drawn from the
   episode's ``numpy`` generator, inserts the background vehicles on random
   routes, drives ``warmup_steps`` steps, then inserts the N pursuers at one start
   corner and the M evaders at the diagonal one, all at 0 m/s.
2. ``step(actions, targets)`` applies each pursuer's turn (0 left, 1 straight,
   2 right) at the end of its current lane, advances SUMO by one step, detects
   captures, computes eq. 14 rewards, and returns a :class:`StepFrame`.

Rules, documented where the paper is silent:

* **Actions.** A pursuer's route is set to [current edge, chosen next edge,
  two look-ahead edges]; on a junction-internal lane the lane it leads into
  counts as current and the route starts with the edge it came from (SUMO only
  accepts such routes there). The look-ahead edges go straight (by the turn
  table's fallback) so that a short edge crossed within one step never ends the
  route; they are replaced by the next decision. A missing turn falls back to
  the first available of left, straight, right, and only at a dead end to the
  turnaround (``RoadNetwork.turn_edge``). SUMO is called only when the route
  changes.
* **Evaders** take a uniformly random successor at every junction, never a
  U-turn unless at a dead end.
* **Background** vehicles use SUMO's default passenger type on shortest routes
  to random destinations. On its last edge a vehicle gets a new destination:
  a designated congested edge with the probability given by
  ``SimConfig.congestion_attraction`` for that edge's current load, otherwise
  any edge of the main component. A vehicle that still arrives (or is removed
  by a teleport) is re-inserted, so the count stays constant.
* **Captures** are checked every step after the warm-up by
  ``SimConfig.capture_rule``; every pursuer within d_min is credited. A
  captured evader leaves the simulation and keeps its last state in frames.
* **BV_t** counts background vehicles only; one on a junction-internal lane
  counts toward the lane it leads into. Lane counts (and, at detail ``full``,
  background positions) are read with one plain getter call per lane (vehicle)
  each step rather than through subscriptions: through libsumo's bindings a
  subscription costs more both inside ``simulationStep()`` and when its results
  are converted to Python dicts.
* **Teleports** (SUMO's jam resolution) are counted per step; those of
  pursuers or evaders are counted separately.
* **Gridlock policy.** SUMO's ``--time-to-teleport`` applies to every vehicle
  alike (``SimConfig.time_to_teleport``, 300 s), and a jam that holds pursuers or
  evaders that long decides an episode by chance. So background vehicles get a
  shorter fuse: one that has stood still for ``SimConfig.background_jam_time``
  (120 s, longer than any red phase of the standard maps' lights) is taken out and
  re-inserted at a random free place at once, which dissolves the jam from its
  front; pursuers and evaders are never moved by the world. The episode summary
  counts these (``background_unjams``) beside SUMO's teleports.
* **Jams and collisions** are counted per episode: the steps each pursuer and
  evader stood still (below 0.1 m/s, SUMO's halting threshold) and the collisions
  SUMO reports (``--collision.action warn``: counted, nobody removed).
"""

from __future__ import annotations

import bisect
import itertools
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import libsumo
import numpy as np
from libsumo import constants as tc

from pepcrl_tools.sim import reward
from pepcrl_tools.sim.capture import capture_matrix
from pepcrl_tools.sim.config import ConfigError, Scenario, SimConfig
from pepcrl_tools.sim.network import STRAIGHT, NetworkError, RoadNetwork
from pepcrl_tools.sim.types import NO_TARGET, Capture, EpisodeSummary, StepFrame

INSERT_WAIT_STEPS = 300
"""Steps a reset waits for every pursuer and evader to be on the road."""

log = logging.getLogger(__name__)

AGENT_TYPE = "pursuit_agent"
_AGENT_VARS = (
    tc.VAR_LANE_ID,
    tc.VAR_LANEPOSITION,
    tc.VAR_POSITION,
    tc.VAR_SPEED,
    tc.VAR_ANGLE,
)
_LOOKAHEAD = 2
_REROUTE_EVERY = 5
_INT16_MAX = 32767
_START_DEPTH = 3
"""Rings of junctions around a crowded start whose leaving edges take its vehicles."""
_STILL_SPEED = 0.1
"""m/s below which a vehicle stands still (SUMO's own halting threshold)."""

_active_world: PursuitWorld | None = None


def _target_distances(
    p_xy: list[list[float]], e_xy: list[list[float]], targets: list[int]
) -> list[float]:
    """Euclidean distance from each pursuer to the evader it targets."""
    out = []
    for (px, py), t in zip(p_xy, targets, strict=True):
        ex, ey = e_xy[t]
        dx, dy = px - ex, py - ey
        out.append(math.sqrt(dx * dx + dy * dy))
    return out


def sumo_binary() -> str:
    """Path of the ``sumo`` binary shipped in the eclipse-sumo wheel (used only as argv[0])."""
    try:
        import sumo  # the eclipse-sumo wheel's package

        return str(sumo.SUMO_HOME) + "/bin/sumo"
    except (ImportError, AttributeError):
        return "sumo"


class PursuitWorld:
    """N pursuers, M evaders and B background vehicles on one SUMO network."""

    def __init__(
        self,
        network: RoadNetwork,
        scenario: Scenario,
        config: SimConfig | None = None,
        *,
        n_background: int | None = None,
        warnings_dir: str | Path | None = None,
    ) -> None:
        self.network = network
        self.warnings_dir = Path(warnings_dir) if warnings_dir is not None else None
        """Where SUMO's warnings go, one file per episode (None: SUMO is told to be quiet)."""
        self._warnings_file: Path | None = None
        self._stderr: tuple[int, int] | None = None
        if self.warnings_dir is not None:
            sys.stderr.flush()
            self._stderr = (os.dup(2), os.open(os.devnull, os.O_WRONLY))
        self.scenario = scenario
        self.config = config or SimConfig()
        self._capture_override: float | None = None
        b = n_background if n_background is not None else self.config.n_background
        self.n_background = int(b if b is not None else 0)
        self._validate()
        net = network
        self._lane_of: dict[str, int] = dict(net.lane_index)
        self._lane_of.update(net.internal_to_lane)
        self._lane_edge = np.array([ln.edge for ln in net.lanes], dtype=np.int32)
        self._lane_edge_list = self._lane_edge.tolist()
        self._turn = net.turn_edge.tolist()
        self._main_edges = np.flatnonzero(net.main_component)
        weights = np.array(
            [net.edges[e].length * len(net.edges[e].lanes) for e in self._main_edges], np.float64
        )
        self._edge_cdf: list[float] = np.cumsum(weights / weights.sum()).tolist()
        self._main_edge_list: list[int] = self._main_edges.tolist()
        self._started = False
        self._rng = np.random.default_rng(0)
        self._frame: StepFrame | None = None

    # --------------------------------------------------------------- checks
    def _validate(self) -> None:
        net, sc, c = self.network, self.scenario, self.config
        self.starts = net.start_junctions(c.pursuer_start, c.evader_start)
        """Where pursuers and evaders start, and how far a default corner moved."""
        self._p_start = self._start_slots(self.starts.pursuer, sc.n_pursuers, "pursuer", set())
        taken = {(e, lane) for e, lane, _ in self._p_start}
        self._e_start = self._start_slots(self.starts.evader, sc.n_evaders, "evader", taken)
        cap = net.capacity()
        if self.n_background > cap:
            raise ConfigError(
                f"{self.n_background} background vehicles exceed what {net.path.name} can hold "
                f"(about {cap} vehicles bumper to bumper)"
            )

    def _start_slots(
        self, corner: str, count: int, role: str, taken: set[tuple[int, int | None]]
    ) -> list[tuple[int, int | None, float]]:
        """(edge, lane or None for SUMO's first, front position) for each vehicle starting
        at ``corner``: spread over the corner's outgoing edges, 8 m apart, the first one
        farthest ahead. Where those edges cannot hold them so (short edges at an imported
        network's border), see :meth:`_crowded_slots`."""
        outs = self.network.edges_leaving(corner)
        space = self.config.vehicle_length + self.config.min_gap + 0.5
        per_edge = [len(range(i, count, len(outs))) for i in range(len(outs))]
        result: list[tuple[int, int | None, float]] = []
        filled = [0] * len(outs)
        for k in range(count):
            i = k % len(outs)
            e = outs[i]
            j = filled[i]
            filled[i] += 1
            pos = self.config.vehicle_length + 1.0 + space * (per_edge[i] - 1 - j)
            if pos > self.network.edges[e].length - 1.0:
                return self._crowded_slots(corner, count, role, taken)
            result.append((e, None, pos))
        return result

    def _crowded_slots(
        self, corner: str, count: int, role: str, taken: set[tuple[int, int | None]]
    ) -> list[tuple[int, int | None, float]]:
        """Slots for a crowded start: every lane of the edges leaving the corner, then of
        the edges leaving the junctions those lead to, and so on (breadth first, up to
        ``_START_DEPTH`` junctions away), each lane filled from its front 8 m apart and
        the lanes of one ring taken in turn; lanes the other side starts on are skipped."""
        net, c = self.network, self.config
        space = c.vehicle_length + c.min_gap + 0.5
        ring, seen = [corner], {corner}
        slots: list[tuple[int, int | None, float]] = []
        for _ in range(_START_DEPTH):
            lanes: list[tuple[int, int, list[float]]] = []
            for j in ring:
                for e in net.edges_leaving(j):
                    edge = net.edges[e]
                    for li in edge.lanes:
                        sumo_lane = int(net.lanes[li].id.rsplit("_", 1)[1])
                        if (e, sumo_lane) in taken or (sumo_lane == 0 and (e, None) in taken):
                            continue
                        front = net.lanes[li].length - 1.0
                        n = int((front - c.vehicle_length - 0.5) // space) + 1
                        lanes.append((e, sumo_lane, [front - space * k for k in range(max(n, 0))]))
            for k in range(max((len(p) for _, _, p in lanes), default=0)):
                slots += [(e, ln, p[k]) for e, ln, p in lanes if k < len(p)]
            if len(slots) >= count:
                return slots[:count]
            ring = sorted({net.edges[e].to_node for j in ring for e in net.edges_leaving(j)} - seen)
            seen.update(ring)
            if not ring:
                break
        raise NetworkError(
            f"{net.path.name}: the {role} start {corner!r} cannot hold {count} vehicles, even "
            f"over the lanes of the edges leaving it and its neighbours "
            f"(--{role}-start picks another junction)"
        )

    # ---------------------------------------------------------------- SUMO
    def _sumo_args(self, sumo_seed: int) -> list[str]:
        c = self.config
        if self._warnings_file is not None:
            quiet = ["--error-log", str(self._warnings_file)]
        else:
            quiet = ["--no-warnings", "true"]
        return [
            "-n",
            str(self.network.path),
            "--step-length",
            str(c.step_length),
            "--seed",
            str(sumo_seed),
            "--no-step-log",
            "true",
            *quiet,
            "--duration-log.disable",
            "true",
            "--xml-validation",
            "never",
            "--time-to-teleport",
            str(c.time_to_teleport),
            "--ignore-route-errors",
            "true",
            "--collision.action",
            "warn",
            "--begin",
            "0",
        ]

    def _load(self, sumo_seed: int) -> None:
        global _active_world
        args = self._sumo_args(sumo_seed)
        if _active_world is not None and _active_world is not self:
            _active_world._started = False
        if not libsumo.isLoaded():
            libsumo.start([sumo_binary(), *args])
        else:
            libsumo.simulation.load(args)
        _active_world = self
        self._started = True
        c = self.config
        libsumo.vehicletype.copy("DEFAULT_VEHTYPE", AGENT_TYPE)
        libsumo.vehicletype.setMaxSpeed(AGENT_TYPE, c.v_max)
        libsumo.vehicletype.setAccel(AGENT_TYPE, c.accel)
        libsumo.vehicletype.setDecel(AGENT_TYPE, c.decel)
        libsumo.vehicletype.setSpeedDeviation(AGENT_TYPE, 0.0)
        libsumo.vehicletype.setSpeedFactor(AGENT_TYPE, 1.0)
        libsumo.vehicletype.setImperfection(AGENT_TYPE, c.driver_imperfection)
        libsumo.vehicletype.setLength(AGENT_TYPE, c.vehicle_length)
        libsumo.vehicletype.setMinGap(AGENT_TYPE, c.min_gap)

    def _sim_step(self) -> None:
        """One SUMO step. Where SUMO's warnings go to a file, the copy SUMO also prints to
        the console is dropped (stderr points at /dev/null during the C++ call only), so
        a 300-vehicle episode does not scroll over the progress bar."""
        if self._stderr is None:
            libsumo.simulationStep()
            return
        saved, null = self._stderr
        os.dup2(null, 2)
        try:
            libsumo.simulationStep()
        finally:
            os.dup2(saved, 2)

    def _drop_empty_warnings(self) -> None:
        """SUMO writes its log when it closes or reloads: an empty one is removed. The
        folder stays: worlds in other processes (``--workers``) share it, and one that
        removed it while empty broke another's SUMO start ("Could not build output
        file")."""
        path = self._warnings_file
        if path is not None and path.is_file() and path.stat().st_size == 0:
            path.unlink(missing_ok=True)

    def _finish_warnings(self) -> None:
        """At an episode's end SUMO is closed, which writes its warnings out (it buffers
        them until then), and they are counted; the next reset starts SUMO afresh."""
        global _active_world
        if self._started and libsumo.isLoaded():
            libsumo.close()
        self._started = False
        if _active_world is self:
            _active_world = None
        path = self._warnings_file
        self._sumo_warnings = 0
        if path is not None and path.is_file():
            with path.open(encoding="utf-8", errors="replace") as fh:
                self._sumo_warnings = sum(1 for line in fh if line.startswith("Warning:"))
        self._drop_empty_warnings()

    def close(self) -> None:
        global _active_world
        if self._started and libsumo.isLoaded():
            libsumo.close()
        self._started = False
        self._drop_empty_warnings()
        if _active_world is self:
            _active_world = None

    def __enter__(self) -> PursuitWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ episode
    def set_capture_distance(self, d_min: float | None) -> None:
        """Capture within ``d_min`` metres from the next step on (a training curriculum:
        TD3-DMAP); None restores ``SimConfig.capture_distance``."""
        self._capture_override = None if d_min is None else float(d_min)

    def reset(self, seed: int) -> StepFrame:
        """Start a new episode; every random choice derives from ``seed``."""
        t0 = time.perf_counter()
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
        previous = self._warnings_file
        if self.warnings_dir is not None:
            self.warnings_dir.mkdir(parents=True, exist_ok=True)
            self._warnings_file = self.warnings_dir / f"seed-{int(seed)}.log"
        self._load(int(self._rng.integers(0, 2**31 - 1)))
        if previous is not None and previous != self._warnings_file:
            if previous.is_file() and previous.stat().st_size == 0:
                previous.unlink()  # (its folder holds this episode's log now)
        net, sc, c = self.network, self.scenario, self.config
        n_main = len(self._main_edges)
        k = max(1, round(c.congested_fraction * n_main)) if c.congested_fraction > 0 else 0
        self.congested_edges = np.sort(self._rng.choice(self._main_edges, size=k, replace=False))
        self._bg_ids: list[str] = [f"bg{i}" for i in range(self.n_background)]
        self._bg_route_len: dict[str, int] = {}
        self._bg_serial = 0
        self._bg_pending: set[str] = set()
        self._bg_unjams = 0
        for vid in self._bg_ids:
            self._insert_background(vid, depart_pos="random_free")
        self._bg_set = set(self._bg_ids)
        self._bg_sorted = sorted(self._bg_ids)  # background_xy rows come in ID order
        self._congested_list: list[int] = self.congested_edges.tolist()
        self._agent_index: dict[str, int] = {}
        self._prepare_lane_counts()
        self._step = 0
        self._teleports = 0
        self._agent_teleports = 0
        self._bv_raw = np.zeros(net.n_lanes, np.int64)
        for _ in range(c.warmup_steps):
            self._sim_step()
            self._step += 1
            self._count_lanes()
            self._maintain_background()
        # agents
        self._p_ids = [f"p{i}" for i in range(sc.n_pursuers)]
        self._e_ids = [f"e{i}" for i in range(sc.n_evaders)]
        self._prev_edge = [-1] * (sc.n_pursuers + sc.n_evaders)
        self._cur_edge = [-1] * (sc.n_pursuers + sc.n_evaders)
        self._frame = None
        self._planned: list[list[int]] = [[] for _ in range(sc.n_pursuers + sc.n_evaders)]
        agent_ids = self._p_ids + self._e_ids
        self._agent_ids = agent_ids
        self._agent_index = {v: i for i, v in enumerate(agent_ids)}
        self._agent_reinserted = 0
        self._captured = np.zeros(sc.n_evaders, dtype=bool)
        for i, (vid, (e, lane, pos)) in enumerate(
            zip(agent_ids, self._p_start + self._e_start, strict=True)
        ):
            self._cur_edge[i] = e
            if i >= sc.n_pursuers:
                self._planned[i] = self._random_walk(e)
            else:
                self._planned[i] = self._lookahead(e, int(net.turn_edge[e, STRAIGHT]))
            rid = f"r_{vid}"
            libsumo.route.add(rid, [net.edges[x].id for x in self._planned[i]])
            libsumo.vehicle.add(
                vid,
                rid,
                typeID=AGENT_TYPE,
                depart="now",
                departPos=f"{pos:.2f}",
                departSpeed="0",
                departLane="first" if lane is None else str(lane),
            )
            libsumo.vehicle.subscribe(vid, _AGENT_VARS)
        self._on_internal = [False] * len(agent_ids)
        # an insertion waits for a gap in the corner's traffic: usually 1-2 s, rarely
        # more than 30 s on a busy map (it happened about once in 150 grid3x3 resets)
        for _ in range(INSERT_WAIT_STEPS):
            self._sim_step()
            self._step += 1
            self._count_lanes()
            self._maintain_background()
            res = libsumo.vehicle.getAllSubscriptionResults()
            if all(v in res and res[v][tc.VAR_LANE_ID] for v in agent_ids):
                break
        else:
            missing = [v for v in agent_ids if v not in res or not res[v][tc.VAR_LANE_ID]]
            raise NetworkError(
                f"{net.path.name}: could not insert {', '.join(missing)} at the start corners "
                f"within {INSERT_WAIT_STEPS} steps"
            )
        self._step = 0
        self._step_time = float(libsumo.simulation.getTime())
        self._captures: list[Capture] = []
        self._p_still = [0] * sc.n_pursuers
        self._e_still = [0] * sc.n_evaders
        self._collisions = 0
        self._agent_collisions = 0
        self._bg_unjams = 0  # the episode counts from step 0, not from the warm-up
        self._sumo_warnings = 0
        self._reward_sum = np.zeros(sc.n_pursuers, dtype=np.float64)
        self._t_start = t0
        frame = self._observe(
            res,
            actions=np.full(sc.n_pursuers, -1, np.int8),
            targets=np.full(sc.n_pursuers, NO_TARGET, np.int8),
            rewards=np.zeros(sc.n_pursuers, np.float32),
            captures=(),
        )
        self._frame = frame
        self._xy_lists = (frame.pursuer_xy.tolist(), frame.evader_xy.tolist())
        return frame

    def _prepare_lane_counts(self) -> None:
        """The SUMO lanes whose vehicles are counted and the normal lane each counts toward:
        every normal lane itself, every junction-internal lane the lane it leads into."""
        present = set(libsumo.lane.getIDList())
        pairs = [(x, i) for x, i in self._lane_of.items() if x in present]
        self._count_ids: list[str] = [x for x, _ in pairs]
        self._count_target = np.array([i for _, i in pairs], np.intp)

    def _count_lanes(self) -> None:
        """Vehicles of every kind per normal lane (``_bv_raw``), one getter call per lane."""
        ids = self._count_ids
        counts = np.fromiter(map(libsumo.lane.getLastStepVehicleNumber, ids), np.float64, len(ids))
        self._bv_raw = np.bincount(
            self._count_target, weights=counts, minlength=self.network.n_lanes
        ).astype(np.int64)

    def _random_edge(self) -> int:
        """An edge of the main component, chosen with probability proportional to lane length."""
        i = bisect.bisect_right(self._edge_cdf, self._rng.random())
        return self._main_edge_list[min(i, len(self._main_edge_list) - 1)]

    def _destination(self, load: list[float] | None) -> int:
        """A background vehicle's next destination edge (congestion attraction first).

        ``load`` holds the current load of each designated congested edge, in order;
        each attracts the vehicle with the probability ``congestion_attraction`` gives
        for that load (one uniform draw per congested edge, all drawn at once)."""
        if load is not None and self._congested_list:
            draws = self._rng.random(len(self._congested_list)).tolist()
            attraction = self.config.congestion_attraction
            for e, n, u in zip(self._congested_list, load, draws, strict=True):
                prob = next((p for bound, p in attraction if n <= bound), 0.0)
                if u < prob:
                    return e
        return self._random_edge()

    def _insert_background(self, vid: str, *, depart_pos: str) -> None:
        net = self.network
        for _ in range(20):
            start = self._random_edge()
            dest = self._random_edge()
            route = libsumo.simulation.findRoute(net.edges[start].id, net.edges[dest].id).edges
            if len(route) >= 1:
                break
        self._bg_serial += 1
        rid = f"rb{self._bg_serial}"
        libsumo.route.add(rid, list(route))
        libsumo.vehicle.add(
            vid, rid, depart="now", departPos=depart_pos, departSpeed="0", departLane="best"
        )
        self._bg_route_len[vid] = len(route)

    def _maintain_background(self) -> None:
        """Re-route background vehicles near their route's end; re-insert any that left;
        take background vehicles out of jams.

        Route indices are polled every ``_REROUTE_EVERY`` steps, and a vehicle is given a
        new destination once it is on its last two edges, so it rarely arrives between
        polls; one that does is re-inserted at once. At the same polls, a background
        vehicle that has stood still for ``SimConfig.background_jam_time`` seconds or more
        is removed and re-inserted at once at a random free place (counted in
        ``background_unjams``): the gridlock policy, which keeps a jam from deciding an
        episode without ever moving a pursuer or an evader."""
        arrived = libsumo.simulation.getArrivedIDList()
        pending = self._bg_pending
        if pending:
            gone = set(arrived)
            for vid in sorted(pending):
                if vid not in gone:
                    self._insert_background(vid, depart_pos="random_free")
            pending.clear()
        if self._step % _REROUTE_EVERY == 0:
            # vehicles that arrived in this step are gone from SUMO until re-inserted below
            gone = set(arrived)
            ids = [v for v in self._bg_ids if v not in gone] if gone else self._bg_ids
            try:
                indices = list(map(libsumo.vehicle.getRouteIndex, ids))
            except libsumo.TraCIException:
                indices = [self._route_index(v) for v in ids]
            route_len = self._bg_route_len
            # on its last two edges (a negative index: not yet departed)
            due = [v for v, i in zip(ids, indices, strict=True) if 0 <= i and route_len[v] - 2 <= i]
            load = self._edge_load()[self.congested_edges].tolist() if due else None
            edges = self.network.edges
            for vid in due:
                try:
                    libsumo.vehicle.changeTarget(vid, edges[self._destination(load)].id)
                    route_len[vid] = len(libsumo.vehicle.getRoute(vid))
                except libsumo.TraCIException:
                    continue
            jam = self.config.background_jam_time
            if jam > 0:
                try:
                    waits = list(map(libsumo.vehicle.getWaitingTime, ids))
                except libsumo.TraCIException:
                    waits = [self._waiting_time(v) for v in ids]
                for vid, wait in zip(ids, waits, strict=True):
                    if wait >= jam:
                        try:
                            libsumo.vehicle.remove(vid)
                        except libsumo.TraCIException:
                            continue
                        self._bg_unjams += 1
                        try:
                            self._insert_background(vid, depart_pos="random_free")
                        except libsumo.TraCIException:
                            pending.add(vid)
        for vid in arrived:
            if vid in self._bg_set:
                self._insert_background(vid, depart_pos="random_free")
            elif vid in self._agent_index:
                self._reinsert_agent(vid)

    @staticmethod
    def _waiting_time(vid: str) -> float:
        """Seconds the vehicle has stood still; 0 while it is not driving (or unknown)."""
        try:
            return libsumo.vehicle.getWaitingTime(vid)
        except libsumo.TraCIException:
            return 0.0

    @staticmethod
    def _route_index(vid: str) -> int:
        """The vehicle's index on its route; -1 while it is not driving (or unknown)."""
        try:
            return libsumo.vehicle.getRouteIndex(vid)
        except libsumo.TraCIException:
            return -1

    def _reinsert_agent(self, vid: str) -> None:
        """An agent that left the network (a teleport past its route's end) comes back at
        the start of the last edge SUMO had planned for it; counted as an agent teleport."""
        i = self._agent_index[vid]
        if i >= self.scenario.n_pursuers and self._captured[i - self.scenario.n_pursuers]:
            return
        plan = self._planned[i] or [int(self._cur_edge[i])]
        e = plan[-1]
        self._cur_edge[i] = e
        self._prev_edge[i] = -1
        self._on_internal[i] = False
        if i >= self.scenario.n_pursuers:
            self._planned[i] = self._random_walk(e)
        else:
            self._planned[i] = self._lookahead(e, int(self.network.turn_edge[e, STRAIGHT]))
        self._bg_serial += 1
        rid = f"ra{self._bg_serial}"
        libsumo.route.add(rid, [self.network.edges[x].id for x in self._planned[i]])
        libsumo.vehicle.add(
            vid,
            rid,
            typeID=AGENT_TYPE,
            depart="now",
            departPos="base",
            departSpeed="0",
            departLane="best",
        )
        libsumo.vehicle.subscribe(vid, _AGENT_VARS)
        self._agent_reinserted += 1
        log.info(
            "agent %s left the network after a teleport; re-inserted on %s",
            vid,
            self.network.edges[e].id,
        )

    def _edge_load(self) -> np.ndarray:
        """Vehicles per edge now (all kinds; the attraction rule looks at lane fill)."""
        return np.bincount(self._lane_edge, weights=self._bv_raw, minlength=self.network.n_edges)

    # -------------------------------------------------------------- helpers
    def _lookahead(self, cur: int, nxt: int) -> list[int]:
        path = [cur, nxt]
        for _ in range(_LOOKAHEAD):
            path.append(int(self.network.turn_edge[path[-1], STRAIGHT]))
        return path

    def _random_walk(self, cur: int, length: int = 4) -> list[int]:
        path = [cur]
        for _ in range(length):
            succ = self.network.successors(path[-1])
            path.append(int(succ[int(self._rng.integers(len(succ)))]))
        return path

    def _set_route(self, idx: int, vid: str, path: list[int]) -> None:
        net = self.network
        edges = [net.edges[x].id for x in path]
        if self._on_internal[idx] and self._prev_edge[idx] >= 0:
            edges = [net.edges[self._prev_edge[idx]].id, *edges]
        try:
            libsumo.vehicle.setRoute(vid, edges)
            self._planned[idx] = path
        except libsumo.TraCIException as exc:
            log.debug("route %s for %s refused: %s", edges, vid, exc)

    # ----------------------------------------------------------------- step
    def step(self, actions: np.ndarray, targets: np.ndarray) -> StepFrame:
        """Apply one decision per pursuer and advance the world by one step."""
        if self._frame is None:
            raise RuntimeError("reset() must be called before step()")
        if self._frame.terminated or self._frame.truncated:
            raise RuntimeError("the episode is over; call reset()")
        if _active_world is not self:
            raise RuntimeError(
                "another PursuitWorld has reset the simulation in this process "
                "(libsumo runs one simulation per process; use worker processes)"
            )
        sc, c = self.scenario, self.config
        act_list = np.asarray(actions, dtype=np.int64).reshape(sc.n_pursuers).tolist()
        if any(a < 0 or a > 2 for a in act_list):
            raise ValueError(f"actions must lie in {{0, 1, 2}}, got {act_list}")
        captured = self._captured.tolist()
        tgt_list = [
            t if 0 <= t < sc.n_evaders and not captured[t] else NO_TARGET
            for t in np.asarray(targets, dtype=np.int64).reshape(sc.n_pursuers).tolist()
        ]
        actions = np.array(act_list, np.int8)
        # pursuers: route [current, chosen next, look-ahead]
        turn = self._turn
        for n, (vid, a) in enumerate(zip(self._p_ids, act_list, strict=True)):
            cur = self._cur_edge[n]
            nxt = turn[cur][a]
            if nxt < 0:
                continue
            plan = self._planned[n]
            if len(plan) < 2 or plan[0] != cur or plan[1] != nxt:
                self._set_route(n, vid, self._lookahead(cur, nxt))
        # evaders: keep a random walk ahead
        for m, vid in enumerate(self._e_ids):
            if self._captured[m]:
                continue
            i = sc.n_pursuers + m
            cur = self._cur_edge[i]
            plan = self._planned[i]
            if not plan or plan[0] != cur:
                if cur in plan:
                    plan = plan[plan.index(cur) :]
                    plan = plan + self._random_walk(plan[-1], 4 - len(plan) + 1)[1:]
                else:
                    plan = self._random_walk(cur)
                self._set_route(i, vid, plan)
        prev = self._frame
        self._sim_step()
        self._step += 1
        self._step_time += c.step_length
        self._count_lanes()
        self._maintain_background()
        res = libsumo.vehicle.getAllSubscriptionResults()
        teleporting = libsumo.simulation.getStartingTeleportIDList()
        self._teleports += len(teleporting)
        agent_tp = sum(1 for v in teleporting if v in self._agent_index)
        self._agent_teleports += agent_tp
        if libsumo.simulation.getCollidingVehiclesNumber():
            agents = self._agent_index
            for col in libsumo.simulation.getCollisions():
                self._collisions += 1
                self._agent_collisions += col.collider in agents or col.victim in agents

        frame = self._observe(
            res,
            actions=actions,
            targets=np.array(tgt_list, np.int8),
            rewards=np.zeros(sc.n_pursuers, np.float32),
            captures=(),
        )
        # captures and rewards on the frames' float32 positions as Python floats: the
        # arrays are tiny, and the common no-capture case stays out of numpy
        p_prev, e_prev = self._xy_lists
        p_now, e_now = frame.pursuer_xy.tolist(), frame.evader_xy.tolist()
        self._xy_lists = (p_now, e_now)
        hit = capture_matrix(
            c.capture_rule,
            d_min=c.capture_distance if self._capture_override is None else self._capture_override,
            length=c.vehicle_length,
            p_prev=p_prev,
            p_ang_prev=prev.pursuer_angle,
            p_now=p_now,
            p_ang_now=frame.pursuer_angle,
            e_prev=e_prev,
            e_ang_prev=prev.evader_angle,
            e_now=e_now,
            e_ang_now=frame.evader_angle,
        )
        captured_now = [False] * sc.n_evaders
        capture_list: list[Capture] = []
        if hit.any():
            for m in range(sc.n_evaders):
                capturers = np.flatnonzero(hit[:, m]).tolist()
                if capturers and not captured[m]:
                    captured_now[m] = True
                    capture_list.append(
                        Capture(step=self._step, evader=m, capturers=tuple(capturers))
                    )
        captures = tuple(capture_list)
        # rewards (eq. 14)
        safe_t = [max(t, 0) for t in tgt_list]
        d_prev = _target_distances(p_prev, e_prev, safe_t)
        d_now = _target_distances(p_now, e_now, safe_t)
        rewards = np.array(
            reward.pursuit_rewards(
                step=self._step,
                targets=tgt_list,
                captured_now=captured_now,
                d_prev=d_prev,
                d_now=d_now,
                capture_reward=c.capture_reward,
                time_penalty=c.time_penalty,
                distance_gain=c.distance_gain,
            ),
            np.float32,
        )
        for m in (m for m, now in enumerate(captured_now) if now):
            self._captured[m] = True
            try:
                # a removed vehicle's subscription must go first, or SUMO's next step fails
                libsumo.vehicle.unsubscribe(self._e_ids[m])
                libsumo.vehicle.remove(self._e_ids[m])
            except libsumo.TraCIException:
                pass
        self._captures.extend(captures)
        self._reward_sum += rewards
        frame.pursuer_reward = rewards
        frame.pursuer_distance = np.array(
            [d if t >= 0 else math.nan for d, t in zip(d_now, tgt_list, strict=True)], np.float32
        )
        if captures:
            frame.evader_captured = self._captured.copy()
        frame.captures = captures
        frame.teleports = len(teleporting)
        frame.agent_teleports = agent_tp
        for n, v in enumerate(frame.pursuer_speed.tolist()):
            if v < _STILL_SPEED:
                self._p_still[n] += 1
        for m, v in enumerate(frame.evader_speed.tolist()):
            if v < _STILL_SPEED and not captured[m]:
                self._e_still[m] += 1
        frame.terminated = all(was or now for was, now in zip(captured, captured_now, strict=True))
        frame.truncated = (not frame.terminated) and self._step >= c.max_steps
        self._frame = frame
        if (frame.terminated or frame.truncated) and self._warnings_file is not None:
            self._finish_warnings()
        return frame

    def _observe(
        self,
        res: dict[str, dict[int, Any]],
        *,
        actions: np.ndarray,
        targets: np.ndarray,
        rewards: np.ndarray,
        captures: tuple[Capture, ...],
    ) -> StepFrame:
        sc = self.scenario
        n = sc.n_pursuers
        prev = self._frame
        lanes: list[int] = []
        rows: list[tuple[float, float, float, float, float]] = []  # pos, x, y, speed, angle
        # BV_t: every vehicle on each lane, less the pursuers and evaders on it
        bv_all = self._bv_raw.copy()
        lane_of, lane_edge, cur_edge = self._lane_of, self._lane_edge_list, self._cur_edge
        for i, vid in enumerate(self._agent_ids):
            r = res.get(vid)
            lane_id = r[tc.VAR_LANE_ID] if r is not None else ""
            if not lane_id:
                # captured, not yet departed, or teleporting: keep the last state, speed 0
                if prev is None:
                    lanes.append(-1)
                    rows.append((0.0, 0.0, 0.0, 0.0, 0.0))
                else:
                    lanes.append(int(self._last_lane[i]))
                    rows.append((*self._last_row[i][:3], 0.0, self._last_row[i][4]))
                continue
            assert r is not None  # a lane id came from it
            li = lane_of.get(lane_id, -1)
            internal = lane_id[0] == ":"
            x, y = r[tc.VAR_POSITION]
            lanes.append(li)
            rows.append(
                (
                    0.0 if internal else r[tc.VAR_LANEPOSITION],
                    x,
                    y,
                    r[tc.VAR_SPEED],
                    r[tc.VAR_ANGLE],
                )
            )
            if li >= 0:
                bv_all[li] -= 1
                edge = lane_edge[li]
                if edge != cur_edge[i]:
                    self._prev_edge[i] = cur_edge[i]
                    cur_edge[i] = edge
            self._on_internal[i] = internal
        self._last_lane: list[int] = lanes
        self._last_row: list[tuple[float, float, float, float, float]] = rows
        lane = np.array(lanes, np.int32)
        arr = np.array(rows, np.float32)
        bv = np.minimum(np.maximum(bv_all, 0), _INT16_MAX).astype(np.int16)
        bg_xy = None
        if self.config.detail == "full":
            positions = map(libsumo.vehicle.getPosition, self._bg_sorted)
            xy_flat = itertools.chain.from_iterable(positions)
            pts = np.fromiter(xy_flat, np.float32, 2 * len(self._bg_sorted)).reshape(-1, 2)
            bg_xy = pts[pts[:, 0] > -1e9]  # drop vehicles still waiting for insertion
        xy = arr[:, 1:3]
        return StepFrame(
            step=self._step,
            sim_time=float(self._step_time),
            pursuer_lane=lane[:n],
            pursuer_pos=arr[:n, 0].copy(),
            pursuer_xy=xy[:n].copy(),
            pursuer_speed=arr[:n, 3].copy(),
            pursuer_angle=arr[:n, 4].copy(),
            pursuer_action=actions,
            pursuer_reward=rewards,
            pursuer_target=targets,
            pursuer_distance=np.full(n, np.nan, np.float32),
            evader_lane=lane[n:],
            evader_pos=arr[n:, 0].copy(),
            evader_xy=xy[n:].copy(),
            evader_speed=arr[n:, 3].copy(),
            evader_angle=arr[n:, 4].copy(),
            evader_captured=self._captured.copy(),
            bv=bv,
            background_xy=bg_xy,
            captures=captures,
        )

    # -------------------------------------------------------------- access
    @property
    def frame(self) -> StepFrame:
        if self._frame is None:
            raise RuntimeError("reset() has not been called")
        return self._frame

    def summary(self) -> EpisodeSummary:
        f = self.frame
        return EpisodeSummary(
            steps=f.step,
            success=bool(f.terminated),
            captures=list(self._captures),
            reward_per_agent=self._reward_sum.astype(np.float32),
            teleports=self._teleports,
            agent_teleports=self._agent_teleports,
            wall_time_s=time.perf_counter() - self._t_start,
            pursuer_still_steps=np.array(self._p_still, np.int32),
            evader_still_steps=np.array(self._e_still, np.int32),
            collisions=self._collisions,
            agent_collisions=self._agent_collisions,
            background_unjams=self._bg_unjams,
            sumo_warnings=self._sumo_warnings,
        )
