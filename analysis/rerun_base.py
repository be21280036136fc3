"""What the view knows about an episode, and the base that sends it to a stream."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from analysis.rerun_style import CONGESTED, Detail


@dataclass(frozen=True, kw_only=True)
class EpisodeInfo:
    """What the view shows about an episode, read from the reader's ``EpisodeRef``."""

    episode_id: int = 0
    kind: str = "eval"
    epoch: int = -1
    seed: int = 0
    map_name: str = "?"
    scenario: str = "?"
    algo: str = "?"
    steps: int = 0
    success: bool = False
    captures: tuple[tuple[int, int, tuple[int, ...]], ...] = ()
    run_id: str = ""
    wall_time_s: float | None = None

    @classmethod
    def from_ref(cls, ref: Any, **extra: Any) -> EpisodeInfo:
        def get(name: str, default: Any) -> Any:
            value = getattr(ref, name, default)
            return default if value is None else value

        caps = []
        for cap in get("captures", ()):
            if isinstance(cap, tuple | list):
                step, evader, capturers = cap
            else:  # a record object
                step, evader, capturers = cap.step, cap.evader, cap.capturers
            caps.append((int(step), int(evader), tuple(int(c) for c in capturers)))
        wall = get("wall_time_s", None)
        return cls(
            episode_id=int(get("episode_id", 0)),
            kind=str(get("kind", "eval")),
            epoch=int(get("epoch", -1)),
            seed=int(get("seed", 0)),
            map_name=str(get("map_name", "?")),
            scenario=str(get("scenario", "?")),
            algo=str(get("algo", "?")),
            steps=int(get("steps", 0)),
            success=bool(get("success", False)),
            captures=tuple(caps),
            run_id=str(get("run_id", "")),
            wall_time_s=float(wall) if wall else None,
            **extra,
        )


@dataclass(kw_only=True)
class ViewStats:
    """What went into a recording: rows sent per entity path, and the time it took."""

    rows: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    has_attention: bool = False
    has_q_values: bool = False
    has_action_probs: bool = False
    has_values: bool = False
    has_background: bool = False
    has_training: bool = False


class LoggerBase:
    """The stream, the episode's two timelines and the row counts, shared by every part."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        detail: Detail = "full",
        congested: int = CONGESTED,
        trail_stride: int = 5,
        label_merge_m: float = 40.0,
    ) -> None:
        self.rec = rec
        self.label_merge_m = float(label_merge_m)  # closer agents share one map label
        self._map_extent = 0.0
        self.detail = detail
        self.congested = congested
        self.trail_stride = max(1, int(trail_stride))
        self.stats = ViewStats()
        self._indexes: list[rr.TimeColumn] = []
        self._step = np.zeros(0, dtype=np.int64)
        self._sim_time = np.zeros(0)

    # -- helpers
    def _static(self, path: str, *archetypes: Any) -> None:
        self.rec.log(path, *archetypes, static=True)
        self.stats.rows.setdefault(path, 0)

    def _columns(self, path: str, columns: Iterable[Any], rows: np.ndarray | None = None) -> None:
        """Send columns on the episode timelines; ``rows`` picks a subset of frames."""
        if rows is None:
            indexes = self._indexes
            n = len(self._step)
        else:
            indexes = [
                rr.TimeColumn("step", sequence=self._step[rows]),
                rr.TimeColumn("sim_time", duration=self._sim_time[rows]),
            ]
            n = int(np.size(self._step[rows]))
        if n == 0:
            return
        self.rec.send_columns(path, indexes=indexes, columns=columns)
        self.stats.rows[path] = self.stats.rows.get(path, 0) + n
