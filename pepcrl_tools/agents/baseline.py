"""What the six baselines share, so each algorithm's own file holds only its algorithm.

Every baseline (``agents/dqn.py``, ``ppo.py``, ``ddpg.py``, ``maddpg.py``,
``td3_dmap.py``, ``t3omvp.py``) runs in PEPCRL-MVP's world with its reward (eq. 14) and
its junction decisions, and like b-mvp has no attention: each pursuer targets its
nearest uncaptured evader. A pursuer's local state is

    s^n = [t / time_scale, loc_n, loc_target(n), F]          (S = 1 + 2d + D)

(no W_g; then its route features toward its target, ``BaselineConfig.route_features``),
and the centralised parts (MADDPG's critics, T3OMVP's mixer) see the global state

    g = [t / time_scale, loc_1..loc_N, loc_e1..loc_eM, captured_1..M, F(, routes_1..N)]

F is the traffic feature of PEPCRL's cognition module (a CNN over RT and an FC over
BV_t, :class:`~pepcrl_tools.agents.networks.CognitionNet`; its attention part is unused),
trained through each baseline's value loss.

Shared here:

* :class:`BaselineSpec`: :class:`~pepcrl_tools.agents.pepcrl.LearnerSpec` plus the
  algorithm's own frozen config (stored in the manifest as ``algo_config`` and in
  every checkpoint);
* :class:`BaselineBuffer`: G (:class:`~pepcrl_tools.agents.buffer.GlobalBuffer`: one
  entry per pursuer and episode, one transition per junction segment) with what
  centralised learners need besides a row's own transition: every pursuer's action on
  the segment's first frame and every pursuer's reward summed over the segment;
* :class:`BaselinePolicy`: per-step inference for all N pursuers in one batched call
  (``act``) and the per-agent reference loop (``act_per_agent``);
* :class:`BaselineLearner`: the parts of a learner that Algorithm 2's loop
  (:class:`~pepcrl_tools.agents.train.Algorithm2`), the replay and the recorders use:
  ``buffer``, ``update(epoch, epsilon=)``, ``explore_rngs``, ``save_checkpoint``.

Sampling: an update draws, for every gradient step and pursuer n, ``batch_size``
transitions uniformly among pursuer n's own transitions in G (row block n of the batch
is pursuer n's); shared networks see all N blocks, per-agent networks their own.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from pepcrl_tools.agents.baseline_buffer import (  # noqa: F401 (re-exported)
    BaselineBuffer,
    JointBatch,
)
from pepcrl_tools.agents.baseline_policy import (  # noqa: F401 (re-exported)
    BaselinePolicy,
    Obs,
    epsilon_greedy,
    global_states,
    gumbel_max,
    hard_gumbel_softmax,
    local_states,
    softmax_np,
)
from pepcrl_tools.agents.checkpoint import (
    CheckpointEntry,
    CheckpointError,
    read_state_file,
    write_cognition_file,
    write_state_file,
)
from pepcrl_tools.agents.config import _Serializable
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import ROUTE_DIM, CognitionNet, clip_stacked_
from pepcrl_tools.agents.pepcrl import LearnerSpec, UpdateRecord, _seed_for
from pepcrl_tools.agents.pepcrl_build import discounts
from pepcrl_tools.sim.config import ConfigError

CHECKPOINT_FORMAT = 1


# ---------------------------------------------------------------------------- config
@dataclass(frozen=True, kw_only=True)
class BaselineConfig(_Serializable):
    """Settings every baseline has; each algorithm's config extends this one."""

    _LEGACY: ClassVar[dict[str, Any]] = {"route_features": False}  # runs from before it

    time_scale: float = 800.0
    """t is divided by this in the states (st = 800 steps of Table I)."""
    route_features: bool = True
    """Append pursuer n's route features (``DQNConfig.route_features``' per-turn road
    distances, ``MapEncoding.route_toward``) to s^n and every pursuer's to g, as
    PEPCRL-MVP's state has them (a fair Table III); T3OMVP puts them in each self token.
    Maps without a turn table go without."""

    def __post_init__(self) -> None:
        if self.time_scale <= 0.0:
            raise ConfigError("algo: time_scale must be > 0")


@dataclass(frozen=True, kw_only=True)
class BaselineSpec(LearnerSpec):
    """A baseline learner's shapes and settings: the shared configs plus its own."""

    algo_cfg: Any = None
    """The algorithm's frozen config (a :class:`BaselineConfig` subclass)."""

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "algo_config": self.algo_cfg.to_dict()}


