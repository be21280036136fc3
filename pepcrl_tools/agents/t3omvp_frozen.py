"""T3OMVP's transformer agent as plain tensors, the module's Q-values without its module
dispatch: :class:`AgentMath` over a whole training batch (the learner's gradient steps,
through the live parameters, and its target network's bootstrap), and
:class:`FrozenAgent`, detached, for the per-step decisions (``bench decide``). Both do
the work that the pursuers' sequences share once, since the sequences are made of the
same few tokens (``t3omvp.token_table``)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from pepcrl_tools.agents.networks import N_ACTIONS


class AgentMath:
    """``t3omvp.TransformerAgent``'s weights as tensors and its forward pass as products:
    detached, or (``live=True``) the module's own parameters, so that autograd reaches
    them. Each block runs one fused QKV product; the last block computes only the self
    token's query, attention, output projection and feed-forward, the one output the Q
    head reads (the keys and values still come from every token). Over token tables
    (:meth:`table_q`), each distinct token of a frame is embedded, and takes its
    first-block QKV product, once, not once per sequence that holds it: about 2.4x fewer
    multiply-adds than the module at T3OMVP's width, for the same function."""

    def __init__(self, agent: Any, *, live: bool = False) -> None:
        def lin(m: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
            return keep(m.weight), keep(m.bias)

        def norm(m: nn.LayerNorm) -> tuple[torch.Tensor, torch.Tensor, float]:
            return keep(m.weight), keep(m.bias), float(m.eps)

        def keep(w: torch.Tensor) -> torch.Tensor:
            return w if live else w.detach()

        self.live = live
        self.embed, self.embed_f = lin(agent.embed), lin(agent.embed_f)
        self.q_head = lin(agent.q_head)
        self.width = agent.embed.out_features
        self._buffers: dict[tuple[str, int, int], torch.Tensor] = {}
        layers: Any = agent.encoder.layers
        self.heads = int(layers[0].self_attn.num_heads)
        self.blocks = [
            ((keep(ly.self_attn.in_proj_weight), keep(ly.self_attn.in_proj_bias)),
             lin(ly.self_attn.out_proj), lin(ly.linear1), lin(ly.linear2), norm(ly.norm1),
             norm(ly.norm2))
            for ly in layers
        ]  # fmt: skip

    def __call__(self, tokens_BNTX: torch.Tensor, f_BD: torch.Tensor) -> torch.Tensor:
        """(B, N, A): the same Q-values as ``TransformerAgent.forward``."""
        b, n, t, _ = tokens_BNTX.shape
        e = self.width
        x = nn.functional.linear(tokens_BNTX, *self.embed)
        f = nn.functional.linear(f_BD, *self.embed_f)[:, None, None, :].expand(b, n, 1, e)
        x_SLE = torch.cat([x, f], dim=2).reshape(b * n, t + 1, e)
        last = len(self.blocks) - 1
        for k, block in enumerate(self.blocks):
            x_SLE = self._block(x_SLE, block, only_first=k == last)
        return nn.functional.linear(x_SLE[:, 0], *self.q_head).view(b, n, N_ACTIONS)

    def table_q(self, table_BKX: torch.Tensor, index_BNT: torch.Tensor,
                f_BD: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """(B, N, A): the Q-values of ``TransformerAgent.forward`` on ``table[b, index[b]]``
        (``t3omvp.token_table``), with each frame's K distinct tokens and F embedded and
        QKV-projected once, then gathered into the N sequences."""
        b, k, _ = table_BKX.shape
        n, t = index_BNT.shape[1:]
        e = self.width
        lin = nn.functional.linear
        emb = torch.cat([lin(table_BKX, *self.embed), lin(f_BD, *self.embed_f)[:, None]], 1)
        rows = torch.cat([index_BNT, index_BNT.new_full((b, n, 1), k)], 2)  # F: row K
        rows = (rows + (k + 1) * torch.arange(b)[:, None, None]).view(-1)
        x_SLE = emb.reshape(-1, e).index_select(0, rows).view(b * n, t + 1, e)
        last = len(self.blocks) - 1
        qkv = None
        if last > 0:  # a last block projects the self token only: no QKV table
            qkv = lin(emb, *self.blocks[0][0]).reshape(-1, 3 * e).index_select(0, rows)
            qkv = qkv.view(b * n, t + 1, 3 * e)
        x_SLE = self._block(x_SLE, self.blocks[0], only_first=last == 0, qkv_SL3E=qkv)
        for j in range(1, last + 1):
            x_SLE = self._block(x_SLE, self.blocks[j], only_first=j == last)
        return lin(x_SLE[:, 0], *self.q_head).view(b, n, N_ACTIONS)

    def _block(self, x_SLE: torch.Tensor, block: Any, *, only_first: bool,
               qkv_SL3E: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        """A post-norm encoder layer (ReLU, no dropout), for every token or the first
        (``qkv_SL3E``: its input's QKV product, already taken)."""
        (w_in, b_in), out, ff1, ff2, (n1w, n1b, n1e), (n2w, n2b, n2e) = block
        s, length, e = x_SLE.shape
        lin = nn.functional.linear
        if only_first:
            att = self._first_attention(x_SLE, w_in, b_in)
            x_SLE = x_SLE[:, :1]
        else:
            qkv = lin(x_SLE, w_in, b_in) if qkv_SL3E is None else qkv_SL3E
            q, k, v = qkv.view(s, length, 3, self.heads, -1).permute(2, 0, 3, 1, 4).unbind(0)
            scores = torch.matmul(q, k.transpose(-1, -2)) * (e // self.heads) ** -0.5
            att = torch.matmul(torch.softmax(scores, dim=-1), v)  # (S, h, L, e / h)
            att = att.transpose(1, 2).reshape(s, length, e)
        y = nn.functional.layer_norm(x_SLE + lin(att, *out), (e,), n1w, n1b, n1e)
        y2 = y.view(-1, e)
        if self.live:  # autograd: no workspace written in place
            hidden = torch.relu(lin(y2, *ff1))
        else:
            hidden = self._buffer("ff", (y2.shape[0], ff1[0].shape[0]))
            torch.relu_(torch.addmm(ff1[1], y2, ff1[0].t(), out=hidden))
        z = lin(hidden, *ff2).view(y.shape)
        return nn.functional.layer_norm(y + z, (e,), n2w, n2b, n2e)

    def _buffer(self, name: str, shape: tuple[int, int]) -> torch.Tensor:
        """A workspace of this shape kept between calls, for the two largest products
        (the decisions repeat the same shapes; a fresh tensor this large is a fresh
        memory mapping whose pages fault on first write, every call)."""
        buf = self._buffers.get((name, *shape))
        if buf is None:
            buf = self._buffers[(name, *shape)] = torch.empty(shape)
        return buf

    def _first_attention(
        self, x_SLE: torch.Tensor, w_in: torch.Tensor, b_in: torch.Tensor
    ) -> torch.Tensor:
        """(S, 1, E): multi-head attention of the first token over all L, with the key
        and value products moved to the one query (q·(W_k x + b_k) = (W_kᵀq)·x + q·b_k,
        whose second term shifts a head's scores alike and leaves its softmax as it is;
        Σ p (W_v x + b_v) = W_v (Σ p x) + b_v), so no token but the first is projected."""
        s, _, e = x_SLE.shape
        h = self.heads
        d = e // h
        q_hSd = nn.functional.linear(x_SLE[:, 0], w_in[:e], b_in[:e]).view(s, h, d).transpose(0, 1)
        qk_ShE = torch.bmm(q_hSd, w_in[e : 2 * e].view(h, d, e)).transpose(0, 1) * d**-0.5
        p_ShL = torch.softmax(torch.bmm(qk_ShE, x_SLE.transpose(1, 2)), dim=-1)
        z_hSE = torch.bmm(p_ShL, x_SLE).transpose(0, 1)  # each head's weighted mean token
        att_hSd = torch.bmm(z_hSE, w_in[2 * e :].view(h, d, e).transpose(1, 2))
        return (att_hSd.transpose(0, 1).reshape(s, e) + b_in[2 * e :])[:, None, :]


class FrozenAgent(AgentMath):
    """:class:`AgentMath`, detached, for the per-step decisions (no autograd; rebuilt by
    the policy after every weight change). The per-agent loop calls it once per pursuer
    on that pursuer's tokens; the batched decision (:meth:`decide`, :class:`_Decision`)
    runs every pursuer's sequence of one frame at once, in workspaces made once per
    shape."""

    def __init__(self, agent: Any) -> None:
        super().__init__(agent)
        self._plans: dict[tuple[int, int, int], _Decision] = {}

    def decide(self, table_KX: torch.Tensor, index_NT: torch.Tensor,
               f_D: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """(N, A): Q_i of every pursuer of one frame from its token table and index
        (``t3omvp.token_table``), bit for bit ``table_q(table[None], index[None],
        f[None])[0]``; run by a :class:`_Decision` made once per shape."""
        n, t = index_NT.shape
        key = (n, t, table_KX.shape[0])
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = _Decision(self, *key)
        return plan(table_KX, index_NT, f_D)


class _Decision:
    """:meth:`FrozenAgent.decide` for one shape (N sequences of T tokens and F, a table
    of K tokens): its workspaces, and every view of them and of the weights, made once.

    The Q-values are bit for bit those of :meth:`AgentMath.table_q` on the one frame
    (what ``decide`` ran before; ``tests/test_baselines.py`` holds it): the same products
    (``addmm``, and one ``bmm`` per attention product over every sequence and head) on
    operands of the same shapes and layouts, and the same reductions and element-wise
    steps. Only the work around the products differs. Each distinct token is embedded,
    and takes its first-block QKV product, once. One gather lays out the per-head Q, K
    and V, where the sequence-wise path copies them out of each sequence's QKV rows.
    Every intermediate except the layer norms' outputs is written in place into these
    workspaces, and no view is rebuilt per call."""

    def __init__(self, net: FrozenAgent, n: int, t: int, k: int) -> None:
        h, e = net.heads, net.width
        d, length = e // h, t + 1
        s, r = n, n * (t + 1)
        self.net, self.scale = net, d**-0.5
        self.embed = (net.embed[1], net.embed[0].t())
        self.embed_f = (net.embed_f[1], net.embed_f[0].t())
        self.q_head = (net.q_head[1], net.q_head[0].t())
        # pursuer i's sequence: its T table rows, then F (row K of the embeddings)
        self.rows_SL = torch.full((s, length), k, dtype=torch.int64)
        self.rows, self.rows_ST = self.rows_SL.view(-1), self.rows_SL[:, :t]
        self.shape_SLE = (s, length, e)
        self.x_RE = torch.empty(r, e)
        # the token QKV table viewed as (K + 1) 3h rows of d, row (token, part, head);
        # gathered as (part, sequence, head, position): each part an (S h, L, d) batch
        self.part_head = torch.arange(3 * h).view(3, 1, h, 1)
        self.rows_1S1L = self.rows_SL[None, :, None, :]
        self.sel_3ShL = torch.empty(3, s, h, length, dtype=torch.int64)
        self.sel = self.sel_3ShL.view(-1)
        self.qkv_heads = torch.empty(3 * s * h * length, d)
        self.q, k_, self.v = self.qkv_heads.view(3, s * h, length, d).unbind(0)
        self.k_t = torch.empty(s * h, d, length)
        self.k_src = k_.transpose(1, 2)
        self.scores = torch.empty(s * h, length, length)
        self.att = torch.empty(s * h, length, d)
        self.att_src = self.att.view(s, h, length, d).transpose(1, 2)
        self.att_RE = torch.empty(r, e)
        self.att_dst = self.att_RE.view(s, length, h, d)
        ff = net.blocks[0][2][0].shape[0]
        self.proj_RE, self.ff_RF, self.ff2_RE = (torch.empty(r, w) for w in (e, ff, e))
        # the last block, self tokens only
        self.q_Se = torch.empty(s, e)
        self.q_hSd = self.q_Se.view(s, h, d).transpose(0, 1)
        self.qk_hSE = torch.empty(h, s, e)
        self.qk_ShE = self.qk_hSE.transpose(0, 1)
        self.logits_ShL = torch.empty(s, h, length)
        self.z_ShE = torch.empty(s, h, e)
        self.z_hSE = self.z_ShE.transpose(0, 1)
        self.att_hSd = torch.empty(h, s, d)
        self.att_Shd_src = self.att_hSd.transpose(0, 1)
        self.att_Shd = torch.empty(s, h, d)
        self.att_Se = self.att_Shd.view(s, e)
        self.y_Se, self.ff_SF, self.ff2_Se = (torch.empty(s, w) for w in (e, ff, e))
        self.blocks = [self._weights(block, h) for block in net.blocks]

    @staticmethod
    def _weights(block: Any, h: int) -> dict[str, Any]:
        """One block's weights as its products take them: views, no copies."""
        (w_in, b_in), out, ff1, ff2, norm1, norm2 = block
        e = w_in.shape[1]
        d = e // h
        return {"in": (b_in, w_in.t()), "q": (b_in[:e], w_in[:e].t()),
                "k_hdE": w_in[e : 2 * e].view(h, d, e),
                "v_hEd": w_in[2 * e :].view(h, d, e).transpose(1, 2),
                "b_v_hd": b_in[2 * e :].view(h, d), "out": (out[1], out[0].t()),
                "ff1": (ff1[1], ff1[0].t()), "ff2": (ff2[1], ff2[0].t()), "norm1": norm1,
                "norm2": norm2, "block": block}  # fmt: skip

    def __call__(self, table_KX: torch.Tensor, index_NT: torch.Tensor,
                 f_D: torch.Tensor) -> torch.Tensor:  # fmt: skip
        emb = torch.cat([torch.addmm(self.embed[0], table_KX, self.embed[1]),
                         torch.addmm(self.embed_f[0], f_D[None], self.embed_f[1])])  # fmt: skip
        self.rows_ST.copy_(index_NT)
        torch.index_select(emb, 0, self.rows, out=self.x_RE)
        blocks = self.blocks
        if len(blocks) == 1:
            return self._last(self.x_RE.view(self.shape_SLE), blocks[0])
        x_SLE = self._first(emb, blocks[0])
        for j in range(1, len(blocks) - 1):
            x_SLE = self.net._block(x_SLE, blocks[j]["block"], only_first=False)
        return self._last(x_SLE, blocks[-1])

    def _first(self, emb: torch.Tensor, w: dict[str, Any]) -> torch.Tensor:
        """(S, L, E): the first block over every token of every sequence."""
        qkv = torch.addmm(w["in"][0], emb, w["in"][1])  # (K + 1, 3E): once per token
        torch.add(self.part_head, self.rows_1S1L, alpha=self.part_head.numel(), out=self.sel_3ShL)
        torch.index_select(qkv.view(-1, self.qkv_heads.shape[1]), 0, self.sel, out=self.qkv_heads)
        self.k_t.copy_(self.k_src)
        torch.bmm(self.q, self.k_t, out=self.scores).mul_(self.scale)
        torch.bmm(torch.softmax(self.scores, dim=-1), self.v, out=self.att)
        self.att_dst.copy_(self.att_src)
        y = torch.addmm(w["out"][0], self.att_RE, w["out"][1], out=self.proj_RE).add_(self.x_RE)
        e = self.shape_SLE[2:]
        y = nn.functional.layer_norm(y, e, *w["norm1"])
        torch.relu_(torch.addmm(w["ff1"][0], y, w["ff1"][1], out=self.ff_RF))
        z = torch.addmm(w["ff2"][0], self.ff_RF, w["ff2"][1], out=self.ff2_RE).add_(y)
        return nn.functional.layer_norm(z, e, *w["norm2"]).view(self.shape_SLE)

    def _last(self, x_SLE: torch.Tensor, w: dict[str, Any]) -> torch.Tensor:
        """(S, A): the Q head on the last block's self-token outputs."""
        e = x_SLE.shape[2]
        x0 = x_SLE[:, 0]
        torch.addmm(w["q"][0], x0, w["q"][1], out=self.q_Se)
        torch.bmm(self.q_hSd, w["k_hdE"], out=self.qk_hSE).mul_(self.scale)
        torch.bmm(self.qk_ShE, x_SLE.transpose(1, 2), out=self.logits_ShL)
        torch.bmm(torch.softmax(self.logits_ShL, dim=-1), x_SLE, out=self.z_ShE)
        torch.bmm(self.z_hSE, w["v_hEd"], out=self.att_hSd)
        torch.add(self.att_Shd_src, w["b_v_hd"], out=self.att_Shd)
        y = torch.addmm(w["out"][0], self.att_Se, w["out"][1], out=self.y_Se).add_(x0)
        y = nn.functional.layer_norm(y, (e,), *w["norm1"])
        torch.relu_(torch.addmm(w["ff1"][0], y, w["ff1"][1], out=self.ff_SF))
        z = torch.addmm(w["ff2"][0], self.ff_SF, w["ff2"][1], out=self.ff2_Se).add_(y)
        x = nn.functional.layer_norm(z, (e,), *w["norm2"])
        return torch.addmm(self.q_head[0], x, self.q_head[1])
