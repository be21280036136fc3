"""PEPCRL-MVP: the inference policy and the learner of Algorithm 1 (§III-C, §IV).

* :class:`PEPCRLPolicy` decides for all N pursuers in one batched call
  (``act(frame) -> Decision``); it never touches training state (ε-greedy draws come
  from RNGs the caller owns).
* :class:`PEPCRLLearner` owns the target networks, the optimizers, the PN and the
  global buffer G. :meth:`PEPCRLLearner.update` is Algorithm 1's loop over agents;
  :meth:`PEPCRLLearner.update_pn` is its last three lines (test reward -> Δr -> eq. 7).

The N agents' DQNs are independent networks stored stacked (:class:`StackedQNet`). Each
gradient step computes every agent's own IS-weighted loss on its own personalized
batch and sums them; the gradients of different agents touch disjoint slices, and
Adam acts elementwise, so this equals N separate Adam optimizers stepping in turn —
Algorithm 1's loop over n, run in one pass. The cognition module (shared by all
pursuers, as in §IV-A) receives the sum of the agents' gradients.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.buffer import GlobalBuffer, TransitionBatch
from pepcrl_tools.agents.checkpoint import (
    CheckpointEntry,
    write_cognition_file,
    write_state_file,
)
from pepcrl_tools.agents.config import (
    Algo,
)
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import (
    ROUTE_DIM,
    assemble_states,
    clip_stacked_,
    one_hot_attention,
    soft_update_,
)
from pepcrl_tools.agents.pepcrl_build import (  # noqa: F401 (re-exported)
    CHECKPOINT_FORMAT,
    LearnerSpec,
    _seed_for,
    build_networks,
    discounts,
    load_policy,
    make_policy,
    policy_from_weights,
    uses_route,
)
from pepcrl_tools.agents.pepcrl_policy import Decision, PEPCRLPolicy, _torch_obs  # noqa: F401
from pepcrl_tools.agents.pepcrl_records import PNRecord, UpdateRecord, _PendingPN  # noqa: F401
from pepcrl_tools.agents.priorities import anneal_beta, prioritized_sampling

log = logging.getLogger(__name__)


class PEPCRLLearner:
    """Algorithm 1 for N DQN agents, with the PN, G, targets and optimizers."""

    def __init__(self, spec: LearnerSpec, map_enc: MapEncoding) -> None:
        self.spec = spec
        self.map = map_enc
        self.algo: Algo = spec.train.algo
        self.cognition, self.q_net, self.q_target, self.pn = build_networks(spec, map_enc)
        self.policy = make_policy(spec, map_enc, self.cognition, self.q_net)
        self.q_opt = torch.optim.Adam(self.q_net.parameters(), lr=spec.dqn.lr)
        self.train_cognition = spec.cognition.train_cognition
        self.cog_opt = torch.optim.Adam(self.cognition.parameters(), lr=spec.cognition.lr)
        if not self.train_cognition:
            for p in self.cognition.parameters():
                p.requires_grad_(False)
        self.pn_opt = torch.optim.Adam(self.pn.parameters(), lr=spec.pn.lr)
        self.buffer = GlobalBuffer(
            spec.train.max_cap,
            reward_scale=spec.pn.reward_scale,
            decision=spec.dqn.decision,
            step_gamma=spec.dqn.gamma if spec.dqn.discount == "step" else None,
        )
        self.rng = np.random.default_rng(_seed_for(spec.train.seed, 5))
        self._pending: _PendingPN | None = None

    @property
    def uses_pn(self) -> bool:
        return registry.uses_pn(self.algo)

    # -------------------------------------------------------------- exploration RNGs
    def explore_rngs(self, epoch: int = 0, episode: int = 0) -> list[np.random.Generator]:
        """One ε-greedy RNG per agent for one episode, derived from the master seed, the
        epoch and the episode's index in it (so a resumed run explores exactly as an
        uninterrupted one)."""
        return [
            np.random.default_rng(_seed_for(self.spec.train.seed, 6, n, epoch, episode))
            for n in range(self.spec.n_pursuers)
        ]

    # ------------------------------------------------------------------- states
    def _batch_states(self, b: TransitionBatch, *, next_state: bool, grad: bool) -> torch.Tensor:
        """(R, S): s (or s') of each row's own agent, assembled with the current cognition."""
        return self._batch_cognition(b, next_state=next_state, grad=grad)[0]

    def _batch_cognition(
        self, b: TransitionBatch, *, next_state: bool, grad: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(s (R, S), W_g rows (R, M), evaders' loc (R, M, d), captured (R, M)) of each
        row's own agent, with the current cognition."""
        if next_state:
            arrays = (b.next_loc_p, b.next_loc_e, b.next_bv, b.next_captured)
            targets = b.next_targets
        else:
            arrays = (b.loc_p, b.loc_e, b.bv, b.captured)
            targets = b.targets
        lp, le, bv, cap = _torch_obs(*arrays)
        tgt_BN = torch.from_numpy(targets.astype(np.int64))
        route = dist = None
        if self.policy.route:  # the lanes, read back from the loc codes
            lane_p, lane_e = self.map.lanes_of(arrays[0]), self.map.lanes_of(arrays[1])
            route = torch.from_numpy(self.map.route_toward(lane_p, lane_e, targets))
            if registry.uses_attention(self.algo):  # W_g's route term
                dist = torch.from_numpy(self.map.route_distances(lane_p, lane_e))
        with torch.set_grad_enabled(grad):
            code = self.cognition.rt_code(self.policy.rt_LL)
            f_BD = self.cognition.feature(code, bv)
            if registry.uses_attention(self.algo):
                w_BNM = self.cognition.attention(lp, le, f_BD, cap, dist)
            else:
                w_BNM = torch.from_numpy(one_hot_attention(targets, self.spec.n_evaders))
            s_BNS = assemble_states(lp, le, f_BD, w_BNM, tgt_BN, route)
            rows = torch.arange(s_BNS.shape[0])
            agent = torch.from_numpy(b.agent)
            return s_BNS[rows, agent], w_BNM[rows, agent], le, cap

    def target_loss(
        self, s_RS: torch.Tensor, w_RM: torch.Tensor, loc_e_RMd: torch.Tensor, cap_RM: torch.Tensor
    ) -> torch.Tensor:
        """(N,): the W_g target-selection loss (a departure; the paper leaves W_g's training
        open). For each row, the target network values pursuing each live evader m,
        V_m = max_a Q'(s with loc_target = loc_m); the row of W_g, as logits over the live
        evaders, is trained by cross-entropy toward argmax_m V_m (``target_teacher``
        'value'), or toward the live evader nearest by road ('route': min over the turns
        of the route features toward m). Mean over each agent's rows (rows with no live
        evader count 0)."""
        n_agents = self.spec.n_pursuers
        r, m = w_RM.shape
        d = loc_e_RMd.shape[2]
        with torch.no_grad():
            s_RMS = s_RS.detach()[:, None, :].repeat(1, m, 1)
            s_RMS[:, :, d : 2 * d] = loc_e_RMd
            if self.policy.route:
                lane_R = self.map.lanes_of(s_RS.detach()[:, :d].numpy())
                lane_RM = self.map.lanes_of(loc_e_RMd.numpy())
                route_RM3 = self.map.route_features(np.repeat(lane_R[:, None], m, 1), lane_RM)
                s_RMS[:, :, -ROUTE_DIM:] = torch.from_numpy(route_RM3)
            if self.spec.cognition.target_teacher == "route" and self.policy.route:
                v_RM = -s_RMS[:, :, -ROUTE_DIM:].min(dim=2).values
            else:
                q_NXA = self.q_target(s_RMS.reshape(n_agents, (r // n_agents) * m, -1))
                v_RM = q_NXA.max(dim=2).values.reshape(r, m)
            v_RM = v_RM.masked_fill(cap_RM, float("-inf"))
            live_R = ~cap_RM.all(dim=1)
            best_R = v_RM.argmax(dim=1)
        logits_RM = w_RM.masked_fill(cap_RM, float("-inf"))
        logits_RM = torch.where(live_R[:, None], logits_RM, torch.zeros_like(logits_RM))
        ce_R = torch.nn.functional.cross_entropy(logits_RM, best_R, reduction="none")
        return (ce_R * live_R.to(ce_R.dtype)).view(n_agents, -1).mean(dim=1)

    def td_loss(
        self, batch: TransitionBatch, weights_NB: torch.Tensor, *, grad: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-agent IS-weighted TD loss (eq. 16-18) on N stacked batches of B rows.

        Row block n (rows n·B .. n·B+B-1) of ``batch`` trains agent n. Returns
        (loss_N, δ_NB) with loss_n = mean_b ½ ω δ²: its gradient is -ω δ ∇Q (eq. 16);
        ``terminated`` rows do not bootstrap, truncated ones do. Rewards are scaled by
        ``DQNConfig.reward_scale``; γ applies once per transition (one decision).
        """
        loss_N, delta_NB, _ = self._losses(batch, weights_NB, grad=grad, targets=False)
        return loss_N, delta_NB

    def _losses(
        self, batch: TransitionBatch, weights_NB: torch.Tensor, *, grad: bool, targets: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(TD loss (N,), δ (N, B), target-selection loss (N,) when ``targets``)."""
        n_agents = self.spec.n_pursuers
        bsz = weights_NB.shape[1]
        gamma = self.spec.dqn.gamma
        s, w_RM, le_RMd, cap_RM = self._batch_cognition(
            batch, next_state=False, grad=grad and self.train_cognition
        )
        with torch.no_grad():
            s_next = self._batch_states(batch, next_state=True, grad=False)
            q_next_NBA = self.q_target(s_next.view(n_agents, bsz, -1))
            not_term = torch.from_numpy(~batch.terminated).to(torch.float32).view(n_agents, bsz)
            reward = torch.from_numpy(batch.reward).view(n_agents, bsz) * self.spec.dqn.reward_scale
            disc = discounts(gamma, self.spec.dqn.discount, batch.duration).view(n_agents, bsz)
            y_NB = reward + disc * not_term * q_next_NBA.max(dim=2).values
        with torch.set_grad_enabled(grad):
            q_NBA = self.q_net(s.view(n_agents, bsz, -1))
            act = torch.from_numpy(batch.action).view(n_agents, bsz, 1)
            q_sa_NB = q_NBA.gather(2, act).squeeze(2)
            delta_NB = y_NB - q_sa_NB
            loss_N = (0.5 * weights_NB * delta_NB.pow(2)).mean(dim=1)
            tgt_N = self.target_loss(s, w_RM, le_RMd, cap_RM) if targets else None
        return loss_N, delta_NB.detach(), tgt_N

    @property
    def trains_targets(self) -> bool:
        """W_g gets the target-selection loss (attention trained, weight > 0)."""
        return (
            registry.uses_attention(self.algo)
            and self.train_cognition
            and self.spec.cognition.target_loss_weight > 0.0
        )

    def _clip_per_agent(self) -> None:
        clip = self.spec.dqn.grad_clip
        if clip is not None:
            clip_stacked_(list(self.q_net.parameters()), self.spec.n_pursuers, clip)

    def gradient_step(
        self, batch: TransitionBatch, weights_NB: torch.Tensor
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of every agent on its own rows; soft target update after (eq. 19).

        Returns the TD loss (N,), mean |δ| (N,) and the target-selection loss (N,)."""
        loss_N, delta_NB, tgt = self._losses(
            batch, weights_NB, grad=True, targets=self.trains_targets
        )
        total = loss_N.sum()
        tgt_N = torch.zeros_like(loss_N) if tgt is None else tgt
        if tgt is not None:
            total = total + self.spec.cognition.target_loss_weight * tgt.sum()
        self.q_opt.zero_grad(set_to_none=True)
        self.cog_opt.zero_grad(set_to_none=True)
        total.backward()
        self._clip_per_agent()
        self.q_opt.step()
        if self.train_cognition:
            if self.spec.dqn.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(self.cognition.parameters(), self.spec.dqn.grad_clip)
            self.cog_opt.step()
        soft_update_(self.q_target, self.q_net, self.spec.dqn.tau)
        self.policy.refresh()
        return (
            loss_N.detach().numpy().astype(np.float32),
            delta_NB.abs().mean(1).numpy(),
            tgt_N.detach().numpy().astype(np.float32),
        )

    # ----------------------------------------------------------------- Algorithm 1
    def score_buffer(self) -> np.ndarray:
        """float32 (N, G): PN(E_i, θ_n) for every agent and every entry, one call."""
        feats, seg = self.buffer.pn_features()
        with torch.no_grad():
            scores = self.pn.score(
                torch.from_numpy(feats),
                torch.from_numpy(seg),
                len(self.buffer),
                self.q_net.flat_params(),
            )
        return scores.numpy().astype(np.float32)

    def update(self, epoch: int, *, epsilon: float = 0.0) -> UpdateRecord:
        """Algorithm 1 lines 1-7 for every agent; arms the PN update of lines 8-10."""
        spec = self.spec
        n_agents, g = spec.n_pursuers, len(self.buffer)
        if g == 0:
            raise RuntimeError("Algorithm 1 needs a non-empty G")
        k = spec.pn.personal_set_size
        beta = anneal_beta(epoch, spec.train.epochs, spec.pn.beta0)
        theta_NP = self.q_net.flat_params()
        # the entries each agent's personal set is drawn from (PNConfig.personal_pool)
        if spec.pn.personal_pool == "own":
            agents = self.buffer.entry_agents()
            pools = [np.flatnonzero(agents == n) for n in range(n_agents)]
            pools = [pool if pool.size else np.arange(g) for pool in pools]
        else:
            pools = [np.arange(g)] * n_agents
        scores = self.score_buffer() if self.uses_pn else np.full((n_agents, g), np.nan, np.float32)
        probs = np.zeros((n_agents, g))
        weights = np.zeros((n_agents, g))
        for n, pool in enumerate(pools):
            if self.uses_pn:
                probs[n, pool], weights[n, pool] = prioritized_sampling(
                    scores[n, pool],
                    beta=beta,
                    zeta=spec.pn.zeta,
                    lam=spec.pn.lam,
                    capacity=len(pool) if spec.pn.personal_pool == "own" else spec.train.max_cap,
                    normalization=spec.pn.is_normalization,
                )
            else:
                probs[n, pool], weights[n, pool] = 1.0 / len(pool), 1.0
        chosen_pos = np.stack(
            [self.rng.choice(g, size=k, replace=True, p=probs[n]) for n in range(n_agents)]
        )
        ids = self.buffer.entry_ids()
        lengths = self.buffer.entry_lengths()
        steps = spec.train.updates_per_epoch
        bsz = spec.dqn.batch_size
        losses = np.zeros((max(1, steps), n_agents), dtype=np.float32)
        tds = np.zeros((max(1, steps), n_agents), dtype=np.float32)
        tgt_losses = np.zeros((max(1, steps), n_agents), dtype=np.float32)
        for it in range(steps):
            pick = chosen_pos[
                np.arange(n_agents)[:, None], self.rng.integers(k, size=(n_agents, bsz))
            ]
            t = np.floor(self.rng.random((n_agents, bsz)) * lengths[pick]).astype(np.int64)
            batch = self.buffer.gather(pick.reshape(-1), t.reshape(-1))
            w_NB = torch.from_numpy(weights[np.arange(n_agents)[:, None], pick].astype(np.float32))
            losses[it], tds[it], tgt_losses[it] = self.gradient_step(batch, w_NB)
        if self.uses_pn:
            uniq, inv = np.unique(chosen_pos, return_inverse=True)
            feats, seg = self.buffer.pn_features_of(uniq)
            self._pending = _PendingPN(
                epoch=epoch,
                theta_NP=theta_NP,
                chosen_pos_NK=chosen_pos,
                chosen_ids_NK=ids[chosen_pos],
                feats_RF=feats,
                seg_R=seg,
                n_unique=len(uniq),
                pair_index_NK=inv.reshape(chosen_pos.shape),
            )
        return UpdateRecord(
            epoch=epoch,
            algo=self.algo,
            beta=beta,
            epsilon=float(epsilon),
            entry_ids=ids,
            entry_agents=self.buffer.entry_agents(),
            pn_scores=scores,
            probabilities=probs,
            is_weights=weights,
            chosen_ids=ids[chosen_pos],
            dqn_loss=losses.mean(0) if steps else losses[0],
            dqn_loss_first=losses[0],
            dqn_loss_last=losses[-1],
            td_abs_mean=tds.mean(0),
            target_loss=tgt_losses.mean(0),
            gradient_steps=steps,
        )

    def _pn_loss(self, p: _PendingPN, delta_N: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        scale = self.spec.pn.target_scale
        pred_NU = self.pn.score(
            torch.from_numpy(p.feats_RF), torch.from_numpy(p.seg_R), p.n_unique, p.theta_NP
        )
        pred_NK = pred_NU.gather(1, torch.from_numpy(p.pair_index_NK))
        err_NK = (pred_NK - delta_N[:, None]) * scale
        # eq. 7: (1/N) Σ_n [PN(E_i, θ_n) - Δr_n]², averaged over agent n's entries i
        return err_NK.pow(2).mean(dim=1).mean(), pred_NK

    def update_pn(
        self, test_reward: np.ndarray, base_reward: np.ndarray, *, steps: int = 1
    ) -> PNRecord | None:
        """Algorithm 1 lines 8-10: Δr_n = r_n - r̄_n, eq. 7, and ``steps`` PN steps.

        Returns None when no Algorithm 1 update is pending (nothing to attribute Δr to)
        or the algorithm has no PN.
        """
        p = self._pending
        if p is None or not self.uses_pn:
            return None
        self._pending = None
        delta = np.asarray(test_reward, np.float64) - np.asarray(base_reward, np.float64)
        delta_N = torch.from_numpy(delta.astype(np.float32))
        loss, pred = self._pn_loss(p, delta_N)
        first = float(loss.detach())
        pred_np = pred.detach().numpy().astype(np.float32)
        for i in range(steps):
            if i > 0:
                loss, _ = self._pn_loss(p, delta_N)
            self.pn_opt.zero_grad(set_to_none=True)
            loss.backward()
            self.pn_opt.step()
        with torch.no_grad():
            after, _ = self._pn_loss(p, delta_N)
        return PNRecord(
            epoch=p.epoch,
            test_reward=np.asarray(test_reward, np.float64),
            base_reward=np.asarray(base_reward, np.float64),
            delta_r=delta,
            chosen_ids=p.chosen_ids_NK,
            predictions=pred_np,
            loss=first,
            loss_after=float(after),
        )

    def policy_builder(self) -> Callable[[], PEPCRLPolicy]:
        """A picklable callable that rebuilds the current policy (its weights copied now)."""
        return functools.partial(
            policy_from_weights,
            self.spec.to_dict(),
            self.map,
            {k: v.detach().clone() for k, v in self.cognition.state_dict().items()},
            {k: v.detach().clone() for k, v in self.q_net.state_dict().items()},
        )

    # ----------------------------------------------------------------- checkpoints
    def _meta(self, epoch: int, agent: str) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "epoch": int(epoch),
            "agent": agent,
            "spec": self.spec.to_dict(),
            "n_lanes": self.map.n_lanes,
        }

    def save_checkpoint(self, directory: Path, epoch: int) -> list[CheckpointEntry]:
        """Write ``directory/epoch_<epoch>/``: one file per pursuer, the cognition, the PN.

        A pursuer's file holds its online and target Q-network; the cognition file also
        holds the map (RT and lane lengths) so :func:`load_policy` needs nothing else.
        Returns ``(agent, sha256, path)`` per file; the hash is of the file's bytes.
        """
        out_dir = Path(directory) / f"epoch_{epoch:05d}"
        entries: list[CheckpointEntry] = []
        for n in range(self.spec.n_pursuers):
            name = f"pursuer_{n}"
            tensors: dict[str, Any] = {
                f"online.{k}": v for k, v in self.q_net.agent_state(n).items()
            }
            tensors.update({f"target.{k}": v for k, v in self.q_target.agent_state(n).items()})
            path = out_dir / f"{name}.ckpt"
            entries.append(
                CheckpointEntry(
                    name, write_state_file(path, tensors, self._meta(epoch, name)), path
                )
            )
        entries.append(
            write_cognition_file(
                out_dir, self.cognition.state_dict(), self.map.to_tensors(),
                self._meta(epoch, "cognition"),
            )
        )  # fmt: skip
        if self.uses_pn:
            path = out_dir / "pn.ckpt"
            pn_state = {f"net.{k}": v for k, v in self.pn.state_dict().items()}
            entries.append(
                CheckpointEntry(
                    "pn", write_state_file(path, pn_state, self._meta(epoch, "pn")), path
                )
            )
        return entries
