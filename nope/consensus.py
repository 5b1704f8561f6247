"""The similarity S of two graphs' embeddings (eq. 5) and its graph-consensus refinement D.

The high level's middle (paper section III-B): nope.model's NOPE scores every node pair
with Similarity, refines the logits with GraphConsensus and hands them to the assignment
head (nope.assignment). Psi_2, the consensus's own message-passing network, is here too: it
serves nothing else.

The consensus term. The paper writes D = (S^T Psi(J, A) - Psi(S^T J, A'))^T with J [n x r].
That does not type-check as a correction to S [n x m]: S^T Psi(J, A) is [m x r], so D is
[r x m]; it is also not what the cited consensus theorem (Fey et al., DGMC, ICLR 2020)
compares. We implement DGMC's dense update instead, which is what the equation abbreviates:

    for each of `consensus_steps` steps:
        C   = softmax_j(S)                       soft correspondence             [B x N x M]
        o   = Psi_2(J, A)                        J: r random indicator features  [B x N x r']
        o'  = Psi_2(C^T J, A')                   J transported to the mate graph [B x M x r']
        D_ij = MLP(o_i - o'_j)                   a scalar per node pair          [B x N x M]
        S  <- S + D

Psi_2 is a small message-passing network (DGMC's RelCNN with an edge-length gate) that sees
only the random node colours and the frame-invariant edge lengths, never the visual
features, so o_i = o'_j exactly when C maps the neighbourhood of i onto that of j; the MLP
turns the disagreement into a logit correction. (As written, the paper's D would also need the
same J on both sides; DGMC's form compares J with its transport C^T J, which is the point.)
During training J is resampled at every call (DGMC); in eval mode J is a fixed buffer indexed
by node position, so inference is deterministic and a pair gives the same result whatever
batch it is padded into. The paper's indicator function epsilon(S + D, tau) is applied only at
inference (nope.matching); training uses the logits.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nope.layers import masked_softmax


class Similarity(nn.Module):
    """S_ij = <W h_i, W h'_j> / sqrt(d) + b (eq. 5 with a learned projection and bias).

    The encoder ends in LayerNorm, so every embedding has norm about sqrt(d): raw dot
    products would be O(d) (up to 256) and saturate the sigmoid and the consensus softmax at
    initialisation, killing their gradients. Dividing by sqrt(d), as in scaled dot-product
    attention, keeps the initial logits O(1). The scalar bias lets the decision boundary
    sigmoid = 0.5 move without distorting the embedding geometry.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(dim, dim)
        self.bias = nn.Parameter(torch.zeros(()))

    def forward(self, h0: Tensor, h1: Tensor) -> Tensor:
        """h0 [B x N x d], h1 [B x M x d] -> S [B x N x M]."""
        p0, p1 = self.proj(h0), self.proj(h1)
        return p0 @ p1.transpose(-1, -2) * p0.shape[-1] ** -0.5 + self.bias


