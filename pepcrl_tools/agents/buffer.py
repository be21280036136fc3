"""The global experience buffer G of §III, stored compactly.

An entry of G is one experience E: one pursuer's transitions (s, a, r, s', terminated)
over one episode. A transition spans one *decision segment* (:func:`decision_segments`):
with ``decision="junction"`` (the default) a segment runs from a pursuer's last frame
before one junction to its last frame before the next, its action is the turn in
effect at the first junction and its reward the sum of the steps' rewards; with
``"lane"`` a segment is one lane from its entry; with ``"step"`` each step is one.

The N experiences of an episode share that episode's raw observations
(:class:`EpisodeArrays`: loc of every vehicle, BV_t, captured flags and the targets
each pursuer pursued), held once; an entry is (episode, agent). States
s_t^n are assembled from them at training time, so the cognition module can be
trained and RT is never stored per step. Capacity counts entries; the oldest entry
leaves first, and an episode's arrays go when its last entry does.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pepcrl_tools.agents.config import DECISION_MODES, DecisionMode
from pepcrl_tools.sim.types import StepFrame


class MapEncodingLike(Protocol):
    def loc(self, lane: np.ndarray, pos: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, kw_only=True)
class EpisodeArrays:
    """One episode's observations at steps 0..T and decisions at steps 0..T-1."""

    loc_p: np.ndarray
    """float32 (T+1, N, d): pursuers' loc."""
    loc_e: np.ndarray
    """float32 (T+1, M, d): evaders' loc."""
    bv: np.ndarray
    """int16 (T+1, L): BV_t."""
    captured: np.ndarray
    """bool (T+1, M)."""
    targets: np.ndarray
    """int16 (T+1, N): the evader each pursuer pursued at that step (-1 none)."""
    actions: np.ndarray
    """int8 (T, N)."""
    rewards: np.ndarray
    """float32 (T, N): r_t^n, received on the step t -> t+1."""
    terminated: np.ndarray
    """bool (T,): step t -> t+1 ended the episode by capturing every evader."""
    lane_p: np.ndarray
    """int32 (T+1, N): pursuers' lane index (where decision segments start)."""

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def nbytes(self) -> int:
        return sum(
            a.nbytes
            for a in (
                self.loc_p,
                self.loc_e,
                self.bv,
                self.captured,
                self.targets,
                self.actions,
                self.rewards,
                self.terminated,
                self.lane_p,
            )
        )


@dataclass(frozen=True)
class Segments:
    """One pursuer's transitions over one episode: transition i runs from frame
    ``start[i]`` to frame ``end[i]`` (``end[i] = start[i+1]``, the last ends at T)."""

    start: np.ndarray
    """int64 (K,)."""
    end: np.ndarray
    """int64 (K,)."""
    action: np.ndarray
    """int8 (K,): the turn the segment's decision took ('junction': the action on its
    first frame; 'lane' and 'step': on its last frame, the one in effect at the lane's end)."""
    reward: np.ndarray
    """float32 (K,): the sum of the segment's step rewards."""
    terminated: np.ndarray
    """bool (K,): the segment ended the episode by capturing every evader."""

    def __len__(self) -> int:
        return int(self.start.shape[0])

    @property
    def nbytes(self) -> int:
        arrays = (self.start, self.end, self.action, self.reward, self.terminated)
        return sum(a.nbytes for a in arrays)


def segment_sums(
    rewards: np.ndarray, start: np.ndarray, end: np.ndarray, step_gamma: float | None = None
) -> np.ndarray:
    """float32 (K, ...): ``rewards`` (T, ...) summed over steps start_k .. end_k - 1 along
    the first axis, plainly (``step_gamma`` None) or discounted per step inside each
    segment, Σ_j step_gamma^j r_(start_k + j). Sums in float64."""
    r = np.asarray(rewards)
    if step_gamma is None:
        zero = np.zeros((1, *r.shape[1:]))
        cum = np.concatenate([zero, np.cumsum(r, axis=0, dtype=np.float64)])
        return (cum[end] - cum[start]).astype(np.float32)
    r = r.astype(np.float64)
    longest = int((end - start).max()) if len(start) else 0
    powers = step_gamma ** np.arange(longest, dtype=np.float64)
    sums = [powers[: z - a] @ r[a:z] for a, z in zip(start.tolist(), end.tolist(), strict=True)]
    return np.array(sums, dtype=np.float32).reshape(len(start), *r.shape[1:])


