"""The handle of one open episode: frames batched, encoded and written to its log.

Split out of :mod:`recorders.writer` (which still exports ``EpisodeWriter``); the
format, time base, batching and crash-safety rules are in that module's docstring.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pepcrl_tools.sim.types import EpisodeSummary, StepFrame
from recorders import stepcodec
from recorders.errors import LogError
from recorders.meta import EpisodeMeta
from recorders.schema import MESSAGES, capture_messages, encode_background
from recorders.step_batch import encode_steps

if TYPE_CHECKING:
    from recorders.writer import LogWriter


class EpisodeWriter:
    """The handle of one open episode; made by ``begin_episode``."""

    def __init__(self, log: LogWriter, meta: EpisodeMeta, clock0: int) -> None:
        self._log = log
        self.meta = meta
        self._clock0 = clock0
        self._last_step = -1
        self.frames = 0
        self._done = False
        self._n = int(meta.n_pursuers)
        self._m = int(meta.n_evaders)
        self._id = int(meta.episode_id)
        self._pending: list[tuple[StepFrame, Any, Any, Any, Any]] = []

    def write_step(
        self,
        frame: StepFrame,
        q_values: np.ndarray | None = None,
        attention: np.ndarray | None = None,
        feature: np.ndarray | None = None,
        action_probs: np.ndarray | None = None,
        values: np.ndarray | None = None,
    ) -> None:
        """Record one frame (step 0 is the reset state) and the policy's optional outputs:
        ``q_values`` (N, 3), ``attention`` W_g (N, M), ``feature`` F (D,), an actor's
        ``action_probs`` (N, 3) and a critic's ``values`` (N,) (schema 1.2)."""
        if self._done:
            raise LogError(f"episode {self._id} has already ended")
        step = int(frame.step)
        if step <= self._last_step:
            raise LogError(f"episode {self._id}: step {step} after step {self._last_step}")
        n, m = self._n, self._m
        if frame.pursuer_lane.shape != (n,) or frame.evader_lane.shape != (m,):
            raise LogError(
                f"episode {self._id}: frame has {frame.pursuer_lane.shape[0]} pursuers and "
                f"{frame.evader_lane.shape[0]} evaders, meta says {n} and {m}"
            )
        q = a = f = None
        if q_values is not None:
            q = np.array(q_values, np.float32)
            if q.ndim != 2 or q.shape[0] != n:
                raise LogError(f"episode {self._id}: q_values shape {q.shape}, want ({n}, A)")
        if attention is not None:
            a = np.array(attention, np.float32)
            if a.shape != (n, m):
                raise LogError(f"episode {self._id}: attention shape {a.shape}, want {(n, m)}")
        if feature is not None:
            f = np.array(feature, np.float32).ravel()
        extra = None
        if action_probs is not None or values is not None:
            pr = None if action_probs is None else np.array(action_probs, np.float32)
            v = None if values is None else np.array(values, np.float32).ravel()
            if pr is not None and (pr.ndim != 2 or pr.shape[0] != n):
                raise LogError(f"episode {self._id}: action_probs shape {pr.shape}, want ({n}, A)")
            if v is not None and v.shape != (n,):
                raise LogError(f"episode {self._id}: values shape {v.shape}, want ({n},)")
            extra = (pr, v)
        self._pending.append((frame, q, a, f, extra))
        self._last_step = step
        self.frames += 1
        self._log._now = self._clock0 + step
        if len(self._pending) >= self._log.batch_frames:
            self._drain()

    def _drain(self) -> None:
        """Encode the frames held since the last drain and write every frame's messages
        in frame order: by the compiled codec where it can be had
        (:mod:`recorders.stepcodec`), else, and from any frame it does not read on, their
        ``Step`` messages in one batch (:func:`recorders.step_batch.encode_steps`), then
        each message through the MCAP writer. The bytes are the same."""
        pending, self._pending = self._pending, []
        if not pending:
            return
        frames = [p[0] for p in pending]
        policy = None
        if any(q is not None or a is not None or f is not None or extra is not None
               for _, q, a, f, extra in pending):  # fmt: skip
            policy = [
                None
                if q is None and a is None and f is None and extra is None
                else self._policy(int(frame.step), q, a, f, extra).SerializeToString()
                for frame, q, a, f, extra in pending
            ]
        start = part = 0
        lib = stepcodec.library()
        if lib is not None:
            start, part = self._log._write_records(lib, frames, self._id, self._clock0, policy)
        if start < len(frames):
            self._drain_python(frames[start:], part, None if policy is None else policy[start:])

    def _drain_python(self, frames: list[StepFrame], part: int, policy: list[Any] | None) -> None:
        """The drain's messages in Python, from message ``part`` of the first frame
        (0: its Step, 1: its Background, 2: its policy outputs)."""
        steps = encode_steps(frames, self._id)
        log = self._log
        for j, (frame, data) in enumerate(zip(frames, steps, strict=True)):
            skip = part if j == 0 else 0
            step = int(frame.step)
            clock = self._clock0 + step
            if skip < 1:
                log._write_bytes("/episode/step", data, clock)
            if frame.background_xy is not None and skip < 2:
                bg = encode_background(self._id, step, frame.background_xy)
                log._write_bytes("/episode/background", bg, clock)
            if policy is not None and policy[j] is not None:
                log._write_bytes("/episode/policy", policy[j], clock)

    def _policy(
        self,
        step: int,
        q: np.ndarray | None,
        a: np.ndarray | None,
        f: np.ndarray | None,
        extra: tuple[np.ndarray | None, np.ndarray | None] | None,
    ) -> Any:
        pol = MESSAGES["PolicyOutput"](episode_id=self._id, step=step)
        if extra is not None:
            pr, v = extra
            if pr is not None:
                pol.action_probs.extend(pr.ravel().tolist())
                pol.action_probs_columns = pr.shape[1]
            if v is not None:
                pol.values.extend(v.tolist())
        if q is not None:
            pol.q_values.extend(q.ravel().tolist())
            pol.q_columns = q.shape[1]
        if a is not None:
            pol.attention.extend(a.ravel().tolist())
            pol.attention_columns = a.shape[1]
        if f is not None:
            pol.feature.extend(f.tolist())
        return pol

    def end(self, summary: EpisodeSummary) -> None:
        """Write the summary; the episode is durable on disk when this returns."""
        if self._done:
            raise LogError(f"episode {self._id} has already ended")
        self._drain()
        last = self._clock0 + max(self._last_step, 0)
        msg = MESSAGES["EpisodeSummary"](
            episode_id=self._id,
            steps=int(summary.steps),
            success=bool(summary.success),
            captures=capture_messages(summary.captures),
            reward_per_agent=np.asarray(summary.reward_per_agent, np.float32).ravel().tolist(),
            teleports=int(summary.teleports),
            agent_teleports=int(summary.agent_teleports),
            wall_time_s=float(summary.wall_time_s) if self._log.wall_times else 0.0,
            pursuer_still_steps=np.asarray(summary.pursuer_still_steps, np.int64).tolist(),
            evader_still_steps=np.asarray(summary.evader_still_steps, np.int64).tolist(),
            collisions=int(summary.collisions),
            agent_collisions=int(summary.agent_collisions),
            background_unjams=int(summary.background_unjams),
            sumo_warnings=int(summary.sumo_warnings),
        )
        self._log._write("/episode/summary", msg, last)
        self._done = True
        self._log._episode_done(self, last)
        self._log._flush_episode()

    def abort(self, reason: str = "aborted") -> None:
        """Mark the episode as partial (it is then skipped by readers and named as dropped)."""
        if self._done:
            return
        self._drain()
        last = self._clock0 + max(self._last_step, 0)
        msg = MESSAGES["EpisodeAborted"](
            episode_id=self._id, frames_written=self.frames, reason=reason
        )
        self._log._write("/episode/aborted", msg, last)
        self._done = True
        self._log._episode_done(self, last)
        self._log._flush_episode()
