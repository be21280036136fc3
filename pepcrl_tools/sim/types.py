"""Plain-numpy records that the world produces and everything downstream consumes.

These are the contract between ``sim`` and the recorder: a :class:`StepFrame` holds
one decision step, an :class:`EpisodeSummary` one finished episode. Index
conventions: pursuers are ``0..N-1``, evaders ``0..M-1``, lanes index
``RoadNetwork.lanes`` (normal lanes only; a vehicle on a junction-internal lane is
reported on the lane it leads into).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

NO_TARGET = -1
"""Target value of a pursuer that has no evader left to pursue."""


@dataclass(frozen=True, kw_only=True)
class Capture:
    """One evader captured at one step."""

    step: int
    """The decision step at which the capture was detected."""
    evader: int
    """Index of the captured evader."""
    capturers: tuple[int, ...]
    """Every pursuer within d_min of it at that step (all are credited)."""


@dataclass(kw_only=True)
class StepFrame:
    """The world after one decision step (or at reset, with ``step == 0``).

    Arrays are owned by the frame: the world never mutates them after returning.
    """

    step: int
    """Decision step index; 0 is the state at reset, before any action."""
    sim_time: float
    """SUMO time in seconds."""
    # pursuers, shape (N,) or (N, 2)
    pursuer_lane: np.ndarray
    """int32: lane index (internal lanes mapped to the lane they lead into)."""
    pursuer_pos: np.ndarray
    """float32: distance from the start of that lane, metres."""
    pursuer_xy: np.ndarray
    """float32 (N, 2): front-bumper position, metres."""
    pursuer_speed: np.ndarray
    """float32: m/s."""
    pursuer_angle: np.ndarray
    """float32: SUMO heading in degrees (0 = north, clockwise)."""
    pursuer_action: np.ndarray
    """int8: the action applied to reach this frame (0 left, 1 straight, 2 right); -1 at reset."""
    pursuer_reward: np.ndarray
    """float32: r_t^n of eq. 14 for the step that led here; 0 at reset."""
    pursuer_target: np.ndarray
    """int8: the evader each pursuer targeted in the step that led here (-1 none)."""
    pursuer_distance: np.ndarray
    """float32: Euclidean distance to that target after the step (NaN with no target)."""
    # evaders, shape (M,) or (M, 2)
    evader_lane: np.ndarray
    evader_pos: np.ndarray
    evader_xy: np.ndarray
    evader_speed: np.ndarray
    evader_angle: np.ndarray
    evader_captured: np.ndarray
    """bool: captured at or before this step (a captured evader keeps its last state)."""
    # traffic
    bv: np.ndarray
    """int16 (L,): background vehicles per lane, BV_t."""
    background_xy: np.ndarray | None = None
    """float32 (B, 2) at detail 'full', else None."""
    captures: tuple[Capture, ...] = ()
    """Captures detected in the step that led here."""
    teleports: int = 0
    """Teleports SUMO started in this step (any vehicle)."""
    agent_teleports: int = 0
    """Of those, teleports of pursuers or evaders."""
    terminated: bool = False
    """All evaders are captured."""
    truncated: bool = False
    """The step limit was reached first."""


@dataclass(kw_only=True)
class EpisodeSummary:
    """What an episode came to."""

    steps: int
    """Decision steps taken (the last frame's ``step``)."""
    success: bool
    """Every evader was captured within the step limit."""
    captures: list[Capture] = field(default_factory=list)
    reward_per_agent: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    """float32 (N,): sum of each pursuer's rewards over the episode."""
    teleports: int = 0
    agent_teleports: int = 0
    wall_time_s: float = 0.0
    """Wall-clock seconds the episode took, warm-up and reset included."""
    pursuer_still_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """int32 (N,): steps after reset at which each pursuer stood still (below 0.1 m/s)."""
    evader_still_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """int32 (M,): the same for each evader, until it is captured."""
    collisions: int = 0
    """Collisions SUMO reported during the episode (any vehicles)."""
    agent_collisions: int = 0
    """Of those, collisions that involve a pursuer or an evader."""
    background_unjams: int = 0
    """Background vehicles taken out of a jam by the world (``background_jam_time``)."""
    sumo_warnings: int = 0
    """Warnings SUMO wrote during the episode, where the world keeps them (else 0)."""
