"""What the reader hands out: episode references and data, learner records, file scans.

Plain dataclasses, no decoding: :class:`EpisodeRef` (a complete episode's meta and
summary), :class:`EpisodeData` (its frames as arrays), :class:`UpdateRecord`,
:class:`PNUpdateRecord`, :class:`CheckpointRecord`, and :class:`FileInfo` (what a scan of
one file found).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pepcrl_tools.sim.types import Capture, StepFrame
from recorders.mcap_walk import Damage
from recorders.schema import (
    SCHEMA_VERSION,
)


@dataclass(frozen=True, kw_only=True, eq=False)
class EpisodeRef:
    """A complete episode in a log: its meta and summary (no frames)."""

    run_id: str
    episode_id: int
    file: Path
    kind: str
    epoch: int
    seed: int
    map_name: str
    map_sha256: str
    scenario: str
    n_pursuers: int
    n_evaders: int
    algo: str
    steps: int
    """Decision steps taken (the summary's ``steps``)."""
    success: bool
    reward_per_agent: np.ndarray
    """float32 (N,): each pursuer's summed reward."""
    captures: tuple[Capture, ...]
    teleports: int
    agent_teleports: int
    detail: str = "full"
    sim_config: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    pursuer_still_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """int32 (N,): steps each pursuer stood still (schema 1.2; zeros in older files)."""
    evader_still_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """int32 (M,): steps each evader stood still before its capture (1.2; zeros before)."""
    collisions: int = 0
    """Collisions SUMO reported (schema 1.2; 0 in older files)."""
    agent_collisions: int = 0
    """Of those, collisions of pursuers or evaders (schema 1.2; 0 in older files)."""
    background_unjams: int = 0
    """Background vehicles taken out of jams (schema 1.2; 0 in older files)."""
    sumo_warnings: int = 0
    """Warnings SUMO wrote, kept in RUN/sumo-warnings (schema 1.2; 0 in older files)."""
    schema_version: str = SCHEMA_VERSION
    frames: int = 0
    """Frames recorded (step 0 included)."""
    clock_start: int = 0
    """Run step clock of its first record (log_time / 1e9)."""
    clock_end: int = 0
    byte_start: int = 0
    """Offset in its file of the chunk holding its meta."""
    byte_end: int = 0
    """End offset of the chunk holding its summary: its messages lie in between."""


@dataclass(kw_only=True, eq=False)
class EpisodeData:
    """One episode's frames stacked over ``T1 = frames`` (step 0 is the reset state)."""

    ref: EpisodeRef
    step: np.ndarray
    """int32 (T1,)."""
    sim_time: np.ndarray
    """float64 (T1,)."""
    pursuer_lane: np.ndarray
    pursuer_pos: np.ndarray
    pursuer_xy: np.ndarray
    pursuer_speed: np.ndarray
    pursuer_angle: np.ndarray
    pursuer_action: np.ndarray
    pursuer_reward: np.ndarray
    pursuer_target: np.ndarray
    pursuer_distance: np.ndarray
    evader_lane: np.ndarray
    evader_pos: np.ndarray
    evader_xy: np.ndarray
    evader_speed: np.ndarray
    evader_angle: np.ndarray
    evader_captured: np.ndarray
    bv: np.ndarray
    """int16 (T1, L)."""
    captures: list[tuple[Capture, ...]]
    """Per frame, the captures detected in the step that led to it."""
    teleports: np.ndarray
    agent_teleports: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    background_xy: list[np.ndarray | None] | None = None
    """Per frame (B, 2) float32 where recorded; None if no frame has it."""
    q_values: np.ndarray | None = None
    """float32 (T1, N, A); NaN rows for frames without it."""
    attention: np.ndarray | None = None
    """float32 (T1, N, M)."""
    feature: np.ndarray | None = None
    """float32 (T1, D)."""
    action_probs: np.ndarray | None = None
    """float32 (T1, N, A): an actor's action probabilities (schema 1.2; NaN rows for
    frames without them)."""
    values: np.ndarray | None = None
    """float32 (T1, N): a critic's value estimate per pursuer (schema 1.2)."""

    @property
    def n_frames(self) -> int:
        return int(self.step.shape[0])

    def frame(self, i: int) -> StepFrame:
        """Frame ``i`` rebuilt as the :class:`StepFrame` that was recorded."""
        bg = self.background_xy[i] if self.background_xy is not None else None
        return StepFrame(
            step=int(self.step[i]),
            sim_time=float(self.sim_time[i]),
            pursuer_lane=self.pursuer_lane[i].copy(),
            pursuer_pos=self.pursuer_pos[i].copy(),
            pursuer_xy=self.pursuer_xy[i].copy(),
            pursuer_speed=self.pursuer_speed[i].copy(),
            pursuer_angle=self.pursuer_angle[i].copy(),
            pursuer_action=self.pursuer_action[i].copy(),
            pursuer_reward=self.pursuer_reward[i].copy(),
            pursuer_target=self.pursuer_target[i].copy(),
            pursuer_distance=self.pursuer_distance[i].copy(),
            evader_lane=self.evader_lane[i].copy(),
            evader_pos=self.evader_pos[i].copy(),
            evader_xy=self.evader_xy[i].copy(),
            evader_speed=self.evader_speed[i].copy(),
            evader_angle=self.evader_angle[i].copy(),
            evader_captured=self.evader_captured[i].copy(),
            bv=self.bv[i].copy(),
            background_xy=None if bg is None else bg.copy(),
            captures=self.captures[i],
            teleports=int(self.teleports[i]),
            agent_teleports=int(self.agent_teleports[i]),
            terminated=bool(self.terminated[i]),
            truncated=bool(self.truncated[i]),
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class UpdateRecord:
    """One agent's DQN update from ``/learner/update``."""

    file: Path
    clock: int
    update: int
    epoch: int
    agent: int
    pn_scores: np.ndarray
    sampling_probs: np.ndarray
    chosen_ids: np.ndarray
    beta: float
    is_weights: np.ndarray
    dqn_loss: float
    epsilon: float
    target_loss: float = 0.0
    """The W_g target-selection loss (schema 1.1; 0 in older files)."""
    actor_loss: float = 0.0
    """A baseline's actor (policy) loss (schema 1.2; 0 in older files and for DQN)."""
    entropy: float = 0.0
    """A baseline's policy entropy over the update (schema 1.2)."""
    losses: dict[str, float] = field(default_factory=dict)
    """Further named figures of a baseline's update (schema 1.2; empty in older files)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class PNUpdateRecord:
    """One PN update from ``/learner/pn``."""

    file: Path
    clock: int
    update: int
    epoch: int
    delta_r: np.ndarray
    pn_loss: float


@dataclass(frozen=True, kw_only=True)
class CheckpointRecord:
    """A checkpoint from ``/learner/checkpoint``."""

    file: Path
    clock: int
    epoch: int
    agent: int
    sha256: str
    path: str


@dataclass(kw_only=True)
class ChannelStats:
    topic: str
    messages: int = 0
    bytes: int = 0
    """Uncompressed payload bytes."""


@dataclass(kw_only=True)
class FileInfo:
    """What a scan of one file found."""

    path: Path
    size: int
    schema_version: str = ""
    run_id: str = ""
    has_net: bool = False
    complete: bool = False
    """The file ends with its footer (closed cleanly)."""
    cut_at: int | None = None
    """Byte offset of the first record that runs past the end (a truncated file)."""
    episodes: list[EpisodeRef] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    channels: dict[str, ChannelStats] = field(default_factory=dict)
    step_frames: int = 0
    last_clock: int = -1
    """Largest run clock of any message read (-1: none)."""
    collected: list[tuple[EpisodeRef, Any]] = field(default_factory=list)
    """What ``scan_file(..., collect=)`` built for each complete episode."""
    damaged: list[Damage] = field(default_factory=list)
    """Damaged byte ranges, in file order, with the episodes each one cost."""




def _captures(msgs: Iterable[Any]) -> tuple[Capture, ...]:
    return tuple(
        Capture(
            step=int(c.step), evader=int(c.evader), capturers=tuple(int(p) for p in c.capturers)
        )
        for c in msgs
    )
