"""The dustbin assignment head: matching probabilities from the refined logits S + D.

NOPE's default head and the shipped model's (conf "head" = "dustbin", SuperGlue/LightGlue
style): a learnable dustbin score for the nodes that match nothing, then a dual softmax, or
SuperGlue's log-space optimal transport (Sinkhorn) when `sinkhorn_iters` > 0; it is trained
with the matching NLL (nope.losses). The paper's "sigmoid" head needs no module of its own:
nope.model's NOPE.assign applies the sigmoid to S + D itself.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nope.layers import NEG, masked_log_softmax


class DustbinAssignment(nn.Module):
    """SuperGlue/LightGlue-style head: a learnable dustbin score, then normalization.

    Returns log assignment probabilities [B x (N+1) x (M+1)]; row N and column M are the
    dustbins. With `sinkhorn_iters` = 0 the normalization is a dual softmax (the product of
    the row and column softmaxes of the augmented matrix, cheap and exact under padding);
    otherwise it is SuperGlue's log-space optimal transport.
    """

    def __init__(self, sinkhorn_iters: int) -> None:
        super().__init__()
        self.iters = sinkhorn_iters
        self.dustbin = nn.Parameter(torch.tensor(1.0))  # SuperGlue's initial value

    def forward(self, s: Tensor, mask0: Tensor, mask1: Tensor) -> Tensor:
        """s [B x N x M], mask0 [B x N], mask1 [B x M] -> [B x N+1 x M+1] log probabilities."""
        b, n, m = s.shape
        z = torch.cat([s, self.dustbin.expand(b, n, 1)], dim=-1)
        z = torch.cat([z, self.dustbin.expand(b, 1, m + 1)], dim=1)
        valid0 = F.pad(mask0, (0, 1), value=True)  # [B x N+1], the dustbin row is always valid
        valid1 = F.pad(mask1, (0, 1), value=True)
        valid = valid0.unsqueeze(-1) & valid1.unsqueeze(-2)
        if self.iters == 0:
            rows = masked_log_softmax(z, valid, dim=-1)
            cols = masked_log_softmax(z, valid, dim=-2)
            out = F.pad(rows[:, :n, :m] + cols[:, :n, :m], (0, 1, 0, 1), value=0.0)
            out[:, :n, m] = rows[:, :n, m]
            out[:, n, :m] = cols[:, n, :m]
            return out.masked_fill(~valid, NEG)
        return log_optimal_transport(z.masked_fill(~valid, NEG), mask0, mask1, self.iters, valid)


def log_optimal_transport(
    z: Tensor, mask0: Tensor, mask1: Tensor, iters: int, valid: Tensor
) -> Tensor:
    """SuperGlue's Sinkhorn in log space on the augmented [B x N+1 x M+1] scores.

    Marginals are 1 per real node and (other side's count) for the dustbins, all divided by
    N + M. Padded rows and columns get mass ~0 (log NEG) and scores NEG, so their exp
    underflows to exactly 0 and they cannot influence real entries.
    """
    n = mask0.sum(-1, keepdim=True).to(z.dtype)  # [B x 1]
    m = mask1.sum(-1, keepdim=True).to(z.dtype)
    norm = -(n + m).clamp(min=1).log()  # [B x 1]

    def marginal(mask: Tensor, other: Tensor) -> Tensor:
        """log masses: norm per real node, log(other) + norm for the dustbin, NEG if none."""
        real = torch.where(mask, norm, NEG)
        dustbin = torch.where(other > 0, other.clamp(min=1).log() + norm, NEG)
        return torch.cat([real, dustbin], dim=-1)

    log_mu, log_nu = marginal(mask0, m), marginal(mask1, n)
    u, v = torch.zeros_like(log_mu), torch.zeros_like(log_nu)
    for _ in range(iters):
        u = log_mu - torch.logsumexp(z + v.unsqueeze(1), dim=2)
        v = log_nu - torch.logsumexp(z + u.unsqueeze(2), dim=1)
    out = z + u.unsqueeze(2) + v.unsqueeze(1) - norm.unsqueeze(-1)
    return out.masked_fill(~valid, NEG)
