"""The baselines' global buffer: G with the whole team's view of a transition
(:class:`JointBatch`) and ``clear`` for on-policy learners."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pepcrl_tools.agents.buffer import GlobalBuffer, TransitionBatch, segment_sums


# ---------------------------------------------------------------------------- buffer
@dataclass(frozen=True, kw_only=True)
class JointBatch:
    """Rows of :meth:`BaselineBuffer.sample_rows`: each row's own transition plus the
    whole team at the transition's two frames."""

    rows: TransitionBatch
    t0: np.ndarray
    """int64 (B,): frame (= step) of s."""
    t1: np.ndarray
    """int64 (B,): frame of s'."""
    joint_action: np.ndarray
    """int64 (B, N): the turn each pursuer had chosen on frame t0."""
    joint_reward: np.ndarray
    """float32 (B, N): each pursuer's reward summed over the steps t0 .. t1-1."""
    episode: np.ndarray
    """int64 (B,): the buffer's episode id of each row (for :meth:`BaselineBuffer.frames`)."""


class BaselineBuffer(GlobalBuffer):
    """G with joint views of a transition, and ``clear`` for on-policy learners."""

    def clear(self) -> None:
        """Drop every entry (PPO, after each update); entry ids keep counting."""
        self._entries.clear()
        self._episodes.clear()
        self._refs.clear()
        self._pn_cache = None

    def own_positions(self, n_agents: int) -> list[np.ndarray]:
        """Per pursuer, the positions of its entries in G."""
        agents = self.entry_agents()
        return [np.flatnonzero(agents == n) for n in range(n_agents)]

    def draw(
        self, rng: np.random.Generator, n_agents: int, batch: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(positions (N, B), transition indices (N, B)): row block n uniform over
        pursuer n's own transitions."""
        lengths = self.entry_lengths()
        pos_NB = np.empty((n_agents, batch), np.int64)
        t_NB = np.empty((n_agents, batch), np.int64)
        for n, own in enumerate(self.own_positions(n_agents)):
            if own.size == 0:
                raise RuntimeError(f"G holds no experience of pursuer {n}")
            cum = np.cumsum(lengths[own])
            k = rng.integers(int(cum[-1]), size=batch)
            which = np.searchsorted(cum, k, side="right")
            pos_NB[n] = own[which]
            t_NB[n] = k - (cum[which] - lengths[own][which])
        return pos_NB, t_NB

    def sample_rows(self, positions: np.ndarray, steps: np.ndarray) -> JointBatch:
        """The rows of :meth:`gather` with their frames and the team's actions and rewards."""
        positions = np.asarray(positions, np.int64).ravel()
        steps = np.asarray(steps, np.int64).ravel()
        rows = self.gather(positions, steps)
        b = positions.shape[0]
        t0 = np.empty(b, np.int64)
        t1 = np.empty(b, np.int64)
        ep_id = np.empty(b, np.int64)
        for i, (p, k) in enumerate(zip(positions.tolist(), steps.tolist(), strict=True)):
            e = self._entries[p]
            t0[i], t1[i], ep_id[i] = e.segments.start[k], e.segments.end[k], e.episode_id
        n = rows.loc_p.shape[1]
        joint_action = np.empty((b, n), np.int64)
        joint_reward = np.empty((b, n), np.float32)
        for eid in np.unique(ep_id):
            sel = np.flatnonzero(ep_id == eid)
            ep = self._episodes[int(eid)]
            joint_action[sel] = ep.actions[t0[sel]]
            joint_reward[sel] = segment_sums(ep.rewards, t0[sel], t1[sel], self.step_gamma)
        return JointBatch(rows=rows, t0=t0, t1=t1, joint_action=joint_action,
                          joint_reward=joint_reward, episode=ep_id)  # fmt: skip

    def frames(
        self, episode: np.ndarray, frame: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(loc_p (B, N, d), loc_e (B, M, d), lane_p (B, N), captured (B, M), bv (B, L)) at
        arbitrary frames of stored episodes (clamped to 0; T3OMVP's history)."""
        episode = np.asarray(episode, np.int64)
        frame = np.maximum(np.asarray(frame, np.int64), 0)
        first = self._episodes[int(episode[0])]
        b = episode.shape[0]
        parts = (first.loc_p, first.loc_e, first.lane_p, first.captured, first.bv)
        out = [np.empty((b, *a.shape[1:]), a.dtype) for a in parts]
        for eid in np.unique(episode):
            sel = np.flatnonzero(episode == eid)
            ep = self._episodes[int(eid)]
            for o, a in zip(out, (ep.loc_p, ep.loc_e, ep.lane_p, ep.captured, ep.bv), strict=True):
                o[sel] = a[frame[sel]]
        return out[0], out[1], out[2], out[3], out[4]
