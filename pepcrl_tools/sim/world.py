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
        for vid in self._bg_ids:
            libsumo.vehicle.subscribe(vid, self._bg_vars())
        self._teleports = 0
        self._agent_teleports = 0
        for _ in range(c.warmup_steps):
            libsumo.simulationStep()
            self._maintain_background(libsumo.vehicle.getAllSubscriptionResults())
        # agents
        self._p_ids = [f"p{i}" for i in range(sc.n_pursuers)]
        self._e_ids = [f"e{i}" for i in range(sc.n_evaders)]
        self._prev_edge = np.full(sc.n_pursuers + sc.n_evaders, -1, np.int32)
        self._cur_edge = np.full(sc.n_pursuers + sc.n_evaders, -1, np.int32)
        self._planned: list[list[int]] = [[] for _ in range(sc.n_pursuers + sc.n_evaders)]
        agent_ids = self._p_ids + self._e_ids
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
        self._on_internal = np.zeros(len(agent_ids), dtype=bool)
        for _ in range(30):
            libsumo.simulationStep()
            res = libsumo.vehicle.getAllSubscriptionResults()
            self._maintain_background(res)
            if all(v in res for v in agent_ids):
                break
        else:
            missing = [v for v in agent_ids if v not in res]
            raise NetworkError(
                f"{net.path.name}: could not insert {missing} at the start corners within 30 s"
            )
        self._step = 0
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

    def _bg_vars(self) -> tuple[int, ...]:
        v = (tc.VAR_LANE_ID, tc.VAR_ROUTE_INDEX)
        return (*v, tc.VAR_POSITION) if self.config.detail == "full" else v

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

    def _maintain_background(self, res: dict[str, dict[int, Any]]) -> None:
        """Re-route background vehicles on their last edge; re-insert any that left."""
        load: np.ndarray | None = None
        for vid in self._bg_ids:
            r = res.get(vid)
            if r is None:
                continue
            if r[tc.VAR_ROUTE_INDEX] >= self._bg_route_len[vid] - 1:
                if load is None:
                    load = self._edge_load(res)
                dest = self._destination(load)
                try:
                    libsumo.vehicle.changeTarget(vid, self.network.edges[dest].id)
                    self._bg_route_len[vid] = len(libsumo.vehicle.getRoute(vid))
                except libsumo.TraCIException:
                    continue
        for vid in libsumo.simulation.getArrivedIDList():
            if vid in self._bg_set:
                self._insert_background(vid, depart_pos="random_free")
                libsumo.vehicle.subscribe(vid, self._bg_vars())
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

    def _edge_load(self, res: dict[str, dict[int, Any]]) -> np.ndarray:
        load = np.zeros(self.network.n_edges, np.int32)
        lane_of = self._lane_of
        for vid in self._bg_ids:
            r = res.get(vid)
            if r is not None:
                li = lane_of.get(r[tc.VAR_LANE_ID])
                if li is not None:
                    load[self._lane_edge[li]] += 1
        return load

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
        sc, net, c = self.scenario, self.network, self.config
        actions = np.asarray(actions, dtype=np.int64).reshape(sc.n_pursuers)
        targets = np.asarray(targets, dtype=np.int64).reshape(sc.n_pursuers)
        if ((actions < 0) | (actions > 2)).any():
            raise ValueError(f"actions must lie in {{0, 1, 2}}, got {actions.tolist()}")
        targets = np.where((targets >= 0) & (targets < sc.n_evaders), targets, NO_TARGET)
        targets = np.where(targets >= 0, np.where(self._captured[np.clip(targets, 0, None)],
                                                  NO_TARGET, targets), NO_TARGET)
        # pursuers: route [current, chosen next, look-ahead]
        for n, vid in enumerate(self._p_ids):
            cur = int(self._cur_edge[n])
            nxt = int(net.turn_edge[cur, actions[n]])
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
            cur = int(self._cur_edge[i])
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
        res = libsumo.vehicle.getAllSubscriptionResults()
        teleporting = libsumo.simulation.getStartingTeleportIDList()
        self._teleports += len(teleporting)
        agent_tp = sum(1 for v in teleporting if v[0] in "pe" and v[1:].isdigit())
        self._agent_teleports += agent_tp
        self._maintain_background(res)
        self._step += 1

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
        n_agents = sc.n_pursuers + sc.n_evaders
        lane = np.zeros(n_agents, np.int32)
        pos = np.zeros(n_agents, np.float32)
        xy = np.zeros((n_agents, 2), np.float32)
        speed = np.zeros(n_agents, np.float32)
        angle = np.zeros(n_agents, np.float32)
        prev = self._frame
        for i, vid in enumerate(self._p_ids + self._e_ids):
            r = res.get(vid)
            if r is None:
                # captured evaders (or a vehicle SUMO is teleporting) keep their last state
                if prev is not None:
                    src = (prev.pursuer_lane, prev.pursuer_pos, prev.pursuer_xy, prev.pursuer_speed,
                           prev.pursuer_angle) if i < sc.n_pursuers else (
                           prev.evader_lane, prev.evader_pos, prev.evader_xy, prev.evader_speed,
                           prev.evader_angle)  # fmt: skip
                    j = i if i < sc.n_pursuers else i - sc.n_pursuers
                    lane[i], pos[i], xy[i], angle[i] = src[0][j], src[1][j], src[2][j], src[4][j]
                continue
            lane_id = r[tc.VAR_LANE_ID]
            li = self._lane_of.get(lane_id, -1)
            internal = lane_id.startswith(":")
            lane[i] = li
            pos[i] = 0.0 if internal else r[tc.VAR_LANEPOSITION]
            xy[i] = r[tc.VAR_POSITION]
            speed[i] = r[tc.VAR_SPEED]
            angle[i] = r[tc.VAR_ANGLE]
            if li >= 0:
                edge = int(self._lane_edge[li])
                if edge != self._cur_edge[i]:
                    self._prev_edge[i] = self._cur_edge[i]
                    self._cur_edge[i] = edge
            self._on_internal[i] = internal
        bv = np.zeros(self.network.n_lanes, np.int16)
        bg_xy = None
        lane_of = self._lane_of
        idx = [lane_of.get(r[tc.VAR_LANE_ID], -1) for v in self._bg_ids if (r := res.get(v)) is not None]
        if idx:
            arr = np.asarray(idx, np.int64)
            arr = arr[arr >= 0]
            bv = np.bincount(arr, minlength=self.network.n_lanes).astype(np.int16)
        if self.config.detail == "full":
            pts = [r[tc.VAR_POSITION] for v in self._bg_ids if (r := res.get(v)) is not None]
            bg_xy = np.asarray(pts, np.float32).reshape(-1, 2)
        n = sc.n_pursuers
        return StepFrame(
            step=self._step,
            sim_time=float(libsumo.simulation.getTime()),
            pursuer_lane=lane[:n],
            pursuer_pos=pos[:n],
            pursuer_xy=xy[:n],
            pursuer_speed=speed[:n],
            pursuer_angle=angle[:n],
            pursuer_action=actions,
            pursuer_reward=rewards,
            pursuer_target=targets,
            pursuer_distance=np.full(n, np.nan, np.float32),
            evader_lane=lane[n:],
            evader_pos=pos[n:],
            evader_xy=xy[n:],
            evader_speed=speed[n:],
            evader_angle=angle[n:],
            evader_captured=self._captured.copy() if hasattr(self, "_captured") else np.zeros(sc.n_evaders, bool),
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
        return self._cur_edge[: self.scenario.n_pursuers].copy()

    @property
    def evader_edges(self) -> np.ndarray:
        return self._cur_edge[self.scenario.n_pursuers :].copy()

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
