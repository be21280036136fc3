"""A PettingZoo ``ParallelEnv`` face over :class:`~pepcrl_tools.sim.world.PursuitWorld`.

Agents are ``pursuer_0 .. pursuer_{N-1}``; each acts with ``Discrete(3)`` (0 left,
1 straight, 2 right). Eq. 14 needs each pursuer's target: by default every pursuer
targets its nearest uncaptured evader (pass ``target_fn`` to assign targets another
way, e.g. from a learned attention). Observations are flat float32 vectors:

    [C_l of own lane (bits), own pos / lane length,
     C_l of target lane (bits), target pos / lane length,
     BV_t (L background counts), captured flags (M)]

RT (L x L) is static and given once in the reset infos (``infos[agent]["rt"]``) and as
``env.rt``, never per step. The env imports no torch.

One libsumo simulation runs per process. ``world_process`` says where an env's world
runs: ``"inline"`` in this process, ``"worker"`` in a process of its own (a spawned
child that exits with the env, or with this process), ``"auto"`` (the default) inline
unless another env or world already holds this process's simulation. So several envs
live side by side in one process (PettingZoo's ``parallel_seed_test``, an evaluation env
beside a training one, vector wrappers), and a worker world gives exactly the frames an
inline one gives for the same seed.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.targets import nearest_targets
from pepcrl_tools.sim.types import EpisodeSummary, StepFrame

WorldProcess = Literal["auto", "inline", "worker"]
_inline_envs: set[int] = set()
"""ids of the live envs whose world runs in this process."""


def _world_main(conn: Connection, args: tuple[Any, ...], parent: int) -> None:
    """A worker process holding one world: it answers (method, args) calls over ``conn``
    until told to close or its parent goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes
            import ctypes.util

            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()
    from pepcrl_tools.sim.world import PursuitWorld

    try:
        world = PursuitWorld(*args[:3], n_background=args[3])
    except Exception as exc:
        conn.send(("error", exc))
        return
    conn.send(("ok", None))
    while True:
        try:
            method, call_args = conn.recv()
        except (EOFError, OSError):
            break
        try:
            out = getattr(world, method)(*call_args)
        except Exception as exc:
            conn.send(("error", exc))
            continue
        conn.send(("ok", out))
        if method == "close":
            break
    world.close()


class _RemoteWorld:
    """The part of :class:`PursuitWorld` the env uses, run in a worker process."""

    def __init__(
        self, network: RoadNetwork, scenario: Scenario, config: SimConfig | None,
        n_background: int | None,
    ) -> None:  # fmt: skip
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_world_main,
            args=(child, (network, scenario, config, n_background), os.getpid()),
            name="pepcrl-env-world",
            daemon=True,
        )
        self._proc.start()
        child.close()
        self._closed = False
        self._answer()  # the world is built (or its error raised here)

    def _answer(self) -> Any:
        try:
            kind, value = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(1.0)
            raise RuntimeError(
                f"the env's world process ended (exit code {self._proc.exitcode})"
            ) from None
        if kind == "error":
            raise value
        return value

    def _call(self, method: str, *args: Any) -> Any:
        if self._closed:
            raise RuntimeError("the env is closed")
        self._conn.send((method, args))
        return self._answer()

    def reset(self, seed: int) -> StepFrame:
        return self._call("reset", seed)

    def step(self, actions: np.ndarray, targets: np.ndarray) -> StepFrame:
        return self._call("step", actions, targets)

    def summary(self) -> EpisodeSummary:
        return self._call("summary")

    def close(self) -> None:
        if self._closed:
            return
        with contextlib.suppress(Exception):
            self._call("close")
        self._closed = True
        self._conn.close()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(1.0)

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()


