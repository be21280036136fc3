"""The handle of one open episode: frames batched, encoded and written to its log.

Split out of :mod:`recorders.writer` (which still exports ``EpisodeWriter``); the
format, time base, batching and crash-safety rules are in that module's docstring.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pepcrl_tools.procs import section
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
        """Frames for the Python path (from message ``_pending_part`` of the first)."""
        self._pending_part = 0
        # the compiled codec's records not yet handed to the MCAP writer (recorders.stepcodec)
        self._codec = log._codec
        self._channels = (
            log._channels["/episode/step"],
            log._channels["/episode/background"],
            log._channels["/episode/policy"],
        )
        self._buf = bytearray()
        self._rows = np.empty(0 if self._codec is None else 3 * 1024, np.uint64)
        self._held = 0
        """Records in ``_buf`` (rows of ``_rows``)."""
        self._seqs = np.zeros(3, np.int64)
        self._room = 0

    @section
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
                raise LogError(
                    f"episode {self._id}: action_probs shape {pr.shape}, want ({n}, A)"
                )
            if v is not None and v.shape != (n,):
                raise LogError(f"episode {self._id}: values shape {v.shape}, want ({n},)")
            extra = (pr, v)
        self._last_step = step
        self.frames += 1
        self._log._now = self._clock0 + step
        if self._codec is not None and not self._pending:
            part = self._compiled(frame, q, a, f, extra)
            if part >= 3:
                return
            self._pending_part = part  # (from here on, Python, up to the next drain)
        self._pending.append((frame, q, a, f, extra))
        if len(self._pending) >= self._log.batch_frames:
            self._drain()

    def _compiled(self, frame: StepFrame, q: Any, a: Any, f: Any, extra: Any) -> int:
        """A frame's messages through the compiled codec, into the records it holds until
        its chunk fills or the next drain; returns the message it stopped at (3: all)."""
        log = self._log
        policy = None
        if q is not None or a is not None or f is not None or extra is not None:
            policy = self._policy(int(frame.step), q, a, f, extra).SerializeToString()
        part = 0
        while True:
            if not self._held:  # (nothing else writes to the chunk while records are held)
                if log._closed:
                    raise LogError("log writer is closed")
                self._room = log._mcap.room()
                self._seqs[:] = [log._seq.get(c, 0) for c in self._channels]
            if self._rows.size < 3 * (self._held + 3):
                self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
            self._held, part, full = self._codec.append(  # type: ignore[union-attr]
                self._buf, self._rows, self._held, frame, part, self._id, self._clock0,
                self._channels, self._seqs, policy, stepcodec.capture_tail, self._room,
            )  # fmt: skip
            if not full:
                return part
            self._hand_over()  # (the chunk is full: it closes after the last record)
            if part >= 3:
                return part

    def _hand_over(self) -> None:
        """The compiled codec's records to the MCAP writer (which closes the chunk if they
        filled it), and the channels' sequence numbers back to the log."""
        if not self._held:
            return
        log = self._log
        rows = self._rows[: 3 * self._held].reshape(self._held, 3)
        data, self._buf, self._held = self._buf, bytearray(), 0
        for c, seq in zip(self._channels, self._seqs.tolist(), strict=True):
            log._seq[c] = seq
        log._mcap.add_records(data, rows)

    def _drain(self) -> None:
        """Write every message of the frames written so far, in frame order: the records
        the compiled codec holds (:mod:`recorders.stepcodec`), then the frames held for
        the Python path, their ``Step`` messages encoded in one batch
        (:func:`recorders.step_batch.encode_steps`) and each message written through the
        MCAP writer. The bytes are the same either way."""
        self._hand_over()
        pending, self._pending = self._pending, []
        if not pending:
            return
        policy = [
            None
            if q is None and a is None and f is None and extra is None
            else self._policy(int(frame.step), q, a, f, extra).SerializeToString()
            for frame, q, a, f, extra in pending
        ]
        part, self._pending_part = self._pending_part, 0
        self._drain_python([p[0] for p in pending], part, policy)

    def _drain_python(self, frames: list[StepFrame], part: int, policy: list[Any]) -> None:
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
            if policy[j] is not None and skip < 3:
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

    @section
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

    @section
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