def global_state_dim(n: int, m: int, loc_dim: int, feature_dim: int) -> int:
    return 1 + (n + m) * loc_dim + m + feature_dim


def local_state_dim(loc_dim: int, feature_dim: int) -> int:
    return 1 + 2 * loc_dim + feature_dim


# ---------------------------------------------------------------------------- records
@dataclass(kw_only=True)
class BaselineUpdateRecord(UpdateRecord):
    """An update of a baseline: the common record (``dqn_loss`` holds the TD, critic or
    value loss; ``pn_scores`` are NaN and ``is_weights`` 1: no prioritization) plus its
    actor loss, its policy entropy and further named per-agent figures."""

    actor_loss: np.ndarray
    """float32 (N,): mean actor (policy) loss on pursuer n's rows (0 without an actor)."""
    entropy: np.ndarray
    """float32 (N,): mean policy entropy on pursuer n's rows (0 without an actor)."""
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    """Named float32 (N,) figures (e.g. PPO's clip fraction, QMIX's mean Q_tot)."""


# ---------------------------------------------------------------------------- learner
class BaselineLearner:
    """The learner side every baseline shares (see the module docstring).

    A subclass sets :attr:`networks` (checkpoint file name -> module; per-agent stacked
    networks whose file name is ``pursuer`` are split into one file per pursuer, like
    PEPCRL's) and implements :meth:`_build` and :meth:`update`."""

    uses_pn: ClassVar[bool] = False
    shared_files: ClassVar[tuple[str, ...]] = ()
    """Files holding one network set for all pursuers (e.g. 'actor', 'critic')."""

    def __init__(self, spec: BaselineSpec, map_enc: MapEncoding) -> None:
        if spec.dqn.decision == "lane":
            raise ConfigError("the baselines decide per junction or per step, not per lane")
        self.spec = spec
        self.cfg = spec.algo_cfg
        self.map = map_enc
        self.algo = spec.train.algo
        self.n = spec.n_pursuers
        self.m = spec.n_evaders
        self._pending = None
        seed = spec.train.seed
        self.feature_net = CognitionNet(
            n_lanes=map_enc.n_lanes, loc_dim=map_enc.loc_dim, n_evaders=spec.n_evaders,
            cfg=spec.cognition, generator=torch.Generator().manual_seed(_seed_for(seed, 1)),
        )  # fmt: skip
        self.feature_opt = torch.optim.Adam(self.feature_net.parameters(), lr=spec.cognition.lr)
        self.buffer = BaselineBuffer(
            self._capacity(),
            reward_scale=spec.pn.reward_scale,
            decision=spec.dqn.decision,
            step_gamma=spec.dqn.gamma if spec.dqn.discount == "step" else None,
        )
        self.rng = np.random.default_rng(_seed_for(seed, 5))
        self.torch_gen = torch.Generator().manual_seed(_seed_for(seed, 10))
        self.route = bool(self.cfg.route_features) and map_enc.route is not None
        extra = ROUTE_DIM if self.route else 0
        self.s_dim = local_state_dim(map_enc.loc_dim, spec.cognition.feature_dim) + extra
        self.g_dim = (global_state_dim(self.n, self.m, map_enc.loc_dim, spec.cognition.feature_dim)
                      + self.n * extra)  # fmt: skip
        self.grad_steps = 0
        self.networks: dict[str, nn.Module] = {}
        self._build(torch.Generator().manual_seed(_seed_for(seed, 2)))
        self.policy: BaselinePolicy = self._make_policy()

    def _capacity(self) -> int:
        return self.spec.train.max_cap

    def _build(self, gen: torch.Generator) -> None:
        raise NotImplementedError

    def _make_policy(self) -> BaselinePolicy:
        raise NotImplementedError

    def policy_kwargs(self) -> dict[str, Any]:
        """What every algorithm's :class:`BaselinePolicy` is built with."""
        return {"map_enc": self.map, "n_pursuers": self.n, "n_evaders": self.m,
                "algo": self.algo, "feature_net": self.feature_net,
                "time_scale": self.cfg.time_scale, "route": self.route}  # fmt: skip

    def update(self, epoch: int, *, epsilon: float = 0.0) -> BaselineUpdateRecord:
        """The off-policy update (DQN, DDPG, MADDPG, TD3-DMAP, T3OMVP): ``updates_per_epoch``
        steps, each on a fresh uniform draw of ``draw_size()`` rows from every pursuer's
        own transitions; the per-step figures become the update record. PPO, on-policy,
        overrides it. It calls the subclass's ``gradient_step(joint batch, rows per
        pursuer) -> {name: (N,) figures}``."""
        steps, bsz = self.spec.train.updates_per_epoch, self.draw_size()
        figures: dict[str, list[np.ndarray]] = {}
        chosen = []
        for _ in range(steps):
            pos, t = self.buffer.draw(self.rng, self.n, bsz)
            chosen.append(pos)
            rows = self.buffer.sample_rows(pos, t)
            for key, val in self.gradient_step(rows, bsz).items():  # type: ignore[attr-defined]
                figures.setdefault(key, []).append(val)
        self.policy.refresh()
        arrays = {k: np.stack(v) for k, v in figures.items()}
        return self.record(epoch, epsilon, np.concatenate(chosen, axis=1), arrays, steps)

    def draw_size(self) -> int:
        """Rows drawn from each pursuer's transitions for one gradient step."""
        return self.spec.dqn.batch_size

    # -------------------------------------------------------------- exploration RNGs
    def explore_rngs(self, epoch: int = 0, episode: int = 0) -> list[np.random.Generator]:
        """One exploration RNG per pursuer for one episode (as PEPCRL's)."""
        return [
            np.random.default_rng(_seed_for(self.spec.train.seed, 6, n, epoch, episode))
            for n in range(self.n)
        ]

    # -------------------------------------------------------------- batch states
    def features(self, bv: np.ndarray, *, grad: bool) -> torch.Tensor:
        """(B, D): F of BV rows with the current feature network."""
        with torch.set_grad_enabled(grad):
            code = self.feature_net.rt_code(self.policy.rt_LL)
            return self.feature_net.feature(code, torch.from_numpy(bv.astype(np.float32)))

    def states(self, jb: JointBatch, *, next_state: bool, grad: bool) -> dict[str, torch.Tensor]:
        """Torch views of one side of a batch: 's' (B, N, S) every pursuer's local state,
        'g' (B, G) the global state, 'f' (B, D) F and, with the route features, 'route'
        (B, N, 3) (the lanes read back from the loc codes)."""
        r = jb.rows
        if next_state:
            lp, le, bv, cap, tg, t = (r.next_loc_p, r.next_loc_e, r.next_bv, r.next_captured,
                                      r.next_targets, jb.t1)  # fmt: skip
        else:
            lp, le, bv, cap, tg, t = r.loc_p, r.loc_e, r.bv, r.captured, r.targets, jb.t0
        f = self.features(bv, grad=grad)
        lp_t = torch.from_numpy(np.ascontiguousarray(lp, np.float32))
        le_t = torch.from_numpy(np.ascontiguousarray(le, np.float32))
        t_t = torch.from_numpy(t)
        scale = self.cfg.time_scale
        route = None
        if self.route:
            lanes = self.map.lanes_of(lp), self.map.lanes_of(le)
            route = torch.from_numpy(self.map.route_toward(*lanes, tg))
        tg_t = torch.from_numpy(tg.astype(np.int64))
        with torch.set_grad_enabled(grad):
            s = local_states(t_t, lp_t, le_t, f, tg_t, scale, route)
            g = global_states(t_t, lp_t, le_t, torch.from_numpy(cap), f, scale, route)
        out = {"s": s, "g": g, "f": f}
        return out if route is None else {**out, "route": route}

    def own(self, s_BNS: torch.Tensor, jb: JointBatch) -> torch.Tensor:
        """(B, S): each row's own pursuer's state."""
        return s_BNS[torch.arange(s_BNS.shape[0]), torch.from_numpy(jb.rows.agent)]

    def rewards(self, jb: JointBatch) -> torch.Tensor:
        """(B,): each row's reward, scaled by ``DQNConfig.reward_scale``."""
        return torch.from_numpy(jb.rows.reward) * self.spec.dqn.reward_scale

    def not_terminated(self, jb: JointBatch) -> torch.Tensor:
        return torch.from_numpy(~jb.rows.terminated).to(torch.float32)

    def discount(self, jb: JointBatch) -> torch.Tensor:
        """(B,) float32: what the bootstrap of each row is discounted by, γ^K for a K-step
        transition (``DQNConfig.discount = 'step'``) or γ ('decision')."""
        return discounts(self.spec.dqn.gamma, self.spec.dqn.discount, jb.t1 - jb.t0)

    # -------------------------------------------------------------- records
    def record(
        self,
        epoch: int,
        epsilon: float,
        chosen_pos_NK: np.ndarray,
        figures: dict[str, np.ndarray],
        steps: int,
    ) -> BaselineUpdateRecord:
        """The update's record; ``figures`` maps names to (steps, N) arrays: 'critic'
        (the TD/critic/value loss), optionally 'actor' and 'entropy', and any other."""
        ids = self.buffer.entry_ids()
        g = len(ids)
        agents = self.buffer.entry_agents()
        lengths = self.buffer.entry_lengths().astype(np.float64)
        probs = np.zeros((self.n, g))
        for n in range(self.n):
            own = agents == n
            probs[n, own] = lengths[own] / max(1.0, lengths[own].sum())
        zeros = np.zeros((max(1, steps), self.n), np.float32)
        critic = np.asarray(figures.get("critic", zeros), np.float32)
        mean = {k: np.asarray(v, np.float32).mean(0).astype(np.float32) for k, v in figures.items()}
        extra = {k: v for k, v in mean.items() if k not in ("critic", "actor", "entropy")}
        return BaselineUpdateRecord(
            epoch=epoch, algo=self.algo, beta=0.0, epsilon=float(epsilon), entry_ids=ids,
            entry_agents=agents, pn_scores=np.full((self.n, g), np.nan, np.float32),
            probabilities=probs, is_weights=np.ones((self.n, g)),
            chosen_ids=ids[chosen_pos_NK], dqn_loss=critic.mean(0).astype(np.float32),
            dqn_loss_first=critic[0], dqn_loss_last=critic[-1],
            td_abs_mean=mean.get("td_abs", np.zeros(self.n, np.float32)),
            target_loss=np.zeros(self.n, np.float32), gradient_steps=steps,
            actor_loss=mean.get("actor", np.zeros(self.n, np.float32)),
            entropy=mean.get("entropy", np.zeros(self.n, np.float32)), extra=extra,
        )  # fmt: skip

    def step_(self, loss: torch.Tensor, params: Sequence[nn.Parameter], opt: Any,
              *, features: bool, stacked: int = 1) -> None:  # fmt: skip
        """zero_grad, backward, clip (``DQNConfig.grad_clip``, per network of ``stacked``
        stacked ones) and step ``opt`` (and the feature network's optimizer when
        ``features``)."""
        opt.zero_grad(set_to_none=True)
        self.feature_opt.zero_grad(set_to_none=True)
        loss.backward()
        clip = self.spec.dqn.grad_clip
        if clip is not None:
            clip_stacked_(params, stacked, clip)
        opt.step()
        if features and self.spec.cognition.train_cognition:
            if clip is not None:
                nn.utils.clip_grad_norm_(self.feature_net.parameters(), clip)
            self.feature_opt.step()

    def policy_builder(self) -> Any:
        """A picklable zero-argument callable that rebuilds the current policy in another
        process (its weights copied now), for rollout workers."""
        return functools.partial(
            policy_from_weights,
            self.spec.to_dict(),
            self.map,
            {k: v.detach().clone() for k, v in self.feature_net.state_dict().items()},
            {name: {k: v.detach().clone() for k, v in net.state_dict().items()}
             for name, net in self.networks.items()},
        )  # fmt: skip

    # -------------------------------------------------------------- checkpoints
    def _per_agent_networks(self) -> dict[str, nn.Module]:
        """Networks stored per pursuer: those not in a shared file ('actor' holds
        'actor' and 'actor_target')."""
        shared = self.shared_files
        return {k: v for k, v in self.networks.items()
                if not any(k == f or k.startswith(f + "_") for f in shared)}  # fmt: skip

    def _meta(self, epoch: int, agent: str) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "epoch": int(epoch),
            "agent": agent,
            "spec": self.spec.to_dict(),
            "n_lanes": self.map.n_lanes,
        }

    def save_checkpoint(self, directory: Path, epoch: int) -> list[CheckpointEntry]:
        """``directory/epoch_<epoch>/``: ``cognition.ckpt`` (F's network and the map), one
        ``pursuer_<n>.ckpt`` per pursuer for per-agent networks, one file per shared one."""
        out_dir = Path(directory) / f"epoch_{epoch:05d}"
        entries: list[CheckpointEntry] = []
        per_agent = self._per_agent_networks()
        for n in range(self.n):
            if not per_agent:
                break
            name = f"pursuer_{n}"
            tensors: dict[str, Any] = {}
            for key, net in per_agent.items():
                tensors.update({f"{key}.{k}": v[n] for k, v in net.state_dict().items()})
            path = out_dir / f"{name}.ckpt"
            sha = write_state_file(path, tensors, self._meta(epoch, name))
            entries.append(CheckpointEntry(name, sha, path))
        for fname in self.shared_files:
            tensors = {}
            for key, net in self.networks.items():
                if key == fname or key.startswith(fname + "_"):
                    tensors.update({f"{key}.{k}": v for k, v in net.state_dict().items()})
            path = out_dir / f"{fname}.ckpt"
            entries.append(
                CheckpointEntry(
                    fname, write_state_file(path, tensors, self._meta(epoch, fname)), path
                )
            )
        entries.append(
            write_cognition_file(
                out_dir, self.feature_net.state_dict(), self.map.to_tensors(),
                self._meta(epoch, "cognition"),
            )
        )  # fmt: skip
        return entries

    def load_checkpoint(self, directory: Path) -> None:
        """Load the networks of one ``epoch_*`` folder written by :meth:`save_checkpoint`."""
        d = Path(directory)
        cog_t, meta = read_state_file(d / "cognition.ckpt")
        self.feature_net.load_state_dict(
            {k[4:]: v for k, v in cog_t.items() if k.startswith("net.")}
        )
        per_agent = self._per_agent_networks()
        states = {
            k: {n: t.clone() for n, t in v.state_dict().items()} for k, v in per_agent.items()
        }
        for n in range(self.n if per_agent else 0):
            path = d / f"pursuer_{n}.ckpt"
            if not path.is_file():
                raise CheckpointError(f"{d}: missing {path.name}")
            t, m = read_state_file(path)
            if m.get("epoch") != meta.get("epoch"):
                raise CheckpointError(
                    f"{path.name} is from epoch {m.get('epoch')}, not {meta.get('epoch')}"
                )
            for name, tensor in t.items():
                key, _, rest = name.partition(".")
                states[key][rest][n] = tensor
        for key, st in states.items():
            per_agent[key].load_state_dict(st)
        for fname in self.shared_files:
            path = d / f"{fname}.ckpt"
            if not path.is_file():
                raise CheckpointError(f"{d}: missing {path.name}")
            t, _ = read_state_file(path)
            for key, net in self.networks.items():
                if key == fname or key.startswith(fname + "_"):
                    net.load_state_dict({k[len(key) + 1 :]: v for k, v in t.items()
                                         if k.startswith(key + ".")})  # fmt: skip
        self.policy.refresh()