class ConsensusConv(nn.Module):
    """One Psi_2 layer: x_i <- ReLU(W_1 x_i + W_2 sum_j k(a_ij) x_j / deg(i)).

    DGMC's RelCNN (root weight plus mean over neighbours) with a learned edge-length gate
    k(a) = sigmoid(w a + b). Psi_2 only has to spread random node colours over each
    neighbourhood, so a cheap sum-aggregation suits it better than attention, whose
    queries would be random; it runs 3 x 2 times per forward, so its op count matters.
    """

    def __init__(self, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.root = nn.Linear(in_dim, out_dim)  # W_1
        self.neighbour = nn.Linear(in_dim, out_dim, bias=False)  # W_2
        self.gate = nn.Linear(1, 1)  # k(a)

    def weights(self, a: Tensor, neighbours: Tensor) -> Tensor:
        """Aggregation weights [B x N x N] from scaled lengths a and the neighbour mask."""
        k = torch.sigmoid(self.gate(a.unsqueeze(-1)).squeeze(-1)) * neighbours
        return k / neighbours.sum(-1, keepdim=True).clamp(min=1)

    def forward(self, x: Tensor, weights: Tensor) -> Tensor:
        """x [B x N x c_in] -> [B x N x c_out]."""
        return torch.relu(self.root(x) + self.neighbour(weights @ x))


class ConsensusNet(nn.Module):
    """Psi_2: a few ConsensusConv layers on random node colours and edge lengths only."""

    def __init__(self, in_dim: int, dim: int, layers: int, edge_scale: float) -> None:
        super().__init__()
        self.edge_scale = edge_scale
        dims = [in_dim] + [dim] * layers
        self.layers = nn.ModuleList([ConsensusConv(i, o) for i, o in zip(dims[:-1], dims[1:])])

    def prepare(self, adjacency: Tensor, edge_mask: Tensor) -> list[Tensor]:
        """Per-layer aggregation weights; the graphs do not change across consensus steps."""
        eye = torch.eye(adjacency.shape[-1], dtype=torch.bool, device=adjacency.device)
        neighbours = (edge_mask & ~eye).to(adjacency.dtype)
        return [layer.weights(adjacency / self.edge_scale, neighbours) for layer in self.layers]

    def forward(self, x: Tensor, weights: list[Tensor]) -> Tensor:
        for layer, w in zip(self.layers, weights):
            x = layer(x, w)
        return x


class GraphConsensus(nn.Module):
    """DGMC neighbourhood consensus: S <- S + MLP(Psi_2(J) - Psi_2(softmax(S)^T J))."""

    def __init__(
        self, psi_2: ConsensusNet, rnd_dim: int, out_dim: int, steps: int, max_nodes: int, seed: int
    ) -> None:
        super().__init__()
        self.psi_2, self.rnd_dim, self.steps = psi_2, rnd_dim, steps
        # MLP(o_i - o'_j): its first layer is linear, so it is applied to o and o' separately
        # and only the ReLU and the output layer see the [B x N x M x r'] difference tensor.
        self.mlp_in = nn.Linear(out_dim, out_dim)
        self.mlp_out = nn.Linear(out_dim, 1)
        # Not saved in checkpoints: it is a pure function of the seed (kept in the conf), so
        # a half-precision checkpoint cannot round it and old checkpoints stay loadable.
        generator = torch.Generator().manual_seed(seed)
        indicators = torch.randn(steps, max_nodes, rnd_dim, generator=generator)
        self.register_buffer("eval_indicators", indicators, persistent=False)

    def indicators(self, b: int, n: int, like: Tensor) -> Tensor:
        """Random node colours J [steps x B x N x r]: fresh when training, a fixed buffer in
        eval."""
        if self.training:  # one draw per step, as the steps would make them
            shape, dtype, device = (b, n, self.rnd_dim), like.dtype, like.device
            draws = [torch.randn(shape, dtype=dtype, device=device) for _ in range(self.steps)]
            return torch.stack(draws)
        return self.eval_indicators[:, :n].to(like.dtype).unsqueeze(1).expand(-1, b, n, -1)

    def forward(self, s: Tensor, graph: dict[str, Tensor]) -> Tensor:
        """s [B x L x L] logits; graph holds [2B x ...] adjacency, edge_mask, mask (ego first)."""
        if self.steps == 0:
            return s
        b, n, _ = s.shape
        mask0, mask1 = graph["mask"].chunk(2)  # ego, mate (chunk: traceable, split(b) is not)
        pair_mask = mask0.unsqueeze(-1) & mask1.unsqueeze(-2)
        off_pairs = ~pair_mask
        weights = self.psi_2.prepare(graph["adjacency"], graph["edge_mask"])
        # What no step changes, made once: every step's colours, the MLP's first weight
        colours = self.indicators(b, n, s) * mask0.unsqueeze(-1)  # [steps x B x N x r]
        w_in = self.mlp_in.weight.T
        for j0 in colours.unbind(0):  # [B x N x r]
            correspondence = masked_softmax(s, pair_mask, dim=-1)  # [B x N x M]
            j1 = correspondence.transpose(-1, -2) @ j0  # [B x M x r]
            o0, o1 = self.psi_2(torch.cat([j0, j1]), weights).chunk(2)
            diff = self.mlp_in(o0).unsqueeze(2) - (o1 @ w_in).unsqueeze(1)
            # In place: the [B x N x M x r'] tensor dominates the cost on large batches.
            delta = self.mlp_out(F.relu(diff, inplace=True)).squeeze(-1)  # [B x N x M]
            s = s + delta.masked_fill(off_pairs, 0.0)
        return s
