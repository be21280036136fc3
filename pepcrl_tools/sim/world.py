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
  counts toward the lane it leads into.
* **Teleports** (SUMO's jam resolution) are counted per step; those of
  pursuers or evaders are counted separately.
"""

from __future__ import annotations

import logging
import operator
import time
from typing import Any

import libsumo
import numpy as np
from libsumo import constants as tc

from pepcrl_tools.sim.capture import capture_matrix
from pepcrl_tools.sim.config import ConfigError, Scenario, SimConfig
from pepcrl_tools.sim.network import STRAIGHT, NetworkError, RoadNetwork
from pepcrl_tools.sim.reward import pursuit_rewards
from pepcrl_tools.sim.types import NO_TARGET, Capture, EpisodeSummary, StepFrame

log = logging.getLogger(__name__)

AGENT_TYPE = "pursuit_agent"
_AGENT_VARS = (
    tc.VAR_ROAD_ID,
    tc.VAR_LANE_ID,
    tc.VAR_LANEPOSITION,
    tc.VAR_POSITION,
    tc.VAR_SPEED,
    tc.VAR_ANGLE,
)
_LOOKAHEAD = 2
_BG_VARS = (tc.VAR_POSITION,)
_REROUTE_EVERY = 5
_INT16_MAX = 32767
_COUNT = operator.itemgetter(tc.LAST_STEP_VEHICLE_NUMBER)
_POSITION = operator.itemgetter(tc.VAR_POSITION)

_active_world: PursuitWorld | None = None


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
    ) -> None:
        self.network = network
        self.scenario = scenario
        self.config = config or SimConfig()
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
        self._edge_weights = weights / weights.sum()
        self._started = False
        self._rng = np.random.default_rng(0)
        self._frame: StepFrame | None = None

    # --------------------------------------------------------------- checks
    def _validate(self) -> None:
        net, sc = self.network, self.scenario
        p_corner, e_corner = net.check_corners_connected()
        self._p_start = self._start_slots(p_corner, sc.n_pursuers, "pursuer")
        self._e_start = self._start_slots(e_corner, sc.n_evaders, "evader")
        cap = net.capacity()
        if self.n_background > cap:
            raise ConfigError(
                f"{self.n_background} background vehicles exceed what {net.path.name} can hold "
                f"(about {cap} vehicles bumper to bumper)"
            )

    def _start_slots(self, corner: str, count: int, role: str) -> list[tuple[int, float]]:
        """(edge, front position) for each vehicle starting at ``corner``: spread over the
        corner's outgoing edges, 8 m apart, the first one farthest ahead."""
        outs = self.network.edges_leaving(corner)
        space = self.config.vehicle_length + self.config.min_gap + 0.5
        per_edge = [len(range(i, count, len(outs))) for i in range(len(outs))]
        result: list[tuple[int, float]] = []
        filled = [0] * len(outs)
        for k in range(count):
            i = k % len(outs)
            e = outs[i]
            j = filled[i]
            filled[i] += 1
            pos = self.config.vehicle_length + 1.0 + space * (per_edge[i] - 1 - j)
            if pos > self.network.edges[e].length - 1.0:
                raise NetworkError(
                    f"{self.network.path.name}: the {role} start corner {corner!r} cannot hold "
                    f"{count} vehicles"
                )
            result.append((e, pos))
        return result

    # ---------------------------------------------------------------- SUMO
    def _sumo_args(self, sumo_seed: int) -> list[str]:
        c = self.config
        return [
            "-n", str(self.network.path),
            "--step-length", str(c.step_length),
            "--seed", str(sumo_seed),
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
            "--xml-validation", "never",
            "--time-to-teleport", str(c.time_to_teleport),
            "--ignore-route-errors", "true",
            "--collision.action", "warn",
            "--begin", "0",
        ]  # fmt: skip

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

    def close(self) -> None:
        global _active_world
        if self._started and libsumo.isLoaded():
            libsumo.close()
        self._started = False
        if _active_world is self:
            _active_world = None

    def __enter__(self) -> PursuitWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ episode
    def reset(self, seed: int) -> StepFrame:
        """Start a new episode; every random choice derives from ``seed``."""
        t0 = time.perf_counter()
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
        self._load(int(self._rng.integers(0, 2**31 - 1)))
        net, sc, c = self.network, self.scenario, self.config
        n_main = len(self._main_edges)
        k = max(1, round(c.congested_fraction * n_main)) if c.congested_fraction > 0 else 0
        self.congested_edges = np.sort(self._rng.choice(self._main_edges, size=k, replace=False))
        self._bg_ids: list[str] = [f"bg{i}" for i in range(self.n_background)]
        self._bg_route_len: dict[str, int] = {}
        self._bg_serial = 0
        for vid in self._bg_ids:
            self._insert_background(vid, depart_pos="random_free")
        self._bg_set = set(self._bg_ids)
        self._agent_index: dict[str, int] = {}
        if c.detail == "full":
            for vid in self._bg_ids:
                libsumo.vehicle.subscribe(vid, _BG_VARS)
        self._subscribe_lanes()
        self._veh_keys: tuple[str, ...] = ()
        self._step = 0
        self._teleports = 0
        self._agent_teleports = 0
        self._bv_raw = np.zeros(net.n_lanes, np.int64)
        for _ in range(c.warmup_steps):
            libsumo.simulationStep()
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
        for i, (vid, (e, pos)) in enumerate(zip(agent_ids, self._p_start + self._e_start, strict=True)):
            self._cur_edge[i] = e
            if i >= sc.n_pursuers:
                self._planned[i] = self._random_walk(e)
            else:
                self._planned[i] = self._lookahead(e, int(net.turn_edge[e, STRAIGHT]))
            rid = f"r_{vid}"
            libsumo.route.add(rid, [net.edges[x].id for x in self._planned[i]])
            libsumo.vehicle.add(
                vid, rid, typeID=AGENT_TYPE, depart="now", departPos=f"{pos:.2f}",
                departSpeed="0", departLane="first",
            )  # fmt: skip
            libsumo.vehicle.subscribe(vid, _AGENT_VARS)
        self._on_internal = [False] * len(agent_ids)
        for _ in range(30):
            libsumo.simulationStep()
            self._step += 1
            self._count_lanes()
            self._maintain_background()
            res = libsumo.vehicle.getAllSubscriptionResults()
            if all(v in res and res[v][tc.VAR_LANE_ID] for v in agent_ids):
                break
        else:
            missing = [v for v in agent_ids if v not in res]
            raise NetworkError(
                f"{net.path.name}: could not insert {missing} at the start corners within 30 s"
            )
        self._step = 0
        self._step_time = float(libsumo.simulation.getTime())
        self._captures: list[Capture] = []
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
        return frame

    def _subscribe_lanes(self) -> None:
        """Count vehicles per lane in SUMO (normal and internal lanes) by one subscription
        each; internal lanes are folded into the lane they lead into."""
        self._lane_keys: tuple[str, ...] = ()
        for x in libsumo.lane.getIDList():
            libsumo.lane.subscribe(x, (tc.LAST_STEP_VEHICLE_NUMBER,))

    def _count_lanes(self) -> None:
        """Vehicles of every kind per normal lane (``_bv_raw``), from the lane subscriptions."""
        res = libsumo.lane.getAllSubscriptionResults()
        keys = tuple(res)
        if keys != self._lane_keys:
            target = np.array([self._lane_of.get(x, -1) for x in keys], np.int64)
            self._lane_keys = keys
            self._lane_keep = target >= 0
            self._lane_keep_target = target[self._lane_keep]
        counts = np.fromiter(map(_COUNT, res.values()), np.float64, len(keys))
        self._bv_raw = np.bincount(
            self._lane_keep_target, weights=counts[self._lane_keep], minlength=self.network.n_lanes
        ).astype(np.int64)

    def _random_edge(self) -> int:
        return int(self._rng.choice(self._main_edges, p=self._edge_weights))

    def _destination(self, load: np.ndarray | None) -> int:
        """A background vehicle's next destination edge (congestion attraction first)."""
        if load is not None and len(self.congested_edges):
            for e in self.congested_edges:
                n = int(load[e])
                prob = 0.0
                for bound, p in self.config.congestion_attraction:
                    if n <= bound:
                        prob = p
                        break
                if prob > 0.0 and self._rng.random() < prob:
                    return int(e)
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
        libsumo.vehicle.add(vid, rid, depart="now", departPos=depart_pos, departSpeed="0",
                            departLane="best")  # fmt: skip
        self._bg_route_len[vid] = len(route)

    def _maintain_background(self) -> None:
        """Re-route background vehicles near their route's end; re-insert any that left.

        Route indices are polled every ``_REROUTE_EVERY`` steps, and a vehicle is given a
        new destination once it is on its last two edges, so it rarely arrives between
        polls; one that does is re-inserted at once."""
        if self._step % _REROUTE_EVERY == 0:
            load: np.ndarray | None = None
            get_index = libsumo.vehicle.getRouteIndex
            for vid in self._bg_ids:
                try:
                    idx = get_index(vid)
                except libsumo.TraCIException:
                    continue
                if idx < 0 or idx < self._bg_route_len[vid] - 2:
                    continue
                if load is None:
                    load = self._edge_load()
                try:
                    libsumo.vehicle.changeTarget(vid, self.network.edges[self._destination(load)].id)
                    self._bg_route_len[vid] = len(libsumo.vehicle.getRoute(vid))
                except libsumo.TraCIException:
                    continue
        for vid in libsumo.simulation.getArrivedIDList():
            if vid in self._bg_set:
                self._insert_background(vid, depart_pos="random_free")
                if self.config.detail == "full":
                    libsumo.vehicle.subscribe(vid, _BG_VARS)
            elif vid in self._agent_index:
                self._reinsert_agent(vid)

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
        libsumo.vehicle.add(vid, rid, typeID=AGENT_TYPE, depart="now", departPos="base",
                            departSpeed="0", departLane="best")  # fmt: skip
        libsumo.vehicle.subscribe(vid, _AGENT_VARS)
        self._agent_reinserted += 1
        log.info("agent %s left the network after a teleport; re-inserted on %s", vid,
                 self.network.edges[e].id)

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
        sc, net, c = self.scenario, self.network, self.config
        actions = np.asarray(actions, dtype=np.int64).reshape(sc.n_pursuers)
        targets = np.asarray(targets, dtype=np.int64).reshape(sc.n_pursuers)
        if ((actions < 0) | (actions > 2)).any():
            raise ValueError(f"actions must lie in {{0, 1, 2}}, got {actions.tolist()}")
        targets = np.where((targets >= 0) & (targets < sc.n_evaders), targets, NO_TARGET)
        targets = np.where(targets >= 0, np.where(self._captured[np.clip(targets, 0, None)],
                                                  NO_TARGET, targets), NO_TARGET)
        # pursuers: route [current, chosen next, look-ahead]
        turn = self._turn
        for n, (vid, a) in enumerate(zip(self._p_ids, actions.tolist(), strict=True)):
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
                    plan = plan[plan.index(cur):]
                    plan = plan + self._random_walk(plan[-1], 4 - len(plan) + 1)[1:]
                else:
                    plan = self._random_walk(cur)
                self._set_route(i, vid, plan)
        prev = self._frame
        libsumo.simulationStep()
        self._step += 1
        self._step_time += c.step_length
        self._count_lanes()
        self._maintain_background()
        res = libsumo.vehicle.getAllSubscriptionResults()
        teleporting = libsumo.simulation.getStartingTeleportIDList()
        self._teleports += len(teleporting)
        agent_tp = sum(1 for v in teleporting if v in self._agent_index)
        self._agent_teleports += agent_tp

        frame = self._observe(res, actions=actions.astype(np.int8), targets=targets.astype(np.int8),
                              rewards=np.zeros(sc.n_pursuers, np.float32), captures=())
        # captures
        alive = ~self._captured
        hit = capture_matrix(
            c.capture_rule, d_min=c.capture_distance, length=c.vehicle_length,
            p_prev=prev.pursuer_xy, p_ang_prev=prev.pursuer_angle,
            p_now=frame.pursuer_xy, p_ang_now=frame.pursuer_angle,
            e_prev=prev.evader_xy, e_ang_prev=prev.evader_angle,
            e_now=frame.evader_xy, e_ang_now=frame.evader_angle,
        )  # fmt: skip
        hit &= alive[None, :]
        captured_now = hit.any(axis=0)
        captures = tuple(
            Capture(step=self._step, evader=int(m), capturers=tuple(int(x) for x in np.flatnonzero(hit[:, m])))
            for m in np.flatnonzero(captured_now)
        )
        # rewards (eq. 14)
        safe_t = np.clip(targets, 0, None)
        d_prev = np.linalg.norm(prev.pursuer_xy - prev.evader_xy[safe_t], axis=1)
        d_now = np.linalg.norm(frame.pursuer_xy - frame.evader_xy[safe_t], axis=1)
        rewards = pursuit_rewards(
            step=self._step, targets=targets, captured_now=captured_now, d_prev=d_prev,
            d_now=d_now, capture_reward=c.capture_reward, time_penalty=c.time_penalty,
            distance_gain=c.distance_gain,
        )  # fmt: skip
        for m in np.flatnonzero(captured_now):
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
        frame.pursuer_distance = np.where(targets >= 0, d_now, np.nan).astype(np.float32)
        frame.evader_captured = self._captured.copy()
        frame.captures = captures
        frame.teleports = len(teleporting)
        frame.agent_teleports = agent_tp
        frame.terminated = bool(self._captured.all())
        frame.truncated = (not frame.terminated) and self._step >= c.max_steps
        self._frame = frame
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
        in_sim: list[bool] = []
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
                in_sim.append(False)
                continue
            li = lane_of.get(lane_id, -1)
            internal = lane_id[0] == ":"
            x, y = r[tc.VAR_POSITION]
            lanes.append(li)
            rows.append(
                (0.0 if internal else r[tc.VAR_LANEPOSITION], x, y, r[tc.VAR_SPEED], r[tc.VAR_ANGLE])
            )
            in_sim.append(True)
            if li >= 0:
                edge = lane_edge[li]
                if edge != cur_edge[i]:
                    self._prev_edge[i] = cur_edge[i]
                    cur_edge[i] = edge
            self._on_internal[i] = internal
        self._last_lane = lanes
        self._last_row = rows
        lane = np.array(lanes, np.int32)
        arr = np.array(rows, np.float32)
        # BV_t: every vehicle on each lane, less the pursuers and evaders on it
        agent_lanes = [li for li, ok in zip(lanes, in_sim, strict=True) if ok and li >= 0]
        bv_all = self._bv_raw - np.bincount(agent_lanes, minlength=self.network.n_lanes)
        bv = np.clip(bv_all, 0, _INT16_MAX).astype(np.int16)
        bg_xy = None
        if self.config.detail == "full":
            keys = tuple(res)
            if keys != self._veh_keys:
                self._veh_keys = keys
                self._veh_bg = np.array([k in self._bg_set for k in keys], dtype=bool)
            pts = np.array(list(map(_POSITION, res.values())), np.float32).reshape(-1, 2)
            pts = pts[self._veh_bg]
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

    @property
    def pursuer_edges(self) -> np.ndarray:
        """int32 (N,): each pursuer's current edge (the one an internal lane leads into)."""
        return np.array(self._cur_edge[: self.scenario.n_pursuers], np.int32)

    @property
    def evader_edges(self) -> np.ndarray:
        return np.array(self._cur_edge[self.scenario.n_pursuers :], np.int32)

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
        )