def policy_from_weights(
    spec: dict[str, Any],
    map_enc: MapEncoding,
    feature_state: dict[str, torch.Tensor],
    states: dict[str, dict[str, torch.Tensor]],
) -> BaselinePolicy:
    """A baseline's policy rebuilt from a spec, a map and its networks' weights
    (:meth:`BaselineLearner.policy_builder`)."""
    from pepcrl_tools.agents import registry

    learner = registry.make_learner(registry.spec_from_dict(spec), map_enc)
    learner.feature_net.load_state_dict(feature_state)
    for name, state in states.items():
        learner.networks[name].load_state_dict(state)
    learner.policy.refresh()
    return learner.policy


def actor_critic_parts(
    actor: nn.Module,
    actor_target: nn.Module,
    critic: nn.Module,
    critic_target: nn.Module,
    lr: float,
) -> tuple[torch.optim.Optimizer, torch.optim.Optimizer, dict[str, nn.Module]]:
    """For the actor-critic learners (DDPG, MADDPG, TD3-DMAP): each target starts as a
    copy of its online network and takes no gradient. Returns an Adam at ``lr`` for the
    actor and for the critic, and the four networks as a learner's checkpointed set."""
    for online, target in ((actor, actor_target), (critic, critic_target)):
        target.load_state_dict(online.state_dict())
        target.requires_grad_(False)
    networks = {"actor": actor, "actor_target": actor_target,
                "critic": critic, "critic_target": critic_target}  # fmt: skip
    return (
        torch.optim.Adam(actor.parameters(), lr=lr),
        torch.optim.Adam(critic.parameters(), lr=lr),
        networks,
    )


def seeded_init_all_(module: nn.Module, generator: torch.Generator) -> None:
    """Re-draw every parameter of ``module`` from ``generator``: matrices (and higher)
    U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with fan_in their last axis, LayerNorm weights 1,
    vectors 0 (for modules with parameters outside Linear layers, e.g. attention)."""
    with torch.no_grad():
        for name, p in module.named_parameters():
            if p.dim() >= 2:
                bound = 1.0 / math.sqrt(max(1, p.shape[-1]))
                p.uniform_(-bound, bound, generator=generator)
            elif name.endswith("weight"):
                p.fill_(1.0)
            else:
                p.zero_()
