"""Frozen, keyword-only configuration of PEPCRL-MVP's learning parts (paper §III-IV, Table II).

One dataclass per concern: the progression-cognition network (:class:`CognitionConfig`),
the DQN path planners (:class:`DQNConfig`), the prioritization network and the
prioritized sampling (:class:`PNConfig`), and the training loop of Algorithm 2
(:class:`TrainConfig`). Table II's values are the defaults; settings the paper leaves
open are fields with a documented default. ``to_dict``/``from_dict`` round-trip through
plain JSON types so every log and checkpoint can store them.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, TypeVar

from pepcrl_tools.agents.priorities import ISNormalization
from pepcrl_tools.sim.config import ConfigError

Algo = Literal["pepcrl", "a-mvp", "b-mvp", "dqn", "ppo", "ddpg", "maddpg", "td3-dmap", "t3omvp"]
DecisionMode = Literal["junction", "lane", "step"]
TargetTeacher = Literal["value", "route"]
TargetRule = Literal["argmax", "cover"]
Discount = Literal["step", "decision"]
DECISION_MODES: tuple[DecisionMode, ...] = ("junction", "lane", "step")
PersonalPool = Literal["all", "own"]
ALGOS: tuple[Algo, ...] = ("pepcrl", "a-mvp", "b-mvp")
# the paper's baselines (issue 13): one module each, found through agents.registry
BASELINE_ALGOS: tuple[Algo, ...] = ("dqn", "ppo", "ddpg", "maddpg", "td3-dmap", "t3omvp")

_C = TypeVar("_C")


class _Serializable:
    """``to_dict``/``from_dict`` for flat frozen dataclasses (tuples become lists in JSON).

    A config read with ``from_dict`` writes back exactly the dict it was read from, so
    a checkpoint written while replaying an old run carries that run's own config bytes
    even after fields were added (``_LEGACY`` holds the values a missing field takes:
    what runs from before that field did).
    """

    _LEGACY: ClassVar[dict[str, Any]] = {}

    def to_dict(self) -> dict[str, Any]:
        source = getattr(self, "_source", None)
        if source is not None:
            return json.loads(json.dumps(source))
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls: type[_C], data: dict[str, Any]) -> _C:
        full = {**cls._LEGACY, **data}  # type: ignore[attr-defined]
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name not in full:
                continue
            v = full[f.name]
            kwargs[f.name] = tuple(v) if isinstance(v, list) else v
        obj = cls(**kwargs)
        object.__setattr__(obj, "_source", json.loads(json.dumps(data)))
        return obj


@dataclass(frozen=True, kw_only=True)
class CognitionConfig(_Serializable):
    """The attention-based progression cognition module (§IV-A)."""

    # before the target loss, and before its teacher was a field
    _LEGACY: ClassVar[dict[str, Any]] = {
        "target_loss_weight": 0.0,
        "target_teacher": "value",
        "route_bias": 0.0,
        "target_rule": "argmax",
    }

    conv_channels: tuple[int, ...] = (8, 16)
    """Output channels of the convolutional layers over RT (kernel 3, stride 2 each)."""
    conv_pool: int = 4
    """Side of the adaptive average pool after the convolutions (pool x pool cells)."""
    feature_hidden: int = 64
    """Hidden width of the fully connected layers that combine the RT code with BV_t."""
    feature_dim: int = 32
    """Size of the urban traffic feature F."""
    bv_scale: float = 10.0
    """BV_t is divided by this before the FC layers (background vehicles per lane)."""
    n_heads: int = 4
    """h: attention heads."""
    key_dim: int = 16
    """d_K: per-head size of the query and key projections."""
    train_cognition: bool = True
    """Train F and W_g end to end through the agents' TD losses (the paper does not say
    how the module is trained); False keeps it at its seeded initialisation."""
    lr: float = 1e-4
    """Adam learning rate of the cognition module (α of Table II by default)."""
    route_bias: float = 30.0
    """A departure: W_g = ψ(Concat(W_1..W_h)) - λ·D, D (N, M) each pursuer's road
    distance to each evader's meeting edge (the shortest turn of the route features,
    in [0, 1]), λ a learned scalar starting at this value; 0: no term (the paper). The
    attention's inputs are lane codes with no geometry, so without it W_g cannot tell a
    near evader from a far one: pepcrl's attention targets ended below random (AR 11.83
    against 13.34, M6.log) where b-mvp's nearest targets reached 20.97 (M2.log). At
    λ = 5, ψ's outputs (about ±1) outweighed a one-block difference of D (0.28 on
    grid3x3, 1.4 after λ) and the 'cover' targets cost SR: a trained checkpoint reached
    SR 0.90 with its own targets and 0.97 with covering targets by road distance
    (``experiments/hybrid_eval.py``); 30 took the same training seed from AR 18.39, SR
    0.90 to AR 21.88, SR 0.92 (100 episodes). Needs the route features."""
    target_teacher: TargetTeacher = "route"
    """What the W_g target-selection loss pulls each row toward: 'value' (the evader the
    agent's target network values most, V_m = max_a Q'(s with loc_target = loc_m)) or
    'route' (the live evader nearest by road, min over the turns of the route table,
    the greedy interceptor's meeting cost). Early in a run Q' is untrained, so 'value'
    teaches noise; on grid3x3 P6-E3 pepcrl with 'value' ended below random (AR 11.33
    against 13.34; ``experiments/probe-logs/M3.log``). Needs the route features."""
    target_rule: TargetRule = "cover"
    """How the targets are read from W_g. 'argmax': each pursuer takes its row's largest
    live W_g (the paper's wording). 'cover' (a departure): the team is assigned from
    the cost -W_g so that every live evader gets a pursuer first
    (:func:`~pepcrl_tools.sim.targets.cover_targets`, the greedy interceptor's rule).
    Per-row argmax sends most pursuers after the one nearest evader while the others
    run free: steering by the route table, grid3x3 P6-E3, 30 episodes, nearest-by-road
    targets gave SR 0.93 and AR 23.92, covering targets SR 1.00 and AR 24.81
    (``experiments/route_greedy.py --targets road,cover``)."""
    target_loss_weight: float = 1.0
    """Weight of the W_g target-selection loss added to each agent's TD loss during
    training (:meth:`PEPCRLLearner.target_loss`): each W_g row is pulled toward the
    evader the agent's target network values most. 0 trains W_g through the TD loss
    alone, which let every row collapse onto one evader in our runs."""

    def __post_init__(self) -> None:
        if self.n_heads < 1 or self.key_dim < 1 or self.feature_dim < 1:
            raise ConfigError("cognition: n_heads, key_dim and feature_dim must be >= 1")
        if not self.conv_channels:
            raise ConfigError("cognition: conv_channels needs at least one layer")
        if self.target_rule not in ("argmax", "cover"):
            raise ConfigError(
                f"cognition: target_rule must be 'argmax' or 'cover', got {self.target_rule!r}"
            )
        if self.target_teacher not in ("value", "route"):
            raise ConfigError(
                f"cognition: target_teacher must be 'value' or 'route', got {self.target_teacher!r}"
            )


@dataclass(frozen=True, kw_only=True)
class DQNConfig(_Serializable):
    """Each pursuer's DQN path planner (§IV-B, eq. 16-19, Table II)."""

    # runs from before these fields decided every step on unscaled rewards
    _LEGACY: ClassVar[dict[str, Any]] = {
        "decision": "step",
        "reward_scale": 1.0,
        "route_features": False,  # before the route features
        "route_head": False,  # before the per-turn head
        "discount": "decision",  # before the field (the same as its default)
    }

    lr: float = 1e-4
    """α: Adam learning rate (Table II)."""
    gamma: float = 0.9
    """γ: discount factor (Table II)."""
    tau: float = 0.001
    """τ: soft target update rate, θ' <- τθ + (1-τ)θ' after every gradient step (eq. 19)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the Q-network (ReLU between layers, plain linear Q head)."""
    batch_size: int = 64
    """Transitions per gradient step and agent."""
    eps_start: float = 1.0
    """ε of ε-greedy exploration at epoch 0."""
    eps_end: float = 0.05
    """ε after the decay."""
    eps_decay_epochs: int = 100
    """Epochs over which ε falls linearly from eps_start to eps_end."""
    grad_clip: float | None = 10.0
    """Max global gradient norm per agent (None: no clipping); the paper is silent."""
    decision: DecisionMode = "junction"
    """What one transition is (the paper is silent). 'junction': the policy acts every
    step, and the turn in effect on a lane's last frame is the one SUMO takes (checked:
    every crossing on grid3x3 and city), so one transition runs from that frame to the
    last frame before the next junction: its reward (the next lane's traversal, queue
    included) depends on the turn, and γ discounts per junction. 'lane': decide once on
    entering a lane and hold the turn; one transition per lane. 'step': every 1 s step
    is a transition; a turn only matters on a lane's last step, and γ = 0.9 looks about
    10 s (200 m) ahead, less than one block."""
    reward_scale: float = 0.01
    """Rewards are multiplied by this in the TD target (eq. 17): eq. 14 in metres with
    σ = 5 gives lane-segment rewards in the thousands. Any positive scale leaves the
    optimal policy unchanged."""
    discount: Discount = "decision"
    """Where γ applies. 'decision': once per transition, whatever its length (a junction
    transition of K steps bootstraps with γ). 'step' (γ per 1 s step, a semi-MDP): the
    rewards are discounted per step inside the transition and the bootstrap takes γ^K,
    which at γ = 0.9 and ~20 steps a lane looks about one junction ahead. With the route
    features, on grid3x3 P6-E3 (b-mvp, 40 epochs, 30 paired episodes) 'decision' gave AR
    20.97 against 16.19 for 'step' (untrained 15.23, random 13.34): capturing pays only
    over several junctions (``experiments/probe-logs/``)."""
    route_features: bool = True
    """A departure (the paper's state is [loc_n, loc_target, F, W_g^n]): append, for each
    of the three turns, the road distance from the end of the pursuer's lane through that
    turn to its target's edge, divided by the map's largest such distance
    (:func:`~pepcrl_tools.agents.encoding.route_table`). The lane codes C_l carry no
    geometry, so without it each agent must learn which turn leads where for every pair
    of lanes from a few hundred junction transitions. Maps without a turn table (the
    test fakes) go without."""
    route_head: bool = True
    """With the route features: one network per agent scores each turn from the state
    shared by the turns plus that turn's own route feature and a one-hot of the turn,
    Q(s, a) = f_n([s without the route features, route_a, e_a]), instead of reading all
    three route features at once and giving three outputs. What the network learns of
    "a shorter road through this turn" is then learned once for the three turns (a
    departure; the paper's head is a plain MLP over s). Without the route features
    (``route_features`` off, or a map without a turn table) the head is the plain one.
    On grid3x3 P6-E3 at the README's training command, seed 3: SR 1.00 over 100
    episodes against 0.93 with the plain head (``experiments/probe-logs/``)."""

    def __post_init__(self) -> None:
        if self.decision not in DECISION_MODES:
            raise ConfigError(
                f"dqn: decision must be one of {', '.join(DECISION_MODES)}, got {self.decision!r}"
            )
        if self.reward_scale <= 0.0:
            raise ConfigError("dqn: reward_scale must be > 0")
        if self.discount not in ("step", "decision"):
            raise ConfigError(
                f"dqn: discount must be 'step' or 'decision', got {self.discount!r}"
            )
        if not 0.0 <= self.gamma < 1.0:
            raise ConfigError("dqn: gamma must lie in [0, 1)")
        if not 0.0 < self.tau <= 1.0:
            raise ConfigError("dqn: tau must lie in (0, 1]")
        if self.batch_size < 1:
            raise ConfigError("dqn: batch_size must be >= 1")

    def epsilon(self, epoch: int) -> float:
        """ε at an epoch: linear from eps_start to eps_end over eps_decay_epochs."""
        if self.eps_decay_epochs <= 0:
            return self.eps_end
        frac = min(1.0, max(0.0, epoch / self.eps_decay_epochs))
        return self.eps_start + frac * (self.eps_end - self.eps_start)


@dataclass(frozen=True, kw_only=True)
class PNConfig(_Serializable):
    """The prioritization network and prioritized sampling (§III-B/C, eq. 6-10, Table II)."""

    # runs from before this field normalised the IS weights by their maximum
    _LEGACY: ClassVar[dict[str, Any]] = {"is_normalization": "max", "personal_pool": "all"}

    beta0: float = 0.01
    """β0: the priority exponent at the first epoch, annealed linearly to 1 (eq. 9)."""
    lam: float = 0.5
    """λ: exponent of the importance-sampling weights (eq. 10)."""
    zeta: float = 1e-3
    """ζ: added to the min-max normalised priorities so none is zero (eq. 8)."""
    k: int = 5
    """k: epochs whose mean test reward is the base of the reward change Δr."""
    lr: float = 1e-3
    """Adam learning rate of the PN."""
    steps_per_update: int = 1
    """Gradient steps on eq. 7 per PN update (Algorithm 1, line 10: one)."""
    personal_set_size: int = 8
    """Entries of G drawn (with replacement, by P_n) into agent n's personalized set."""
    hidden: int = 64
    """Width of the PN's transition encoder and head."""
    embed_dim: int = 32
    """Size of the experience code and of the parameter code."""
    theta_proj_dim: int = 64
    """Rows of the fixed random projection applied to the flattened θ_n."""
    reward_scale: float = 0.01
    """Rewards are multiplied by this in the PN's transition features."""
    target_scale: float = 1.0
    """Δr is multiplied by this before the regression of eq. 7 (and scores divided back)."""
    personal_pool: PersonalPool = "all"
    """The entries of G agent n's personalized set is drawn from, by P_n: 'all' (every
    entry of G, as Algorithm 1 reads) or 'own' (the experiences agent n collected; P_n
    and the IS weights are taken over those). 'own' halved the offline TD loss on the
    same 240 random entries (48 against 97 after 1800 steps) but bought no measurable
    policy: on tiny 23.5 against 22.8 reward/step, on grid3x3 15.1 against 14.2 over 30
    paired episodes (``experiments/probe-logs/``), so the paper's 'all' stays."""
    is_normalization: ISNormalization = "mean"
    """How eq. 10's IS weights are normalised: 'max' (ω / max ω, every weight <= 1, as
    in prioritized replay) or 'mean' (ω / E_P[ω], a sampled row's weight is 1 on
    average). A departure: with 'max', ζ = 1e-3 and β near 1, the priorities span
    1000:1 and the mean sampled weight falls to about 0.04 (measured on 240 random
    scores), which cut the DQN's step size 25-fold in the second half of training."""

    def __post_init__(self) -> None:
        if not 0.0 < self.beta0 <= 1.0:
            raise ConfigError("pn: beta0 must lie in (0, 1]")
        if self.zeta <= 0.0:
            raise ConfigError("pn: zeta must be > 0")
        if self.k < 1 or self.personal_set_size < 1:
            raise ConfigError("pn: k and personal_set_size must be >= 1")
        if self.personal_pool not in ("all", "own"):
            raise ConfigError(
                f"pn: personal_pool must be 'all' or 'own', got {self.personal_pool!r}"
            )
        if self.is_normalization not in ("max", "mean"):
            raise ConfigError(
                f"pn: is_normalization must be 'max' or 'mean', got {self.is_normalization!r}"
            )


@dataclass(frozen=True, kw_only=True)
class TrainConfig(_Serializable):
    """Algorithm 2: the online training loop."""

    algo: Algo = "pepcrl"
    """'pepcrl' (the method), 'a-mvp' (no PN: uniform sampling, IS weights 1) or
    'b-mvp' (no attention: nearest-evader targets, W_g a one-hot of that target)."""
    epochs: int = 200
    """max_epoch of Algorithm 2."""
    episodes_per_epoch: int = 1
    """Test episodes run per epoch (ε-greedy); Algorithm 2 runs one. Their experience
    enters G and their per-step reward is r_n of Δr."""
    max_cap: int = 60
    """max_cap: capacity of the global buffer G in experiences (one agent, one episode)."""
    updates_per_epoch: int = 50
    """Gradient steps per agent in each call of Algorithm 1."""
    learn_start: int = 0
    """Entries G must hold before Algorithm 1 first runs; 0: when G is full (max_cap, as
    Algorithm 1 reads). A departure for ``record --epochs`` (README): with |G| = 240 and
    12 entries an epoch, a full G first trains at epoch 20, and by then ε has decayed to
    its end value, so a 40-epoch run learned only from the half where it explored least.
    Until G is full, Algorithm 1 samples from the entries G holds."""
    eval_every: int = 0
    """Run greedy evaluation episodes every this many epochs (0: never); they never enter G."""
    eval_episodes: int = 0
    """Greedy evaluation episodes per evaluation."""
    checkpoint_every: int = 0
    """Save a checkpoint set every this many epochs (epochs K-1, 2K-1, ...), after epoch 0
    (the untrained policy: Algorithm 1 never runs on the empty G of epoch 0) and after the last;
    0: only after the last epoch. ``record`` trains with 1; a larger K saves disk
    (README, "Checkpoints on disk")."""
    seed: int = 0
    """Master seed: networks, ε-greedy RNGs, sampling and episode seeds derive from it."""
    deterministic: bool = True
    """Call torch.use_deterministic_algorithms(True) for the run."""
    torch_threads: int | None = 1
    """torch intra-op threads during the run (restored after); the networks are small,
    and extra threads on a loaded CPU cost far more than they give. None: leave as is."""

    def __post_init__(self) -> None:
        if self.algo not in ALGOS + BASELINE_ALGOS:
            raise ConfigError(
                f"unknown algorithm {self.algo!r}: expected one of "
                f"{', '.join(ALGOS + BASELINE_ALGOS)}"
            )
        if self.epochs < 1 or self.episodes_per_epoch < 1:
            raise ConfigError("train: epochs and episodes_per_epoch must be >= 1")
        if self.max_cap < 1:
            raise ConfigError("train: max_cap must be >= 1")
        if not 0 <= self.learn_start <= self.max_cap:
            raise ConfigError(
                f"train: learn_start must lie in [0, max_cap = {self.max_cap}], "
                f"got {self.learn_start}"
            )

    def checkpoint_due(self, epoch: int) -> bool:
        """Whether a checkpoint set is saved after ``epoch`` (``checkpoint_every``'s rule).
        A run's resume states are kept for these epochs only: a resume needs the logged
        checkpoints of the epoch it continues from."""
        if epoch == self.epochs - 1:
            return True
        k = self.checkpoint_every
        return k > 0 and (epoch == 0 or (epoch + 1) % k == 0)
