"""Decoding an episode's step messages into arrays (:class:`EpisodeData`).

The collector gathers the step, background and policy messages of the wanted episodes
during a walk; :func:`_build` merges each episode's batched messages and stacks them
over its frames, checking every array's length against the episode's frame count.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from recorders.errors import LogError
from recorders.mcap_walk import _NS
from recorders.records import EpisodeData, EpisodeRef, _captures
from recorders.schema import (
    MESSAGES,
)


def _merged(cls: Any, bodies: list[bytes]) -> Any:
    """Parse the concatenation of serialized messages: protobuf merges them, appending
    every repeated field, so one packed array holds a field over all frames."""
    return cls.FromString(b"".join(bodies))


def _rows(ref: EpisodeRef, values: Any, dtype: Any, t1: int, width: int, name: str) -> np.ndarray:
    """A merged repeated field as (t1, width); a frame of another length is corrupt."""
    out = np.array(values, dtype=dtype)
    if out.shape[0] != t1 * width:
        raise LogError(
            f"{ref.file}: episode {ref.episode_id}: field {name} has {out.shape[0]} values "
            f"over {t1} frames, expected {width} per frame"
        )
    return out.reshape(t1, width)


@dataclass
class _Parts:
    """The messages of one episode, as the walk meets them."""

    steps: list[Any] = field(default_factory=list)
    bodies: list[bytes] = field(default_factory=list)
    background: dict[int, Any] = field(default_factory=dict)
    policy: dict[int, Any] = field(default_factory=dict)


class _EpisodeCollector:
    """Gathers the step (and background, policy) messages of the wanted episodes and
    builds each one as soon as the walk has passed it, so only one episode's messages
    are held at a time. Episodes are found by their clock window (unique in a run),
    not by id, so repeated episode ids in one file are told apart."""

    def __init__(
        self,
        refs: Iterable[EpisodeRef],
        build: Callable[[EpisodeRef, _Parts], Any],
        *,
        background: bool = True,
        policy: bool = True,
    ) -> None:
        self.refs = sorted(refs, key=lambda r: r.clock_start)
        self._starts = [r.clock_start for r in self.refs]
        self._build = build
        self.results: list[Any] = [None] * len(self.refs)
        self._done = [False] * len(self.refs)
        self.want_background = background
        self.want_policy = policy
        self._cur = -1
        self._parts = _Parts()
        self._step_cls = MESSAGES["Step"]
        self._bg_cls = MESSAGES["Background"]
        self._pol_cls = MESSAGES["PolicyOutput"]

    @property
    def topics(self) -> set[str]:
        out = {"/episode/step"}
        if self.want_background:
            out.add("/episode/background")
        if self.want_policy:
            out.add("/episode/policy")
        return out

    def _episode_at(self, clock: int) -> int | None:
        i = bisect.bisect_right(self._starts, clock) - 1
        if i >= 0 and clock <= self.refs[i].clock_end:
            return i
        return None

    def _finish(self) -> None:
        if self._cur >= 0 and not self._done[self._cur]:
            self.results[self._cur] = self._build(self.refs[self._cur], self._parts)
            self._done[self._cur] = True
        self._parts = _Parts()

    def finish(self) -> list[tuple[EpisodeRef, Any]]:
        """Build what is left (episodes without frames included); results by clock order."""
        self._finish()
        for i, ref in enumerate(self.refs):
            if not self._done[i]:
                self.results[i] = self._build(ref, _Parts())
                self._done[i] = True
        return list(zip(self.refs, self.results, strict=True))

    def __call__(self, topic: str, log_time: int, _seq: int, body: memoryview) -> None:
        i = self._episode_at(log_time // _NS)
        if i is None or self._done[i]:
            return
        if i != self._cur:
            self._finish()
            self._cur = i
        want = self.refs[i].episode_id
        parts = self._parts
        if topic == "/episode/step":
            raw = bytes(body)
            msg = self._step_cls.FromString(raw)
            if msg.episode_id == want:
                parts.steps.append(msg)
                parts.bodies.append(raw)
        elif topic == "/episode/background" and self.want_background:
            msg = self._bg_cls.FromString(bytes(body))
            if msg.episode_id == want:
                parts.background[msg.step] = msg
        elif topic == "/episode/policy" and self.want_policy:
            msg = self._pol_cls.FromString(bytes(body))
            if msg.episode_id == want:
                parts.policy[msg.step] = msg


def _build(ref: EpisodeRef, parts: _Parts) -> EpisodeData:
    steps, bodies, background, policy = parts.steps, parts.bodies, parts.background, parts.policy
    n, m = ref.n_pursuers, ref.n_evaders
    t1 = len(steps)
    n_lanes = len(steps[0].bv) if steps else 0
    merged = _merged(MESSAGES["Step"], bodies)
    p, e = merged.pursuers, merged.evaders

    def rows(values: Any, dtype: Any, width: int, name: str) -> np.ndarray:
        return _rows(ref, values, dtype, t1, width, name)

    data = EpisodeData(
        ref=ref,
        step=np.fromiter((s.step for s in steps), np.int32, count=t1),
        sim_time=np.fromiter((s.sim_time for s in steps), np.float64, count=t1),
        pursuer_lane=rows(p.lane, np.int32, n, "pursuers.lane"),
        pursuer_pos=rows(p.pos, np.float32, n, "pursuers.pos"),
        pursuer_xy=np.stack(
            [rows(p.x, np.float32, n, "pursuers.x"), rows(p.y, np.float32, n, "pursuers.y")], -1
        ),
        pursuer_speed=rows(p.speed, np.float32, n, "pursuers.speed"),
        pursuer_angle=rows(p.angle, np.float32, n, "pursuers.angle"),
        pursuer_action=rows(p.action, np.int8, n, "pursuers.action"),
        pursuer_reward=rows(p.reward, np.float32, n, "pursuers.reward"),
        pursuer_target=rows(p.target, np.int8, n, "pursuers.target"),
        pursuer_distance=rows(p.distance, np.float32, n, "pursuers.distance"),
        evader_lane=rows(e.lane, np.int32, m, "evaders.lane"),
        evader_pos=rows(e.pos, np.float32, m, "evaders.pos"),
        evader_xy=np.stack(
            [rows(e.x, np.float32, m, "evaders.x"), rows(e.y, np.float32, m, "evaders.y")], -1
        ),
        evader_speed=rows(e.speed, np.float32, m, "evaders.speed"),
        evader_angle=rows(e.angle, np.float32, m, "evaders.angle"),
        evader_captured=rows(e.captured, np.bool_, m, "evaders.captured"),
        bv=rows(merged.bv, np.int16, n_lanes, "bv"),
        captures=[_captures(s.captures) if len(s.captures) else () for s in steps],
        teleports=np.fromiter((s.teleports for s in steps), np.int32, count=t1),
        agent_teleports=np.fromiter((s.agent_teleports for s in steps), np.int32, count=t1),
        terminated=np.fromiter((s.terminated for s in steps), np.bool_, count=t1),
        truncated=np.fromiter((s.truncated for s in steps), np.bool_, count=t1),
    )
    if background:
        bgs: list[np.ndarray | None] = []
        for s in steps:
            b = background.get(s.step)
            if b is None:
                bgs.append(None)
            else:
                bgs.append(
                    np.stack(
                        [np.array(b.x, dtype=np.float32), np.array(b.y, dtype=np.float32)], -1
                    ).reshape(-1, 2)
                )
        data.background_xy = bgs
    if policy:
        pols = [policy.get(s.step) for s in steps]
        qa = next((p.q_columns for p in pols if p is not None and p.q_columns), 0)
        if qa:
            q = np.full((t1, n, qa), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.q_values) == n * qa:
                    q[i] = np.array(p.q_values, np.float32).reshape(n, qa)
            data.q_values = q
        if any(p is not None and p.attention_columns for p in pols):
            a = np.full((t1, n, m), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.attention) == n * m:
                    a[i] = np.array(p.attention, np.float32).reshape(n, m)
            data.attention = a
        d = next((len(p.feature) for p in pols if p is not None and len(p.feature)), 0)
        if d:
            f = np.full((t1, d), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.feature) == d:
                    f[i] = np.array(p.feature, np.float32)
            data.feature = f
        pa = next(
            (p.action_probs_columns for p in pols if p is not None and p.action_probs_columns), 0
        )
        if pa:
            pr = np.full((t1, n, pa), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.action_probs) == n * pa:
                    pr[i] = np.array(p.action_probs, np.float32).reshape(n, pa)
            data.action_probs = pr
        if any(p is not None and len(p.values) for p in pols):
            v = np.full((t1, n), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.values) == n:
                    v[i] = np.array(p.values, np.float32)
            data.values = v
    return data
