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

The world's concerns live beside it: :mod:`~pepcrl_tools.sim.starts` (start slots),
:mod:`~pepcrl_tools.sim.sumo_setup` (SUMO's command line, the agents' type),
:mod:`~pepcrl_tools.sim.routing` (the agents' routes), :mod:`~pepcrl_tools.sim.background`
(background traffic and lane counts) and :mod:`~pepcrl_tools.sim.observe` (the frame,
captures and rewards of a step). ``PursuitWorld``, ``AGENT_TYPE``, ``sumo_binary`` and
``INSERT_WAIT_STEPS`` are still imported from here.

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
  counts toward the lane it leads into. Lane counts, the pursuers' and evaders' state
  (lane, lane position, position, speed, angle) and, at detail ``full``, background
  positions are read with one plain getter call per lane (vehicle) each step, rather
  than through subscriptions: through libsumo's bindings a subscription costs more both
  inside ``simulationStep()`` and when its results are converted to Python dicts
  (``benchmarks/libsumo_paths.py`` times every path). Where it builds, the compiled
  library of :mod:`~pepcrl_tools.sim.fastpath` makes those calls in C++, one loop per
  read; else they go through libsumo's compiled module without its Python wrapper.
  Either way the values, frames and logs are the same.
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

import logging
import math
import os
import sys
import time
from pathlib import Path

import libsumo
import numpy as np

from pepcrl_tools.sim import background, fastpath, observe, routing, starts, sumo_setup
from pepcrl_tools.sim.config import ConfigError, Scenario, SimConfig
from pepcrl_tools.sim.network import STRAIGHT, NetworkError, RoadNetwork
from pepcrl_tools.sim.sumo_setup import AGENT_TYPE, sumo_binary
from pepcrl_tools.sim.types import NO_TARGET, Capture, EpisodeSummary, StepFrame

INSERT_WAIT_STEPS = 300
"""Steps a reset waits for every pursuer and evader to be on the road."""

log = logging.getLogger(__name__)

_STILL_SPEED = 0.1
"""m/s below which a vehicle stands still (SUMO's own halting threshold)."""

_active_world: PursuitWorld | None = None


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
        self._count_ids: list[str] = []
        """The SUMO lanes counted each step (normal and junction-internal)."""
        self._count_target = np.zeros(0, np.intp)
        """The normal lane each of them counts toward."""
        self._fast: fastpath.Reads | None = None
        """The compiled reads of lane counts, agents and background vehicles (None:
        through libsumo's bindings)."""
        self._last_lane: list[int] = []
        self._last_floats = np.zeros(0, np.float32)
        """Each agent's lane and float fields (``observe.AgentReads``) in the latest frame
        (the world's own copy)."""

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

    _start_slots = starts.start_slots
    _crowded_slots = starts.crowded_slots

    # ---------------------------------------------------------------- SUMO
    def _load(self, sumo_seed: int) -> None:
        global _active_world
        args = sumo_setup.sumo_args(self, sumo_seed)
        if _active_world is not None and _active_world is not self:
            _active_world._started = False
        if not libsumo.isLoaded():
            libsumo.start([sumo_binary(), *args])
        else:
            libsumo.simulation.load(args)
        _active_world = self
        self._started = True
        sumo_setup.define_agent_type(self.config)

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
        self._bg_index: dict[str, int] = {v: i for i, v in enumerate(self._bg_ids)}
        self._bg_all = np.arange(self.n_background)
        self._bg_route_len = np.zeros(self.n_background, np.int64)
        """Each background vehicle's route length, in edges (by its index in ``_bg_ids``)."""
        self._bg_serial = 0
        self._bg_pending: set[str] = set()
        self._bg_unjams = 0
        self._bg_tick = 0
        self._bg_ask_from = np.full(self.n_background, -1.0)
        """The tick from which each background vehicle's waiting time is read again: the
        tick of its last reading plus the ticks it needs, from that reading, to reach
        the jam fuse less one step (-1, unread: read at the next poll)."""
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
        self._on_internal = [False] * len(agent_ids)
        if self._fast is not None:
            self._fast.set_agents(agent_ids)
        # an insertion waits for a gap in the corner's traffic: usually 1-2 s, rarely
        # more than 30 s on a busy map (it happened about once in 150 grid3x3 resets)
        for _ in range(INSERT_WAIT_STEPS):
            self._sim_step()
            self._step += 1
            self._count_lanes()
            self._maintain_background()
            agents = observe.read_agents(self)
            if -2 not in agents[0]:
                break
        else:
            missing = [v for v, li in zip(agent_ids, agents[0], strict=True) if li == -2]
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
        self._no_rewards = np.zeros(sc.n_pursuers, np.float32)
        self._t_start = t0
        frame = self._observe(
            agents,
            actions=np.full(sc.n_pursuers, -1, np.int8),
            targets=np.full(sc.n_pursuers, NO_TARGET, np.int8),
            rewards=np.zeros(sc.n_pursuers, np.float32),
            captures=(),
        )
        self._frame = frame
        self._xy_lists = (frame.pursuer_xy.tolist(), frame.evader_xy.tolist())
        self._last_distances: tuple[list[int], list[float]] = ([], [])
        """The targets of the last step's eq. 14 distances, and those distances."""
        return frame

    _prepare_lane_counts = background.prepare_lane_counts
    _count_lanes = background.count_lanes
    _random_edge = background.random_edge
    _destination = background.destination
    _insert_background = background.insert_background
    _maintain_background = background.maintain_background
    _edge_load = background.edge_load
    _observe = observe.observe
    _reinsert_agent = routing.reinsert_agent
    _lookahead = routing.lookahead
    _random_walk = routing.random_walk
    _set_route = routing.set_route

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
        if min(act_list) < 0 or max(act_list) > 2:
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
            if captured[m]:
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
        agents = observe.read_agents(self)
        teleporting = libsumo.simulation.getStartingTeleportIDList()
        self._teleports += len(teleporting)
        agent_tp = sum(1 for v in teleporting if v in self._agent_index) if teleporting else 0
        self._agent_teleports += agent_tp
        if libsumo.simulation.getCollidingVehiclesNumber():
            index = self._agent_index
            for col in libsumo.simulation.getCollisions():
                self._collisions += 1
                self._agent_collisions += col.collider in index or col.victim in index

        frame = self._observe(
            agents,
            actions=actions,
            targets=np.array(tgt_list, np.int8),
            rewards=self._no_rewards,  # (these two are replaced below, before the frame
            distance=self._no_rewards,  # leaves)
            captures=(),
        )
        captures, captured_now, rewards, d_now = observe.score(
            self, frame, prev, tgt_list, captured
        )
        for m in (m for m, now in enumerate(captured_now) if now):
            self._captured[m] = True
            try:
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
        frame.terminated = all(self._captured.tolist())  # (was or now, for every evader)
        frame.truncated = (not frame.terminated) and self._step >= c.max_steps
        self._frame = frame
        if (frame.terminated or frame.truncated) and self._warnings_file is not None:
            self._finish_warnings()
        return frame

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
