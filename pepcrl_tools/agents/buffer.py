"""The global experience buffer G of §III, stored compactly.

An entry of G is one experience E: one pursuer's transitions (s, a, r, s', terminated)
over one episode. The N experiences of an episode share that episode's raw
observations (:class:`EpisodeArrays`: loc of every vehicle, BV_t, captured flags and
the targets each pursuer pursued), held once; an entry is (episode, agent). States
s_t^n are assembled from them at training time, so the cognition module can be
trained and RT is never stored per step. Capacity counts entries; the oldest entry
leaves first, and an episode's arrays go when its last entry does.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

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
            )
        )


def pn_transition_features(ep: EpisodeArrays, agent: int, reward_scale: float) -> np.ndarray:
    """float32 (T, 2d + 5): [loc_n, loc_target, one-hot a, r·scale, terminated] per step.

    What the PN sees of an experience (§III-B); computed once when the entry is stored.
    """
    t = ep.n_steps
    loc_n = ep.loc_p[:t, agent]
    tgt = ep.targets[:t, agent].astype(np.int64)
    loc_t = ep.loc_e[np.arange(t), np.clip(tgt, 0, None)] * (tgt >= 0)[:, None]
    onehot = np.eye(3, dtype=np.float32)[ep.actions[:, agent].astype(np.int64)]
    r = (ep.rewards[:, agent] * reward_scale)[:, None]
    term = ep.terminated.astype(np.float32)[:, None]
    return np.concatenate([loc_n, loc_t, onehot, r, term], axis=1).astype(np.float32)


@dataclass(frozen=True)
class _Entry:
    entry_id: int
    episode_id: int
    agent: int
    n_steps: int
    pn_features: np.ndarray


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


class GlobalBuffer:
    """G: at most ``capacity`` experiences, oldest out first."""

    def __init__(self, capacity: int, *, reward_scale: float = 0.01) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.capacity = capacity
        self.reward_scale = reward_scale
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
        return eps + sum(e.pn_features.nbytes for e in self._entries)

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
            feats = pn_transition_features(ep, n, self.reward_scale)
            entry = _Entry(self._next_entry, eid, n, ep.n_steps, feats)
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
        """Rows for entry positions ``positions`` (B,) at steps ``steps`` (B,)."""
        positions = np.asarray(positions, dtype=np.int64)
        steps = np.asarray(steps, dtype=np.int64)
        entries = [self._entries[int(p)] for p in positions]
        ep_ids = np.array([e.episode_id for e in entries], dtype=np.int64)
        agent = np.array([e.agent for e in entries], dtype=np.int64)
        out: dict[str, np.ndarray] = {}
        for eid in np.unique(ep_ids):
            rows = np.flatnonzero(ep_ids == eid)
            ep = self._episodes[int(eid)]
            t = steps[rows]
            if np.any(t < 0) or np.any(t >= ep.n_steps):
                raise IndexError("gather: step outside the experience")
            parts = {
                "loc_p": ep.loc_p[t],
                "loc_e": ep.loc_e[t],
                "bv": ep.bv[t],
                "captured": ep.captured[t],
                "targets": ep.targets[t],
                "next_loc_p": ep.loc_p[t + 1],
                "next_loc_e": ep.loc_e[t + 1],
                "next_bv": ep.bv[t + 1],
                "next_captured": ep.captured[t + 1],
                "next_targets": ep.targets[t + 1],
                "action": ep.actions[t, agent[rows]],
                "reward": ep.rewards[t, agent[rows]],
                "terminated": ep.terminated[t],
            }
            for k, v in parts.items():
                if k not in out:
                    out[k] = np.empty((len(positions), *v.shape[1:]), dtype=v.dtype)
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
            action=out["action"].astype(np.int64),
            reward=out["reward"].astype(np.float32),
            terminated=out["terminated"].astype(bool),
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
        self._pending_action: np.ndarray | None = None

    def add(self, frame: StepFrame, actions: np.ndarray, targets: np.ndarray) -> None:
        if self._pending_action is not None:
            self._act.append(self._pending_action)
            self._rew.append(np.asarray(frame.pursuer_reward, np.float32))
            self._term.append(bool(frame.terminated))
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
        )
