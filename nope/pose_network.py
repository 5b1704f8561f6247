"""The low-level pose network (paper section III-C): the mate's pose from both embeddings.

Index embeddings U[i] (eq. 8), with `pose_positions` plus an MLP of each node's own-frame
position, bidirectional position-aware cross-attention (CrossBlock, eqs. 9-10),
attention-gate pooling (AttentionGatePool, eqs. 11-13) and an MLP from both pooled
embeddings to a translation [3] and a unit quaternion [4] (w, x, y, z). No sign is imposed
on the quaternion; the loss is sign invariant. nope.model's NOPE builds it from its conf and
feeds it the encoder's embeddings.
"""

from __future__ import annotations

from types import SimpleNamespace

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nope.layers import PositionEncoder, masked_softmax, merge_heads, split_heads


class CrossBlock(nn.Module):
    """Position-aware cross-attention (eqs. 9-10): x <- LayerNorm(x + MLP(CrossAttn(x, y)))."""

    def __init__(self, dim: int, heads: int, dropout: float, ratio: int = 2) -> None:
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)  # W^Q
        self.kv = nn.Linear(dim, 2 * dim)  # W^K, W^V
        self.mlp = nn.Sequential(
            nn.Linear(dim, ratio * dim), nn.GELU(), nn.Dropout(dropout), nn.Linear(ratio * dim, dim)
        )
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: Tensor, y: Tensor, y_mask: Tensor) -> Tensor:
        """x [B x N x d] attends to y [B x M x d] (valid where y_mask [B x M]) -> [B x N x d].

        Eq. 10 writes the values as H W^V of the querying graph; cross-attention weights
        index the other graph's nodes, so the values must come from y (as implemented).
        """
        q = split_heads(self.q(x), self.heads)
        k, v = (split_heads(t, self.heads) for t in self.kv(y).chunk(2, dim=-1))
        logits = q @ k.transpose(-1, -2) * q.shape[-1] ** -0.5
        attn = masked_softmax(logits, y_mask[:, None, None, :])
        return self.norm(x + self.mlp(merge_heads(attn @ v)))


class AttentionGatePool(nn.Module):
    """Attention-gate pooling (eqs. 11-13): self-attention, gate MLP, softmax, weighted sum."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.qkv = nn.Linear(dim, 3 * dim)
        self.gate = nn.Sequential(nn.Linear(dim, dim // 2), nn.ReLU(), nn.Linear(dim // 2, 1))

    def forward(self, h: Tensor, mask: Tensor) -> Tensor:
        """h [B x N x d], mask [B x N] -> pooled [B x d]; an empty graph pools to 0."""
        q, k, v = self.qkv(h).chunk(3, dim=-1)
        attn = masked_softmax(q @ k.transpose(-1, -2) * q.shape[-1] ** -0.5, mask.unsqueeze(1))
        weighted = attn @ v  # eq. 11
        g = masked_softmax(self.gate(weighted).squeeze(-1), mask)  # eq. 12, over valid nodes
        return (g.unsqueeze(-1) * h).sum(1)  # eq. 13


class PoseNetwork(nn.Module):
    """Low-level network: U[i] (+ position MLP), cross-attention, pooling, pose MLP."""

    def __init__(self, conf: SimpleNamespace) -> None:
        super().__init__()
        d = conf.dim
        self.index_embed = nn.Embedding(conf.max_nodes, d)  # U of eq. 8
        self.positions = PositionEncoder(d, conf.position_scale) if conf.pose_positions else None
        self.layers = nn.ModuleList(
            [
                CrossBlock(d, conf.pose_heads, conf.pose_dropout, max(conf.mlp_ratio, 1))
                for _ in range(conf.pose_layers)
            ]
        )
        self.pool = AttentionGatePool(d)
        self.head = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU(), nn.Linear(d, 7))
        self.translation_scale = conf.translation_scale
        with torch.no_grad():  # start at the identity rotation rather than a random one
            self.head[-1].bias[3:] = torch.tensor([1.0, 0.0, 0.0, 0.0])

    def forward(self, h: Tensor, positions: Tensor, mask: Tensor) -> dict[str, Tensor]:
        """h [2B x L x d], positions [2B x L x 3], mask [2B x L] (ego first, then mate)."""
        b = h.shape[0] // 2
        x = h + self.index_embed.weight[: h.shape[1]]  # H^ = H + P, eq. 8
        if self.positions is not None:
            x = x + self.positions(positions)
        swap = torch.cat([torch.arange(b, 2 * b), torch.arange(b)]).to(h.device)
        for layer in self.layers:  # ego->mate and mate->ego at once, from the same input
            x = layer(x, x[swap], mask[swap])
        pooled = self.pool(x, mask)  # [2B x d]
        out = self.head(torch.cat([pooled[:b], pooled[b:]], dim=-1))  # [B x 7]
        return {
            "pose_t": out[:, :3] * self.translation_scale,
            "pose_q": F.normalize(out[:, 3:], dim=-1, eps=1e-8),
        }