def decision_segments(
    ep: EpisodeArrays, agent: int, mode: DecisionMode, *, step_gamma: float | None = None
) -> Segments:
    """Agent ``agent``'s transitions of ``ep`` under decision mode ``mode``.

    ``"step"``: one transition per step. ``"lane"``: a new segment starts at frame 0 and
    at every frame t < T whose lane differs from frame t-1's. ``"junction"``: a segment
    starts at every frame t < T whose *next* frame is on another lane, i.e. at the last
    frame before each junction, where the action in effect picks the next lane (a
    pursuer that never leaves its lane gets its last step as its one transition).
    Rewards are summed over a segment: plainly when ``step_gamma`` is None (γ applies
    once per segment, per decision), else discounted per step inside it,
    Σ_k step_gamma^k r_(start+k) (γ per 1 s step, the bootstrap then discounted by
    step_gamma^(end - start): a semi-MDP).
    """
    t = ep.n_steps
    if mode == "step":
        start = np.arange(t, dtype=np.int64)
    elif mode == "lane":
        lanes = ep.lane_p[:t, agent]
        start = np.concatenate([[0], np.flatnonzero(lanes[1:] != lanes[:-1]) + 1])
        start = start.astype(np.int64)
    elif mode == "junction":
        lanes = ep.lane_p[: t + 1, agent]
        start = np.flatnonzero(lanes[1:] != lanes[:-1]).astype(np.int64)
        if start.size == 0 and t > 0:
            start = np.array([t - 1], np.int64)  # never left its lane: its last step
    else:
        raise ValueError(f"unknown decision mode {mode!r}")
    end = np.append(start[1:], t).astype(np.int64)
    if t == 0:
        start = end = np.zeros(0, np.int64)
    # the frame whose action picked the segment's turn: its first ('junction') or last
    decided = start if mode == "junction" else end - 1
    reward = segment_sums(ep.rewards[:, agent], start, end, step_gamma)
    return Segments(
        start=start,
        end=end,
        action=ep.actions[decided, agent].astype(np.int8),
        reward=reward,
        terminated=ep.terminated[end - 1].astype(bool),
    )


def pn_transition_features(
    ep: EpisodeArrays, agent: int, seg: Segments, reward_scale: float
) -> np.ndarray:
    """float32 (K, 2d + 5): [loc_n, loc_target, one-hot a, r·scale, terminated] per
    transition ``seg`` of agent ``agent``.

    What the PN sees of an experience (§III-B); computed once when the entry is stored.
    """
    t0 = seg.start
    loc_n = ep.loc_p[t0, agent]
    tgt = ep.targets[t0, agent].astype(np.int64)
    loc_t = ep.loc_e[t0, np.clip(tgt, 0, None)] * (tgt >= 0)[:, None]
    onehot = np.eye(3, dtype=np.float32)[seg.action.astype(np.int64)]
    r = (seg.reward * reward_scale)[:, None]
    term = seg.terminated.astype(np.float32)[:, None]
    return np.concatenate([loc_n, loc_t, onehot, r, term], axis=1).astype(np.float32)


@dataclass(frozen=True)
class _Entry:
    entry_id: int
    episode_id: int
    agent: int
    segments: Segments
    pn_features: np.ndarray

    @property
    def n_steps(self) -> int:
        """Transitions in this experience."""
        return len(self.segments)


@dataclass(frozen=True, kw_only=True)
class TransitionBatch:
    """Rows (entry, t): everything to assemble s_t, s_{t+1} of the entry's agent."""

    agent: np.ndarray
    """int64 (B,): the pursuer n' whose experience the row comes from."""
    loc_p: np.ndarray
    loc_e: np.ndarray
    bv: np.ndarray
    captured: np.ndarray
    targets: np.ndarray
    next_loc_p: np.ndarray
    next_loc_e: np.ndarray
    next_bv: np.ndarray
    next_captured: np.ndarray
    next_targets: np.ndarray
    action: np.ndarray
    """int64 (B,)."""
    reward: np.ndarray
    """float32 (B,)."""
    terminated: np.ndarray
    """bool (B,)."""
    duration: np.ndarray
    """int64 (B,): the transition's length in steps (its segment's end - start)."""


