"""Episode metadata and the JSON helpers the writers share.

Split out of :mod:`recorders.writer` (which still exports ``EpisodeMeta`` and
``coerce_meta``).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pepcrl_tools.sim.config import Scenario, SimConfig
from recorders.errors import LogError

EpisodeKind = Literal["train", "test", "eval"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class EpisodeMeta:
    """Who and what an episode is; written once at its start on ``/episode/meta``."""

    run_id: str
    """The run this episode belongs to."""
    episode_id: int
    """Index of the episode within its run (unique per run)."""
    seed: int
    """The seed the world was reset with."""
    map_name: str
    """Name of the road network (e.g. 'grid3x3')."""
    map_sha256: str
    """sha256 of the network's net.xml bytes."""
    scenario: str
    """'P{N}-E{M}'."""
    n_pursuers: int
    """N."""
    n_evaders: int
    """M."""
    algo: str
    """The policy that drove the pursuers ('greedy', 'pepcrl', ...)."""
    kind: EpisodeKind
    """'train', 'test' or 'eval'."""
    epoch: int = -1
    """Training epoch, -1 if none."""
    detail: str = "full"
    """SimConfig.detail the frames were produced at."""
    sim_config: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """SimConfig.to_dict() of the world."""
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """Anything else worth keeping (JSON-serializable)."""


def coerce_meta(meta: EpisodeMeta | Mapping[str, Any] | Any) -> EpisodeMeta:
    """Accept an :class:`EpisodeMeta`, a dict or any dataclass with the same fields."""
    if isinstance(meta, EpisodeMeta):
        return meta
    if dataclasses.is_dataclass(meta) and not isinstance(meta, type):
        data = {f.name: getattr(meta, f.name) for f in dataclasses.fields(meta)}
    elif isinstance(meta, Mapping):
        data = dict(meta)
    else:
        raise LogError(f"episode meta: expected a dict or dataclass, got {type(meta).__name__}")
    scenario = data.get("scenario")
    if isinstance(scenario, Scenario):
        data["scenario"] = scenario.name
        data.setdefault("n_pursuers", scenario.n_pursuers)
        data.setdefault("n_evaders", scenario.n_evaders)
    elif isinstance(scenario, str) and ("n_pursuers" not in data or "n_evaders" not in data):
        parsed = Scenario.parse(scenario)
        data.setdefault("n_pursuers", parsed.n_pursuers)
        data.setdefault("n_evaders", parsed.n_evaders)
    cfg = data.get("sim_config")
    if isinstance(cfg, SimConfig):
        data["sim_config"] = cfg.to_dict()
        data.setdefault("detail", cfg.detail)
    elif cfg is None:
        data["sim_config"] = {}
    if data.get("extra") is None:
        data["extra"] = {}
    names = {f.name for f in dataclasses.fields(EpisodeMeta)}
    unknown = set(data) - names
    if unknown:
        extra = dict(data.get("extra") or {})
        extra.update({k: data.pop(k) for k in sorted(unknown)})
        data["extra"] = extra
    try:
        return EpisodeMeta(**data)
    except TypeError as exc:
        raise LogError(f"episode meta: {exc}") from None


def _json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    raise TypeError(f"not JSON-serializable: {type(obj).__name__}")


def _net_bytes(net_xml: bytes | str | Path | None) -> bytes | None:
    if net_xml is None or isinstance(net_xml, bytes):
        return net_xml
    path = Path(net_xml)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot read the network to attach: {exc.strerror}") from None
