"""The network's shared layers: masked softmax and head helpers, and the graph encoder Psi.

Psi (paper section III-B, eqs. 2-4) is GraphAttention and FeedForward layers stacked by
GraphEncoder; PositionEncoder is the position MLP that the encoder (as an ablation) and the
pose network (nope.pose_network) add to their inputs. The masked helpers and the NEG fills
are here because every part of the network uses them: the consensus (nope.consensus), the
assignment head (nope.assignment), the pose network and NOPE itself (nope.model), which
builds all of them.

Every softmax is masked, and a fully masked row gives zeros rather than NaN, so empty
graphs are safe and padding never changes a result.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

NEG = -1e4  # fill for masked logits: sigmoid and exp of it are exactly 0 in float32
NEG_BIG = -1e9  # additive attention mask: far below any logit, yet finite (no inf - inf)


def masked_softmax(logits: Tensor, mask: Tensor, dim: int = -1) -> Tensor:
    """Softmax over the entries where `mask` (broadcastable) is True; empty slices give 0."""
    logits = logits.masked_fill(~mask, torch.finfo(logits.dtype).min)
    return torch.softmax(logits, dim) * mask


def masked_log_softmax(logits: Tensor, mask: Tensor, dim: int) -> Tensor:
    """Log-softmax over the masked entries; masked entries are set to NEG."""
    logits = logits.masked_fill(~mask, torch.finfo(logits.dtype).min)
    return torch.log_softmax(logits, dim).masked_fill(~mask, NEG)


def split_heads(x: Tensor, heads: int) -> Tensor:
    """[B x N x (H*c)] -> [B x H x N x c]."""
    b, n, d = x.shape
    return x.view(b, n, heads, d // heads).transpose(1, 2)


def merge_heads(x: Tensor) -> Tensor:
    """[B x H x N x c] -> [B x N x (H*c)], the concatenation over heads of eq. 4."""
    b, h, n, c = x.shape
    return x.transpose(1, 2).reshape(b, n, h * c)


class GraphAttention(nn.Module):
    """One graph Transformer layer (eqs. 2-4) on a dense, masked neighbourhood.

    alpha_ij = softmax_{j in N(i)} q_i . (k_j + W^e a_ij) / sqrt(d_head)
    h_i     <- LayerNorm(W^h h_i + ||_heads sum_j alpha_ij (v_j + W^e a_ij))

    As in PyG's TransformerConv the edge embedding is added to the keys and the values and
    the softmax scale sits inside the exponent (eq. 3 puts sqrt(d) outside, which would make
    alpha sum to 1/sqrt(d)). Because a_ij is a scalar and W^e is linear, W^e a_ij = a_ij w_e,
    so both terms reduce to per-node dot products and the [B x N x N x d] edge tensor is
    never built. W^e has no bias, as in PyG: a constant key offset cancels in the softmax.
    """

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} is not divisible by {heads} heads")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)  # W^q, W^k, W^v
        self.edge = nn.Linear(1, dim, bias=False)  # W^e
        self.skip = nn.Linear(dim, dim)  # W^h
        self.dropout = nn.Dropout(dropout)  # on the attention coefficients, as in PyG
        self.norm = nn.LayerNorm(dim)

    def forward(self, h: Tensor, a: Tensor, bias: Tensor) -> Tensor:
        """h [B x N x d] -> [B x N x d], given the edge feature a [B x 1 x N x N] (scaled
        lengths) and the additive mask bias [B x 1 x N x N] (0 on edges, NEG_BIG elsewhere).

        The additive mask is exact for real nodes, which always have their self edge; the
        rows of padded nodes become uniform attention that no real node ever reads.
        """
        b, n, d = h.shape
        q, k, v = self.qkv(h).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        w_e = self.edge.weight.view(self.heads, 1, -1)  # [H x 1 x c]
        q = q * q.shape[-1] ** -0.5
        logits = q @ k.transpose(-1, -2) + a * (q * w_e).sum(-1, keepdim=True) + bias
        attn = self.dropout(torch.softmax(logits, dim=-1))
        message = attn @ v + (attn * a).sum(-1, keepdim=True) * w_e  # [B x H x N x c]
        return self.norm(self.skip(h) + merge_heads(message))


class FeedForward(nn.Module):
    """Residual MLP with LayerNorm, applied node-wise after each attention layer."""

    def __init__(self, dim: int, dropout: float, ratio: int = 2) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(dim, ratio * dim), nn.GELU(), nn.Dropout(dropout), nn.Linear(ratio * dim, dim)
        )
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(x + self.mlp(x))


class GraphEncoder(nn.Module):
    """Psi: input projection, then `layers` x (graph attention + feed-forward)."""

    def __init__(
        self,
        input_dim: int,
        dim: int,
        layers: int,
        heads: int,
        attention_dropout: float,
        mlp_dropout: float,
        edge_scale: float,
        mlp_ratio: int = 2,
    ) -> None:
        super().__init__()
        self.edge_scale = edge_scale  # metres; a fixed constant, so both graphs share one scale
        self.input_proj = nn.Linear(input_dim, dim)
        self.attention = nn.ModuleList(
            [GraphAttention(dim, heads, attention_dropout) for _ in range(layers)]
        )
        self.ffn = nn.ModuleList(  # mlp_ratio 0: attention only, as in the paper's eq. 4
            [
                FeedForward(dim, mlp_dropout, mlp_ratio) if mlp_ratio else nn.Identity()
                for _ in range(layers)
            ]
        )

    def forward(
        self,
        x: Tensor,
        adjacency: Tensor,
        edge_mask: Tensor,
        mask: Tensor,
        extra: Tensor | None = None,
    ) -> Tensor:
        """x [B x N x D_in] (+ extra [B x N x d]) -> embeddings [B x N x d], 0 on padding."""
        h = self.input_proj(x)
        if extra is not None:
            h = h + extra
        a = (adjacency / self.edge_scale).unsqueeze(1)  # shared by all layers
        bias = torch.zeros_like(a).masked_fill(~edge_mask.unsqueeze(1), NEG_BIG)
        for attention, ffn in zip(self.attention, self.ffn):
            h = ffn(attention(h, a, bias))
        return h.masked_fill(~mask.unsqueeze(-1), 0.0)


class PositionEncoder(nn.Module):
    """Small MLP embedding of a node's 3D position in its observer's frame."""

    def __init__(self, dim: int, scale: float) -> None:
        super().__init__()
        self.scale = scale  # metres; a fixed constant so both frames share one scale
        self.mlp = nn.Sequential(nn.Linear(3, 64), nn.ReLU(), nn.Linear(64, dim))

    def forward(self, positions: Tensor) -> Tensor:
        """[B x N x 3] -> [B x N x d]."""
        return self.mlp(positions / self.scale)
