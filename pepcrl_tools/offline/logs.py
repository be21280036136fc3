"""Logged episodes as learner input: G's entries rebuilt from recorded frames, streamed.

Frame semantics of the log (:mod:`recorders`): frame t's ``pursuer_action`` and
``pursuer_target`` are the decision that *led to* frame t (made on frame t-1), while the
policy outputs logged with frame t (W_g, Q) were computed *on* frame t. So the decision
made on frame t < T is frame t+1's (action, target). On the last frame T no action is
applied, but its targets enter G (they build s' of the last transition):

* with logged attention (the PEPCRL family; b-mvp logs its one-hot), they are read
  from frame T's W_g by :func:`~pepcrl_tools.agents.networks.select_targets` under the
  run's ``cognition.target_rule`` (b-mvp: argmax of its one-hot, its nearest target):
  'argmax' takes the first maximum over uncaptured evaders, 'cover' the team
  assignment; -1 when every evader is captured;
* without (heuristics, b-mvp), frame T's logged target where that evader is still free,
  else the nearest free evader by straight-line distance (-1 when none is left).

Episodes are built with :class:`~pepcrl_tools.agents.buffer.EpisodeBuilder`, the path
online training uses, so a logged training episode gives G the bytes it had online.
:func:`stream_episodes` reads a bounded number of episodes per pass over a file.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import numpy as np

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.buffer import EpisodeArrays, EpisodeBuilder
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import select_targets
from pepcrl_tools.agents.pepcrl import LearnerSpec
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.types import StepFrame
from recorders import EpisodeData, EpisodeRef, Run, open_run

log = logging.getLogger(__name__)

CHUNK_EPISODES = 16
"""Episodes decoded per pass over a file (memory: about this many episodes' frames)."""


class OfflineInputError(ValueError):
    """Logs that cannot feed an offline learner (one line, for the CLI)."""


def target_rule(manifest: dict[str, Any]) -> str:
    """How a run's policy read its targets from W_g (see module): its cognition config's
    ``target_rule`` for pepcrl and a-mvp, 'argmax' for the rest."""
    tc = manifest.get("train_config") or {}
    if not registry.uses_attention(tc.get("algo", "pepcrl")):
        return "argmax"
    return CognitionConfig.from_dict(manifest.get("cognition_config") or {}).target_rule


def last_frame_targets(data: EpisodeData, t: int, rule: str = "argmax") -> np.ndarray:
    """int64 (N,): the targets decided on frame ``t`` from its logged outputs (see module)."""
    cap = np.asarray(data.evader_captured[t], dtype=bool)
    n = data.pursuer_lane.shape[1]
    if cap.all():
        return np.full(n, -1, dtype=np.int64)
    att = data.attention[t] if data.attention is not None else None
    if att is not None and np.isfinite(att).all():
        return select_targets(att.astype(np.float32), cap, rule).astype(np.int64)
    logged = np.asarray(data.pursuer_target[t], dtype=np.int64)
    free = np.flatnonzero(~cap)
    d = np.linalg.norm(
        data.pursuer_xy[t].astype(np.float64)[:, None, :]
        - data.evader_xy[t].astype(np.float64)[None, free, :],
        axis=2,
    )
    nearest = free[d.argmin(axis=1)]
    ok = (logged >= 0) & (logged < cap.shape[0])
    ok[ok] = ~cap[logged[ok]]
    return np.where(ok, logged, nearest).astype(np.int64)


def episode_arrays(data: EpisodeData, map_enc: MapEncoding, rule: str = "argmax") -> EpisodeArrays:
    """One logged episode as G's :class:`EpisodeArrays` (decisions per the module doc;
    ``rule``: :func:`target_rule` of its run)."""
    builder = EpisodeBuilder(map_enc)
    last = data.n_frames - 1
    for t in range(last + 1):
        frame = SimpleNamespace(
            pursuer_lane=data.pursuer_lane[t],
            pursuer_pos=data.pursuer_pos[t],
            evader_lane=data.evader_lane[t],
            evader_pos=data.evader_pos[t],
            bv=data.bv[t],
            evader_captured=data.evader_captured[t],
            pursuer_reward=data.pursuer_reward[t],
            terminated=bool(data.terminated[t]),
        )
        if t < last:
            actions, targets = data.pursuer_action[t + 1], data.pursuer_target[t + 1]
        else:
            actions, targets = data.pursuer_action[t], last_frame_targets(data, t, rule)
        builder.add(cast(StepFrame, frame), actions, targets)
    return builder.finish()


@dataclass(kw_only=True)
class LoggedRun:
    """One run opened for offline use: its usable episodes and what was skipped."""

    path: Path
    run: Run
    refs: list[EpisodeRef]
    """Complete episodes with at least one transition, in recording order."""
    skipped: list[str] = field(default_factory=list)
    """One line per episode or file left out (partial episodes are named)."""

    @property
    def manifest(self) -> dict[str, Any]:
        return self.run.manifest


def open_logged(path: str | Path, *, kinds: Sequence[str] | None = None) -> LoggedRun:
    """Open a run (folder or file) and pick its usable episodes (``kinds``: all if None)."""
    run = open_run(path)
    skipped = list(run.problems)
    refs = []
    for r in run.episodes:
        if kinds is not None and r.kind not in kinds:
            continue
        if r.steps < 1 or r.frames < 2:
            skipped.append(f"{r.file}: episode {r.episode_id} has no transition; skipped")
            continue
        refs.append(r)
    return LoggedRun(path=Path(path), run=run, refs=refs, skipped=skipped)


def map_encoding(run: Run) -> tuple[MapEncoding, RoadNetwork]:
    net = RoadNetwork.from_bytes(run.network_xml(), name=f"{run.path}:net.xml")
    return MapEncoding.from_network(net), net


def learner_spec(manifest: dict[str, Any], **train_overrides: Any) -> LearnerSpec:
    """The learner of a training run's manifest (defaults for configs it lacks)."""
    try:
        n, m = int(manifest["n_pursuers"]), int(manifest["n_evaders"])
    except (KeyError, TypeError, ValueError):
        raise OfflineInputError("manifest lacks n_pursuers/n_evaders") from None
    tc = manifest.get("train_config")
    train = TrainConfig.from_dict(tc) if tc else TrainConfig()
    if train_overrides:
        train = TrainConfig.from_dict({**train.to_dict(), **train_overrides})
    dqn, pn, cog = (manifest.get(k) for k in ("dqn_config", "pn_config", "cognition_config"))
    spec = LearnerSpec(
        n_pursuers=n,
        n_evaders=m,
        cognition=CognitionConfig.from_dict(cog) if cog else CognitionConfig(),
        dqn=DQNConfig.from_dict(dqn) if dqn else DQNConfig(),
        pn=PNConfig.from_dict(pn) if pn else PNConfig(),
        train=train,
    )
    if not registry.is_baseline(train.algo):
        return spec
    algo_cfg = registry.config_class(train.algo).from_dict(manifest.get("algo_config") or {})
    return registry.make_spec(spec, algo_cfg)


def stream_episodes(
    lr: LoggedRun,
    map_enc: MapEncoding,
    refs: Iterable[EpisodeRef] | None = None,
    *,
    chunk: int = CHUNK_EPISODES,
    on_episode: Callable[[EpisodeRef], None] | None = None,
) -> Iterator[tuple[EpisodeRef, EpisodeArrays]]:
    """(ref, arrays) for ``refs`` (default: the usable ones) in order, decoding at most
    ``chunk`` episodes of one file at a time."""
    todo = list(lr.refs if refs is None else refs)
    rule = target_rule(lr.manifest)
    i = 0
    while i < len(todo):
        j = i + 1
        while j < len(todo) and j - i < chunk and todo[j].file == todo[i].file:
            j += 1
        for data in lr.run.iter_episode_data(todo[i:j], background=False, policy=True):
            arrays = episode_arrays(data, map_enc, rule)
            if on_episode is not None:
                on_episode(data.ref)
            yield data.ref, arrays
            del data
        i = j
