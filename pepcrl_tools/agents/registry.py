"""Algorithm name -> its learner, policy, config and checkpoint loader.

PEPCRL-MVP and its ablations (``pepcrl``, ``a-mvp``, ``b-mvp``) live in
:mod:`pepcrl_tools.agents.pepcrl`; each baseline is one module that defines

* ``Config``: its frozen settings (a :class:`~pepcrl_tools.agents.baseline.BaselineConfig`);
* ``Learner``: a :class:`~pepcrl_tools.agents.baseline.BaselineLearner`;
* ``DEFAULTS``: the :class:`~pepcrl_tools.agents.config.DQNConfig` fields it sets
  differently from PEPCRL's Table II (its paper's learning rate, τ, batch, ...).

The training loop, the replay and the CLI ask this module, never a baseline directly.
Modules are imported on first use (torch stays out of the CLI's start-up).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pepcrl_tools.agents.encoding import MapEncoding

PEPCRL_FAMILY: tuple[str, ...] = ("pepcrl", "a-mvp", "b-mvp")
ATTENTION_ALGOS: frozenset[str] = frozenset({"pepcrl", "a-mvp"})
"""Algorithms whose targets come from progression cognition's group attention W_g.
b-mvp (the ablation without it) and every baseline target the nearest evader."""
PN_ALGOS: frozenset[str] = frozenset({"pepcrl", "b-mvp"})
"""Algorithms that draw their personal sets through the prioritization network (a-mvp is
the ablation without it)."""
BASELINES: dict[str, str] = {
    "dqn": "pepcrl_tools.agents.dqn",
    "ppo": "pepcrl_tools.agents.ppo",
    "ddpg": "pepcrl_tools.agents.ddpg",
    "maddpg": "pepcrl_tools.agents.maddpg",
    "td3-dmap": "pepcrl_tools.agents.td3_dmap",
    "t3omvp": "pepcrl_tools.agents.t3omvp",
}
"""Baseline name -> module (the order of issue 13)."""

CHECKPOINT_AGENT_IDS: dict[str, int] = {
    "pn": -1,
    "cognition": -2,
    "actor": -3,
    "critic": -4,
    "mixer": -5,
    "agent": -6,
}
"""The log's agent id of a checkpoint file that is not ``pursuer_<n>`` (n >= 0)."""


def is_baseline(algo: str) -> bool:
    return algo in BASELINES


def uses_attention(algo: str) -> bool:
    """True where W_g picks the targets (:data:`ATTENTION_ALGOS`)."""
    return algo in ATTENTION_ALGOS


def uses_pn(algo: str) -> bool:
    """True where the PN draws the personal sets (:data:`PN_ALGOS`)."""
    return algo in PN_ALGOS


def module(algo: str) -> ModuleType:
    """The baseline's module (raises KeyError for anything else)."""
    return importlib.import_module(BASELINES[algo])


def config_class(algo: str) -> Any:
    return module(algo).Config


def dqn_defaults(algo: str) -> dict[str, Any]:
    """DQNConfig fields the algorithm sets by default (empty for the PEPCRL family)."""
    return dict(getattr(module(algo), "DEFAULTS", {})) if is_baseline(algo) else {}


def make_spec(base: Any, algo_cfg: Any | None = None) -> Any:
    """A :class:`LearnerSpec` for the PEPCRL family; a :class:`BaselineSpec` (with the
    algorithm's config, default if None) for a baseline."""
    algo = base.train.algo
    if not is_baseline(algo):
        return base
    from pepcrl_tools.agents.baseline import BaselineSpec

    cfg = algo_cfg if algo_cfg is not None else config_class(algo)()
    return BaselineSpec(n_pursuers=base.n_pursuers, n_evaders=base.n_evaders,
                        cognition=base.cognition, dqn=base.dqn, pn=base.pn, train=base.train,
                        algo_cfg=cfg)  # fmt: skip


def spec_from_dict(d: dict[str, Any]) -> Any:
    """The spec stored in a checkpoint's meta (either kind)."""
    from pepcrl_tools.agents.pepcrl import LearnerSpec

    base = LearnerSpec.from_dict(d)
    algo = base.train.algo
    if not is_baseline(algo):
        return base
    cfg = config_class(algo).from_dict(d.get("algo_config", {}))
    return make_spec(base, cfg)


def make_learner(spec: Any, map_enc: MapEncoding) -> Any:
    """A fresh learner for ``spec`` (PEPCRLLearner or the baseline's Learner)."""
    if is_baseline(spec.train.algo):
        return module(spec.train.algo).Learner(spec, map_enc)
    from pepcrl_tools.agents.pepcrl import PEPCRLLearner

    return PEPCRLLearner(spec, map_enc)


def checkpoint_meta(checkpoint_dir: Path) -> dict[str, Any]:
    from pepcrl_tools.agents.checkpoint import CheckpointError, read_state_file

    d = Path(checkpoint_dir)
    path = d / "cognition.ckpt"
    if not path.is_file():
        raise CheckpointError(f"{d}: no cognition.ckpt (expected an epoch_* checkpoint folder)")
    return read_state_file(path)[1]


def load_policy(checkpoint_dir: Path) -> Any:
    """The greedy policy of one checkpoint set (any algorithm)."""
    from pepcrl_tools.agents.checkpoint import read_state_file
    from pepcrl_tools.agents.encoding import MapEncoding

    meta = checkpoint_meta(checkpoint_dir)
    spec = spec_from_dict(meta["spec"])
    if not is_baseline(spec.train.algo):
        from pepcrl_tools.agents.pepcrl import load_policy as load_pepcrl

        return load_pepcrl(checkpoint_dir)
    t, _ = read_state_file(Path(checkpoint_dir) / "cognition.ckpt")
    map_enc = MapEncoding.from_tensors(t)
    learner = make_learner(spec, map_enc)
    learner.load_checkpoint(checkpoint_dir)
    return learner.policy


def checkpoint_agent_id(name: str) -> int:
    """n for ``pursuer_<n>``, else :data:`CHECKPOINT_AGENT_IDS` (-9: unknown)."""
    if name.startswith("pursuer_"):
        return int(name.split("_", 1)[1])
    return CHECKPOINT_AGENT_IDS.get(name, -9)


def agent_label(agent_id: int) -> str:
    names = {v: k for k, v in CHECKPOINT_AGENT_IDS.items()}
    if agent_id >= 0:
        return f"pursuer {agent_id}"
    name = names.get(agent_id, f"agent {agent_id}")
    return "PN" if name == "pn" else name
