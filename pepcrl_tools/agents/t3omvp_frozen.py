"""T3OMVP's transformer agent as detached tensors for the per-step decisions
(:class:`FrozenAgent`): the same Q-values as ``t3omvp.TransformerAgent``, without
autograd or module dispatch, and batched over the pursuers of one frame with the work
their sequences share done once (``bench decide``)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from pepcrl_tools.agents.networks import N_ACTIONS


class FrozenAgent:
    """``t3omvp.TransformerAgent``'s weights as detached tensors for the per-step decisions
    (no autograd, no module dispatch; rebuilt by the policy after every weight change).
    Each block runs one fused QKV product; the last block computes only the self token's
    query, attention, output projection and feed-forward, the one output the Q head
    reads (the keys and values still come from every token). The per-agent loop calls
    it once per pursuer on that pursuer's tokens; the batched decision
    (:meth:`decide`) runs every pursuer's sequence at once and, since the sequences are
    made of the same few tokens (``t3omvp.token_table``), embeds each distinct token and
    takes its first-block QKV product once, not once per sequence that holds it."""

    def __init__(self, agent: Any) -> None:
        def lin(m: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
            return m.weight.detach(), m.bias.detach()

        def norm(m: nn.LayerNorm) -> tuple[torch.Tensor, torch.Tensor, float]:
            return m.weight.detach(), m.bias.detach(), float(m.eps)

        self.embed, self.embed_f = lin(agent.embed), lin(agent.embed_f)
        self.q_head = lin(agent.q_head)
        self.width = agent.embed.out_features
        self._buffers: dict[tuple[str, int, int], torch.Tensor] = {}
        layers: Any = agent.encoder.layers
        self.heads = int(layers[0].self_attn.num_heads)
        self.blocks = [
            ((ly.self_attn.in_proj_weight.detach(), ly.self_attn.in_proj_bias.detach()),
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

    def decide(self, table_KX: torch.Tensor, index_NT: torch.Tensor,
               f_D: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """(N, A): Q_i of every pursuer of one frame from its token table and index
        (``t3omvp.token_table``), equal to ``self(table[index][None], f[None])[0]``."""
        n, t = index_NT.shape
        k = table_KX.shape[0]
        emb = torch.cat([nn.functional.linear(table_KX, *self.embed),
                         nn.functional.linear(f_D[None], *self.embed_f)])  # fmt: skip
        qkv = nn.functional.linear(emb, *self.blocks[0][0])  # (K + 1, 3E): once per token
        rows = torch.cat([index_NT, torch.full((n, 1), k, dtype=index_NT.dtype)], 1).view(-1)
        last = len(self.blocks) - 1
        qkv_rows = self._buffer("qkv", (rows.shape[0], qkv.shape[1]))
        torch.index_select(qkv, 0, rows, out=qkv_rows)
        x_SLE = self._block(emb.index_select(0, rows).view(n, t + 1, -1), self.blocks[0],
                            only_first=last == 0, qkv_SL3E=qkv_rows.view(n, t + 1, -1))  # fmt: skip
        for j in range(1, len(self.blocks)):
            x_SLE = self._block(x_SLE, self.blocks[j], only_first=j == last)
        return nn.functional.linear(x_SLE[:, 0], *self.q_head)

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
        hidden = self._buffer("ff", (y2.shape[0], ff1[0].shape[0]))
        torch.addmm(ff1[1], y2, ff1[0].t(), out=hidden)
        z = lin(torch.relu_(hidden), *ff2).view(y.shape)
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
