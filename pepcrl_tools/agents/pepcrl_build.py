"""PEPCRL-MVP's learner spec, its seeded networks, and policies rebuilt from weights or
from a checkpoint folder."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pepcrl_tools.agents.checkpoint import (
    CheckpointError,
    read_state_file,
)
from pepcrl_tools.agents.config import (
    CognitionConfig,
    DQNConfig,
    PNConfig,
    TrainConfig,
)
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import (
    CognitionNet,
    RouteHeadQNet,
    StackedQNet,
    state_dim,
)
from pepcrl_tools.agents.pepcrl_policy import PEPCRLPolicy
from pepcrl_tools.agents.pn import PrioritizationNet

CHECKPOINT_FORMAT = 1
"""Version of the checkpoint files' layout (their ``format`` field)."""


# ---------------------------------------------------------------------------- spec
@dataclass(frozen=True, kw_only=True)
class LearnerSpec:
    """Everything that fixes the learner's shapes and settings (stored in checkpoints)."""

    n_pursuers: int
    n_evaders: int
    cognition: CognitionConfig = field(default_factory=CognitionConfig)
    dqn: DQNConfig = field(default_factory=DQNConfig)
    pn: PNConfig = field(default_factory=PNConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_pursuers": self.n_pursuers,
            "n_evaders": self.n_evaders,
            "cognition": self.cognition.to_dict(),
            "dqn": self.dqn.to_dict(),
            "pn": self.pn.to_dict(),
            "train": self.train.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LearnerSpec:
        return cls(
            n_pursuers=int(d["n_pursuers"]),
            n_evaders=int(d["n_evaders"]),
            cognition=CognitionConfig.from_dict(d["cognition"]),
            dqn=DQNConfig.from_dict(d["dqn"]),
            pn=PNConfig.from_dict(d["pn"]),
            train=TrainConfig.from_dict(d["train"]),
        )


def _seed_for(seed: int, *path: int) -> int:
    return int(np.random.SeedSequence([seed, *path]).generate_state(1, dtype=np.uint32)[0])


def discounts(gamma: float, mode: str, duration: np.ndarray) -> torch.Tensor:
    """(B,) float32 bootstrap discounts of B transitions of ``duration`` steps each:
    γ^duration for ``DQNConfig.discount`` 'step', else γ (pepcrl and the baselines)."""
    if mode == "step":
        steps = torch.from_numpy(np.asarray(duration, np.int64)).to(torch.float64)
        return torch.pow(torch.tensor(gamma, dtype=torch.float64), steps).to(torch.float32)
    return torch.full((len(duration),), gamma)


def uses_route(spec: LearnerSpec, map_enc: MapEncoding) -> bool:
    """The states carry the route features: asked for, and the map has a route table."""
    return bool(spec.dqn.route_features) and map_enc.route is not None


def build_networks(
    spec: LearnerSpec, map_enc: MapEncoding
) -> tuple[CognitionNet, StackedQNet, StackedQNet, PrioritizationNet]:
    """Fresh cognition, online and target Q-networks and PN, all from spec.train.seed."""
    seed = spec.train.seed
    cog = CognitionNet(
        n_lanes=map_enc.n_lanes,
        loc_dim=map_enc.loc_dim,
        n_evaders=spec.n_evaders,
        cfg=spec.cognition,
        generator=torch.Generator().manual_seed(_seed_for(seed, 1)),
    )
    s_dim = state_dim(
        map_enc.loc_dim,
        spec.cognition.feature_dim,
        spec.n_evaders,
        route=uses_route(spec, map_enc),
    )
    # the per-turn head reads the route features: without them, the plain head
    net_class = RouteHeadQNet if spec.dqn.route_head and uses_route(spec, map_enc) else StackedQNet
    q = net_class(
        n_agents=spec.n_pursuers,
        in_dim=s_dim,
        hidden=spec.dqn.hidden,
        generator=torch.Generator().manual_seed(_seed_for(seed, 2)),
    )
    q_target = net_class(
        n_agents=spec.n_pursuers,
        in_dim=s_dim,
        hidden=spec.dqn.hidden,
        generator=torch.Generator().manual_seed(_seed_for(seed, 2)),
    )
    q_target.load_state_dict(q.state_dict())
    for p in q_target.parameters():
        p.requires_grad_(False)
    pn = PrioritizationNet(
        transition_dim=2 * map_enc.loc_dim + 5,
        n_params=q.params_per_agent,
        cfg=spec.pn,
        generator=torch.Generator().manual_seed(_seed_for(seed, 3)),
        proj_seed=_seed_for(seed, 4),
    )
    return cog, q, q_target, pn


def make_policy(
    spec: LearnerSpec, map_enc: MapEncoding, cognition: CognitionNet, q_net: StackedQNet
) -> PEPCRLPolicy:
    """The policy of a spec over given networks (shared with the learner, not copied)."""
    return PEPCRLPolicy(
        map_enc=map_enc,
        n_pursuers=spec.n_pursuers,
        n_evaders=spec.n_evaders,
        algo=spec.train.algo,
        cognition=cognition,
        q_net=q_net,
        decision=spec.dqn.decision,
        route=uses_route(spec, map_enc),
        target_rule=spec.cognition.target_rule,
    )


def policy_from_weights(
    spec: dict[str, Any],
    map_enc: MapEncoding,
    cognition: dict[str, torch.Tensor],
    q_net: dict[str, torch.Tensor],
) -> PEPCRLPolicy:
    """A policy with given weights (what a rollout worker rebuilds each epoch)."""
    lspec = LearnerSpec.from_dict(spec)
    cog, q, _, _ = build_networks(lspec, map_enc)
    cog.load_state_dict(cognition)
    q.load_state_dict(q_net)
    cog.eval()
    return make_policy(lspec, map_enc, cog, q)


def load_policy(checkpoint_dir: Path) -> PEPCRLPolicy:
    """Rebuild a :class:`PEPCRLPolicy` from one checkpoint set (an ``epoch_*`` folder)."""
    d = Path(checkpoint_dir)
    cog_path = d / "cognition.ckpt"
    if not cog_path.is_file():
        raise CheckpointError(f"{d}: no cognition.ckpt (expected an epoch_* checkpoint folder)")
    cog_t, meta = read_state_file(cog_path)
    spec = LearnerSpec.from_dict(meta["spec"])
    map_enc = MapEncoding.from_tensors(cog_t)
    cog, q, _, _ = build_networks(spec, map_enc)
    cog.load_state_dict({k[4:]: v for k, v in cog_t.items() if k.startswith("net.")})
    for n in range(spec.n_pursuers):
        path = d / f"pursuer_{n}.ckpt"
        if not path.is_file():
            raise CheckpointError(f"{d}: missing {path.name}")
        t, m = read_state_file(path)
        if m.get("epoch") != meta.get("epoch"):
            raise CheckpointError(
                f"{path.name} is from epoch {m.get('epoch')}, not {meta.get('epoch')}"
            )
        q.load_agent_state(n, {k[7:]: v for k, v in t.items() if k.startswith("online.")})
    cog.eval()
    return make_policy(spec, map_enc, cog, q)