class PursuitParallelEnv(ParallelEnv):
    metadata = {"name": "pepcrl_pursuit_v0", "render_modes": []}

    def __init__(
        self,
        network: RoadNetwork,
        scenario: Scenario,
        config: SimConfig | None = None,
        *,
        n_background: int | None = None,
        target_fn: Callable[[StepFrame], np.ndarray] = nearest_targets,
        seed: int | None = None,
        world_process: WorldProcess = "auto",
    ) -> None:
        from pepcrl_tools.sim import world as world_mod

        if world_process not in ("auto", "inline", "worker"):
            raise ValueError(f"world_process {world_process!r}: expected auto, inline or worker")
        if world_process == "auto":
            busy = bool(_inline_envs) or world_mod._active_world is not None
            world_process = "worker" if busy else "inline"
        self.world_process: WorldProcess = world_process
        """Where this env's world runs: inline (this process) or worker."""
        self.world: Any
        if world_process == "worker":
            self.world = _RemoteWorld(network, scenario, config, n_background)
        else:
            self.world = world_mod.PursuitWorld(
                network, scenario, config, n_background=n_background
            )
            _inline_envs.add(id(self))
        self.network = network
        self.scenario = scenario
        self.target_fn = target_fn
        self.possible_agents = [f"pursuer_{i}" for i in range(scenario.n_pursuers)]
        self.agents: list[str] = []
        self.rt = network.rt
        self._codes = network.lane_codes()
        self._lane_len = np.array([ln.length for ln in network.lanes], np.float32)
        bits, n_lanes, m = network.code_bits, network.n_lanes, scenario.n_evaders
        size = 2 * (bits + 1) + n_lanes + m
        low = np.zeros(size, np.float32)
        high = np.ones(size, np.float32)
        high[2 * (bits + 1) : 2 * (bits + 1) + n_lanes] = np.inf
        self._obs_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self._act_space = spaces.Discrete(3)
        self._np_random = np.random.default_rng(seed)
        self._frame: StepFrame | None = None

    @property
    def frame(self) -> StepFrame:
        """The world's latest frame (for policies that work on frames, like greedy)."""
        if self._frame is None:
            raise RuntimeError("reset() has not been called")
        return self._frame

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    def _loc(self, lane: int, pos: float) -> np.ndarray:
        if lane < 0:
            return np.zeros(self._codes.shape[1] + 1, np.float32)
        frac = np.clip(pos / max(self._lane_len[lane], 1e-6), 0.0, 1.0)
        return np.concatenate([self._codes[lane], [frac]]).astype(np.float32)

    def _observe(self, frame: StepFrame, targets: np.ndarray) -> dict[str, np.ndarray]:
        shared = np.concatenate(
            [frame.bv.astype(np.float32), frame.evader_captured.astype(np.float32)]
        )
        obs = {}
        for i, agent in enumerate(self.possible_agents):
            t = int(targets[i])
            own = self._loc(int(frame.pursuer_lane[i]), float(frame.pursuer_pos[i]))
            tgt = (
                self._loc(int(frame.evader_lane[t]), float(frame.evader_pos[t]))
                if t >= 0
                else np.zeros_like(own)
            )
            obs[agent] = np.concatenate([own, tgt, shared]).astype(np.float32)
        return obs

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        episode_seed = int(self._np_random.integers(0, 2**31 - 1))
        frame = self.world.reset(seed=episode_seed)
        self._frame = frame
        self.agents = list(self.possible_agents)
        targets = self.target_fn(frame)
        infos = {
            a: {"rt": self.rt, "target": int(targets[i]), "seed": episode_seed}
            for i, a in enumerate(self.agents)
        }
        return self._observe(frame, targets), infos

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        if self._frame is None or not self.agents:
            raise RuntimeError("reset() must be called before step()")
        acts = np.array([int(actions.get(a, 1)) for a in self.possible_agents], np.int64)
        targets = self.target_fn(self._frame)
        frame = self.world.step(acts, targets)
        self._frame = frame
        next_targets = self.target_fn(frame)
        obs = self._observe(frame, next_targets)
        rewards = {a: float(frame.pursuer_reward[i]) for i, a in enumerate(self.possible_agents)}
        terms = {a: bool(frame.terminated) for a in self.possible_agents}
        truncs = {a: bool(frame.truncated) for a in self.possible_agents}
        infos = {
            a: {"target": int(next_targets[i]), "captures": [c.evader for c in frame.captures]}
            for i, a in enumerate(self.possible_agents)
        }
        if frame.terminated or frame.truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def close(self) -> None:
        self.world.close()
        _inline_envs.discard(id(self))