class GlobalBuffer:
    """G: at most ``capacity`` experiences, oldest out first."""

    def __init__(
        self,
        capacity: int,
        *,
        reward_scale: float = 0.01,
        decision: DecisionMode = "junction",
        step_gamma: float | None = None,
    ) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        if decision not in DECISION_MODES:
            raise ValueError(f"unknown decision mode {decision!r}")
        self.capacity = capacity
        self.reward_scale = reward_scale
        self.step_gamma = step_gamma
        """γ per step inside a decision segment (:func:`decision_segments`); None: plain sums."""
        self.decision: DecisionMode = decision
        self._entries: deque[_Entry] = deque()
        self._episodes: dict[int, EpisodeArrays] = {}
        self._refs: dict[int, int] = {}
        self._next_entry = 0
        self._next_episode = 0
        self._pn_cache: tuple[np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def full(self) -> bool:
        return len(self._entries) == self.capacity

    @property
    def nbytes(self) -> int:
        """Bytes held by the episodes' arrays and the PN features."""
        eps = sum(e.nbytes for e in self._episodes.values())
        return eps + sum(e.pn_features.nbytes + e.segments.nbytes for e in self._entries)

    def add_episode(self, ep: EpisodeArrays) -> list[int]:
        """Store each pursuer's experience of ``ep`` as one entry; returns their entry ids."""
        if ep.n_steps < 1:
            return []
        eid = self._next_episode
        self._next_episode += 1
        self._episodes[eid] = ep
        self._refs[eid] = 0
        ids = []
        for n in range(ep.loc_p.shape[1]):
            seg = decision_segments(ep, n, self.decision, step_gamma=self.step_gamma)
            feats = pn_transition_features(ep, n, seg, self.reward_scale)
            entry = _Entry(self._next_entry, eid, n, seg, feats)
            self._next_entry += 1
            self._entries.append(entry)
            self._refs[eid] += 1
            ids.append(entry.entry_id)
        while len(self._entries) > self.capacity:
            old = self._entries.popleft()
            self._refs[old.episode_id] -= 1
            if self._refs[old.episode_id] == 0:
                del self._refs[old.episode_id]
                del self._episodes[old.episode_id]
        self._pn_cache = None
        return ids

    def entry_ids(self) -> np.ndarray:
        """int64 (G,): ids of the entries, oldest first (positions index this order)."""
        return np.array([e.entry_id for e in self._entries], dtype=np.int64)

    def entry_agents(self) -> np.ndarray:
        return np.array([e.agent for e in self._entries], dtype=np.int64)

    def entry_lengths(self) -> np.ndarray:
        return np.array([e.n_steps for e in self._entries], dtype=np.int64)

    def pn_features(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, F) float32 transition features of all entries and (R,) int64 entry positions."""
        if self._pn_cache is None:
            feats = np.concatenate([e.pn_features for e in self._entries], axis=0)
            seg = np.repeat(np.arange(len(self._entries)), self.entry_lengths())
            self._pn_cache = (feats, seg)
        return self._pn_cache

    def pn_features_of(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`pn_features` for the entries at ``positions`` only (seg indexes them)."""
        picked = [self._entries[int(p)] for p in positions]
        feats = np.concatenate([e.pn_features for e in picked], axis=0)
        seg = np.repeat(np.arange(len(picked)), [e.n_steps for e in picked])
        return feats, seg

    def gather(self, positions: np.ndarray, steps: np.ndarray) -> TransitionBatch:
        """Rows for entry positions ``positions`` (B,) at transition indices ``steps`` (B,)."""
        positions = np.asarray(positions, dtype=np.int64)
        steps = np.asarray(steps, dtype=np.int64)
        b = len(positions)
        ep_ids = np.empty(b, np.int64)
        agent = np.empty(b, np.int64)
        t0 = np.empty(b, np.int64)
        t1 = np.empty(b, np.int64)
        action = np.empty(b, np.int64)
        reward = np.empty(b, np.float32)
        term = np.empty(b, bool)
        for p in np.unique(positions):
            rows = np.flatnonzero(positions == p)
            e = self._entries[int(p)]
            i = steps[rows]
            if np.any(i < 0) or np.any(i >= e.n_steps):
                raise IndexError("gather: step outside the experience")
            seg = e.segments
            ep_ids[rows], agent[rows] = e.episode_id, e.agent
            t0[rows], t1[rows] = seg.start[i], seg.end[i]
            action[rows], reward[rows], term[rows] = seg.action[i], seg.reward[i], seg.terminated[i]
        out: dict[str, np.ndarray] = {}
        for eid in np.unique(ep_ids):
            rows = np.flatnonzero(ep_ids == eid)
            ep = self._episodes[int(eid)]
            a, z = t0[rows], t1[rows]
            parts = {
                "loc_p": ep.loc_p[a],
                "loc_e": ep.loc_e[a],
                "bv": ep.bv[a],
                "captured": ep.captured[a],
                "targets": ep.targets[a],
                "next_loc_p": ep.loc_p[z],
                "next_loc_e": ep.loc_e[z],
                "next_bv": ep.bv[z],
                "next_captured": ep.captured[z],
                "next_targets": ep.targets[z],
            }
            for k, v in parts.items():
                if k not in out:
                    out[k] = np.empty((b, *v.shape[1:]), dtype=v.dtype)
                out[k][rows] = v
        return TransitionBatch(
            agent=agent,
            loc_p=out["loc_p"],
            loc_e=out["loc_e"],
            bv=out["bv"],
            captured=out["captured"],
            targets=out["targets"],
            next_loc_p=out["next_loc_p"],
            next_loc_e=out["next_loc_e"],
            next_bv=out["next_bv"],
            next_captured=out["next_captured"],
            next_targets=out["next_targets"],
            action=action,
            reward=reward,
            terminated=term,
            duration=t1 - t0,
        )


class EpisodeBuilder:
    """Collects one episode's :class:`EpisodeArrays` frame by frame.

    Call :meth:`add` with every frame 0..T and the actions and targets decided on it
    (the last frame's actions are ignored), then :meth:`finish`. Online training and
    the offline rebuild from logs use this one path, so both give identical arrays.
    """

    def __init__(self, map_enc: MapEncodingLike) -> None:
        self.map = map_enc
        self._loc_p: list[np.ndarray] = []
        self._loc_e: list[np.ndarray] = []
        self._bv: list[np.ndarray] = []
        self._cap: list[np.ndarray] = []
        self._tgt: list[np.ndarray] = []
        self._act: list[np.ndarray] = []
        self._rew: list[np.ndarray] = []
        self._term: list[bool] = []
        self._lane: list[np.ndarray] = []
        self._pending_action: np.ndarray | None = None

    def add(self, frame: StepFrame, actions: np.ndarray, targets: np.ndarray) -> None:
        if self._pending_action is not None:
            self._act.append(self._pending_action)
            self._rew.append(np.asarray(frame.pursuer_reward, np.float32))
            self._term.append(bool(frame.terminated))
        self._lane.append(np.asarray(frame.pursuer_lane, np.int32))
        self._loc_p.append(self.map.loc(frame.pursuer_lane, frame.pursuer_pos))
        self._loc_e.append(self.map.loc(frame.evader_lane, frame.evader_pos))
        self._bv.append(np.asarray(frame.bv, np.int16))
        self._cap.append(np.asarray(frame.evader_captured, bool))
        self._tgt.append(np.asarray(targets).astype(np.int16))
        self._pending_action = np.asarray(actions).astype(np.int8)

    def finish(self) -> EpisodeArrays:
        if not self._loc_p:
            raise ValueError("EpisodeBuilder.finish: no frames added")
        n = self._loc_p[0].shape[0]
        return EpisodeArrays(
            loc_p=np.stack(self._loc_p),
            loc_e=np.stack(self._loc_e),
            bv=np.stack(self._bv),
            captured=np.stack(self._cap),
            targets=np.stack(self._tgt),
            actions=np.stack(self._act) if self._act else np.zeros((0, n), np.int8),
            rewards=np.stack(self._rew) if self._rew else np.zeros((0, n), np.float32),
            terminated=np.array(self._term, dtype=bool),
            lane_p=np.stack(self._lane),
        )
