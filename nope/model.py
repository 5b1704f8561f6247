"""The NOPE network (paper section III): high-level CoID matching and low-level pose regression.

High level (III-B). A Transformer graph-attention encoder Psi (eqs. 2-4, PyG TransformerConv
semantics) embeds each graph from its visual features and its Delaunay edge lengths; the
similarity S = H H'^T (eq. 5) is then refined by a graph-consensus term D and read out by an
assignment head.

Why only edge lengths, not absolute positions, enter the matching encoder: each vehicle's
positions live in its own frame, and the unknown relative pose between the frames is exactly
what we are solving for. An embedding of absolute positions would make two views of one
object look different whenever the vehicles face different ways, and the encoder would have
to learn SE(3) invariance from data. Edge lengths are invariant to any rigid motion, so the
matching is rotation- and translation-invariant by construction (`encoder_positions` turns
the absolute embedding on for an ablation). The low-level pose network, in contrast, must see
absolute positions: the relative pose is a function of where the shared objects lie in each
frame, which no frame-invariant quantity carries (`pose_positions`, on by default; the
paper's network only has the index embedding U, which is a weak proxy for position when
nodes are sorted by range).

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

Assignment heads (conf "head"): "sigmoid" (the paper's NOPE head) scores every pair
independently with sigmoid(S + D), trained with balanced BCE; "dustbin" (SuperGlue/LightGlue
style; the default and the shipped model's) appends a learnable dustbin score and normalizes
with a dual softmax, or with log-space Sinkhorn when `sinkhorn_iters` > 0, trained with the
matching NLL.

Low level (III-C). Index embeddings U[i] (eq. 8), bidirectional position-aware cross-attention
(eqs. 9-10), attention-gate pooling (eqs. 11-13) and an MLP from both pooled embeddings to a
translation [3] and a unit quaternion [4] (w, x, y, z). No sign is imposed on the quaternion;
the loss is sign invariant.

Two levels, two losses. By default L_low does not reach the encoder (`detach_pose_input`):
the paper gives the levels separate losses, and the position term (metres^2, ~100 at the
start) otherwise dominates the shared encoder's gradient; in our overfit runs it slowed the
matching several-fold. The pose network still reads the encoder's embeddings.

Padding. Inside `forward` both graphs are padded to one length L = max(N, M, 1) so ego and mate
run through shared modules as one [2B x L] batch. Every softmax is masked, and a fully masked
row gives zeros rather than NaN, so empty graphs are safe and padding never changes a result.

This module is the network alone. The decisions made from its output (matches, overlap, the
reported pose) are nope.predict's, checkpoints are nope.checkpoint's, and `NOPE.compile()`
opts in to running the high level as a TorchScript trace for inference.
"""

from __future__ import annotations

import warnings
import weakref
from types import SimpleNamespace
from typing import Any

import torch
import torch.nn.functional as F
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


class _HighLevel(nn.Module):
    """Stacked graph tensors -> H [2B x L x d] and `NOPE.assign`'s outputs (OUTPUTS, in order).

    What NOPE.high_level traces. It takes no Python numbers, and the modules it runs take
    every size from their inputs' shapes (chunk(2), never split(b)), so one trace holds for
    every batch and graph size: N and M come from the shapes of the unstacked masks.
    """

    OUTPUTS = ("initial_scores", "scores", "assignment_logits", "match_probs")

    def __init__(self, model: NOPE) -> None:
        super().__init__()
        self.model = model

    def forward(
        self,
        features: Tensor,
        positions: Tensor,
        adjacency: Tensor,
        edge_mask: Tensor,
        mask: Tensor,
        ego_mask: Tensor,
        mate_mask: Tensor,
    ) -> tuple[Tensor, ...]:
        g = {
            "features": features, "positions": positions, "adjacency": adjacency,
            "edge_mask": edge_mask, "mask": mask,
        }  # fmt: skip
        h = self.model.encode(g)
        out = self.model.assign(h, g, ego_mask.shape[1], mate_mask.shape[1])
        return (h, *(out[key] for key in self.OUTPUTS))

    @staticmethod
    def example(model: NOPE) -> tuple[Tensor, ...]:
        """Inputs to trace with: 2 pairs of 5 and 4 nodes, one of them padding; the values
        do not matter (nothing the trace records depends on them), only dtype and device."""
        like = next(model.parameters())
        generator = torch.Generator().manual_seed(0)
        rand = lambda *shape: torch.rand(*shape, generator=generator).to(like)  # noqa: E731
        mask = torch.ones(4, 5, dtype=torch.bool)
        mask[1, 4] = False
        mask[2:, 4] = False  # the mates' padding up to the egos' 5 nodes
        edges = mask.unsqueeze(-1) & mask.unsqueeze(-2)
        device = like.device
        return (
            rand(4, 5, model.conf.input_dim), rand(4, 5, 3), rand(4, 5, 5) * 20 * edges,
            edges.to(device), mask.to(device), mask[:2].to(device), mask[2:, :4].to(device),
        )  # fmt: skip


# NOPE._traced's traces, by model: outside the modules, so that they are in no state dict
_TRACES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class NOPE(nn.Module):
    """High-level CoID matching plus low-level pose regression, dict in and dict out.

    Input `data` (see nope.batch): ego_/mate_ features [B x N x D], positions [B x N x 3],
    mask [B x N], adjacency [B x N x N], edge_mask [B x N x N] (mate: M in place of N).
    Output of `forward`:
        scores             [B x N x M]  final logits S + D (NEG on padding)
        initial_scores     [B x N x M]  logits S before consensus (for deep supervision)
        assignment_logits  what the loss consumes: = scores for the sigmoid head,
                           log assignment [B x N+1 x M+1] for the dustbin head
        match_probs        [B x N x M]  matching probability (0 on padding), thresholded by tau
        pose_t [B x 3], pose_q [B x 4]  the mate's pose in the ego frame (q unit, w, x, y, z)
    """

    # The defaults are the project's model: the shipped nope/assets/nope-default.pt and
    # `v2x train` use dim 128 and the dustbin head. A checkpoint stores its whole conf
    # (nope.checkpoint), so changing a default here never changes a loaded model.
    default_conf: dict[str, Any] = {
        "input_dim": 384,  # width of the visual features (DINOv2 ViT-S/14)
        "dim": 128,  # width d of every node embedding
        "mlp_ratio": 2,  # hidden width of every feed-forward MLP, in multiples of dim
        "encoder_layers": 2,  # L graph-attention layers in Psi
        "encoder_heads": 4,  # attention heads in Psi
        "attention_dropout": 0.5,  # dropout on the graph-attention coefficients
        "mlp_dropout": 0.2,  # dropout inside the feed-forward MLPs of Psi
        "edge_scale": 10.0,  # metres; edge lengths are divided by this fixed constant
        "encoder_positions": False,  # absolute-position MLP on Psi's input (frame-dependent)
        "position_scale": 20.0,  # metres; positions are divided by this before their MLPs
        "consensus_steps": 3,  # DGMC refinement steps (0 disables the consensus)
        "consensus_rnd_dim": 32,  # r, width of the random indicator features
        "consensus_dim": 32,  # width of Psi_2's embeddings
        "consensus_layers": 2,  # message-passing layers in Psi_2
        "consensus_seed": 0,  # seed of the fixed eval-mode indicator features
        "head": "dustbin",  # "dustbin" (SuperGlue/LightGlue style) or "sigmoid" (the paper's)
        "sinkhorn_iters": 0,  # dustbin head: 0 = dual softmax, > 0 = log-OT iterations
        "max_nodes": 128,  # rows of the index embedding U; larger graphs are rejected
        "pose": True,  # build the low-level pose network
        "pose_layers": 4,  # cross-attention layers
        "pose_heads": 4,  # cross-attention heads
        "pose_dropout": 0.0,  # dropout inside the cross-attention MLPs
        "pose_positions": True,  # add an MLP embedding of each node's own-frame position
        "detach_pose_input": True,  # L_low trains only the pose network, not the encoder
        "translation_scale": 10.0,  # metres; the pose MLP's translation output is scaled by it
        # The decision settings, read by nope.predict; kept here so that a checkpoint carries
        # them with the weights they were tuned for.
        "match_threshold": 0.65,  # tau on match probability, for match() and the paper's matcher
        "min_matches": 1,  # overlap iff at least this many matches, for match() and "hungarian"
        "matcher": "geometric",  # predict(): "geometric" (nope.geomatch) or "hungarian" (paper)
        "geomatch": {},  # overrides of nope.geomatch.default_conf (tuned at export)
        "verify_matches": True,  # "hungarian": keep only RANSAC inliers when RANSAC succeeds
    }

    def __init__(self, conf: dict[str, Any] | None = None) -> None:
        super().__init__()
        unknown = set(conf or {}) - set(self.default_conf)
        if unknown:
            raise ValueError(f"unknown NOPE conf keys: {sorted(unknown)}")
        self.conf = c = SimpleNamespace(**{**self.default_conf, **(conf or {})})
        if c.head not in ("sigmoid", "dustbin"):
            raise ValueError(f"head must be 'sigmoid' or 'dustbin', got {c.head!r}")
        if c.matcher not in ("geometric", "hungarian"):
            raise ValueError(f"matcher must be 'geometric' or 'hungarian', got {c.matcher!r}")
        # (conf.geomatch is nope.geomatch's to check: nope.predict.update_geomatch, which
        # nope.checkpoint.model_from_checkpoint runs)
        self.encoder = GraphEncoder(
            c.input_dim, c.dim, c.encoder_layers, c.encoder_heads,
            c.attention_dropout, c.mlp_dropout, c.edge_scale, c.mlp_ratio,
        )  # fmt: skip
        self.encoder_positions = (
            PositionEncoder(c.dim, c.position_scale) if c.encoder_positions else None
        )
        self.similarity = Similarity(c.dim)
        psi_2 = ConsensusNet(c.consensus_rnd_dim, c.consensus_dim, c.consensus_layers, c.edge_scale)
        self.consensus = GraphConsensus(
            psi_2, c.consensus_rnd_dim, c.consensus_dim, c.consensus_steps, c.max_nodes,
            c.consensus_seed,
        )  # fmt: skip
        self.dustbin = DustbinAssignment(c.sinkhorn_iters) if c.head == "dustbin" else None
        self.pose = PoseNetwork(c) if c.pose else None
        self.trace_inference = False  # compile() turns it on: high_level as a trace in eval

    def stack(self, data: dict[str, Tensor]) -> dict[str, Tensor]:
        """Pad ego and mate to L = max(N, M, 1) nodes and stack them: [2B x L x ...], ego first.

        The fully masked padding node when N = M = 0 keeps every op well defined.
        """
        n, m = data["ego_mask"].shape[1], data["mate_mask"].shape[1]
        length = max(n, m, 1)
        if length > self.conf.max_nodes:
            raise ValueError(f"graph with {length} nodes exceeds max_nodes={self.conf.max_nodes}")
        out = {}
        for key, node_axes, trailing in (
            ("features", 1, 1), ("positions", 1, 1), ("mask", 1, 0),
            ("adjacency", 2, 0), ("edge_mask", 2, 0),
        ):  # fmt: skip
            sides = []
            for side in ("ego", "mate"):
                x = data[f"{side}_{key}"]
                extra = length - x.shape[1]
                sides.append(F.pad(x, [0, 0] * trailing + [0, extra] * node_axes) if extra else x)
            out[key] = torch.cat(sides)
        # Every real node attends to itself (A_ii = 0), whatever the caller's edge mask says:
        # the additive attention mask relies on it.
        out["edge_mask"] = out["edge_mask"] | torch.diag_embed(out["mask"])
        return out

    def encode(self, g: dict[str, Tensor]) -> Tensor:
        """Node embeddings H [2B x L x d] of the stacked graphs (eqs. 2-4)."""
        extra = None if self.encoder_positions is None else self.encoder_positions(g["positions"])
        return self.encoder(g["features"], g["adjacency"], g["edge_mask"], g["mask"], extra)

    def scores(self, h: Tensor, g: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """S and S + D [B x L x L] of the stacked graphs: similarity, then consensus."""
        h0, h1 = h.chunk(2)  # ego, mate
        initial = self.similarity(h0, h1)
        return initial, self.consensus(initial, g)

    def assign(self, h: Tensor, g: dict[str, Tensor], n: int, m: int) -> dict[str, Tensor]:
        """Similarity, consensus and assignment head; outputs cut to [B x N x M]."""
        mask0, mask1 = g["mask"].chunk(2)
        pair_mask = (mask0.unsqueeze(-1) & mask1.unsqueeze(-2))[:, :n, :m]
        initial, scores = self.scores(h, g)
        scores = scores[:, :n, :m]
        out = {
            "initial_scores": initial[:, :n, :m].masked_fill(~pair_mask, NEG),
            "scores": scores.masked_fill(~pair_mask, NEG),
        }
        if self.dustbin is None:
            out["assignment_logits"] = out["scores"]
            out["match_probs"] = torch.sigmoid(out["scores"]) * pair_mask
        else:
            log_assign = self.dustbin(scores, mask0[:, :n], mask1[:, :m])
            out["assignment_logits"] = log_assign
            out["match_probs"] = log_assign[:, :n, :m].exp() * pair_mask
        return out

    def regress_pose(
        self, h: Tensor, g: dict[str, Tensor], index: Tensor | None = None
    ) -> dict[str, Tensor]:
        """Low-level pose [len(index) x 3], [len(index) x 4] for the pairs `index` (all: None)."""
        if self.pose is None:
            raise RuntimeError("this NOPE was built with pose=False")
        h = h.detach() if self.conf.detach_pose_input else h
        positions, mask = g["positions"], g["mask"]
        if index is not None:
            rows = torch.cat([index, index + h.shape[0] // 2])
            h, positions, mask = h[rows], positions[rows], mask[rows]
        return self.pose(h, positions, mask)

    def forward(self, data: dict[str, Tensor]) -> dict[str, Tensor]:
        n, m = data["ego_mask"].shape[1], data["mate_mask"].shape[1]
        g = self.stack(data)
        h = self.encode(g)
        out = self.assign(h, g, n, m)
        if self.pose is not None:
            out.update(
                self._training_pose(h, g, data) if self.training else self.regress_pose(h, g)
            )
        return out

    def _training_pose(
        self, h: Tensor, g: dict[str, Tensor], data: dict[str, Tensor]
    ) -> dict[str, Tensor]:
        """The pose of the truly overlapping pairs only, zeros elsewhere: [B x 3], [B x 4].

        L_low supervises only those pairs (nope.losses), and the pose network is most of a
        training step's cost, so the others are not run through it (data without an
        "overlap" key runs every pair).
        """
        if "overlap" not in data:
            return self.regress_pose(h, g)
        index = torch.nonzero(data["overlap"].to(h.device)).flatten()
        b = len(data["overlap"])
        pose_t, pose_q = h.new_zeros(b, 3), h.new_zeros(b, 4)
        if len(index):
            p = self.regress_pose(h, g, index)
            pose_t, pose_q = (
                pose_t.index_copy(0, index, p["pose_t"]),
                pose_q.index_copy(0, index, p["pose_q"]),
            )
        return {"pose_t": pose_t, "pose_q": pose_q}

    @torch.inference_mode()
    def high_level(
        self, data: dict[str, Tensor]
    ) -> tuple[dict[str, Tensor], Tensor, dict[str, Tensor]]:
        """Stacked graphs, embeddings H and `assign`'s output, for inference (eval mode).

        After `compile()`, in eval mode the encoder, the consensus and the assignment head
        run as a TorchScript trace (`_traced`); otherwise eagerly, with the same result.
        """
        g = self.stack(data)
        traced = self._traced()
        if traced is None:
            h = self.encode(g)
            return g, h, self.assign(h, g, data["ego_mask"].shape[1], data["mate_mask"].shape[1])
        keys = ("features", "positions", "adjacency", "edge_mask", "mask")
        h, *outputs = traced(*(g[key] for key in keys), data["ego_mask"], data["mate_mask"])
        return g, h, dict(zip(_HighLevel.OUTPUTS, outputs))

    def compile(self) -> NOPE:
        """Opt in to the traced high level for inference; returns the model.

        In eval mode `high_level` (which nope.predict and nope.evaluate use) then runs the
        encoder, the consensus and the assignment head as one TorchScript trace: the same
        operations without Python's overhead between them, bit for bit the same result,
        2.0 ms less per real test pair one at a time (4.4 -> 2.5 ms). The trace is made on
        the first eval-mode call, which with the next one takes about 0.3 s, so a model that
        serves only a pair or two is better left eager; training mode never uses it.

        Named after LightGlue's compile(), it replaces nn.Module.compile (torch.compile),
        which took 45 s to compile this network here (docs/model.md).
        """
        self.trace_inference = True
        return self

    def _traced(self) -> torch.jit.ScriptModule | None:
        """A trace of `_HighLevel(self)` for eval mode, made on first use; None in training
        mode or before `compile()`. The trace shares the parameter tensors, so training
        steps and load_state_dict's in-place copies reach it; whatever gives the model new
        parameter tensors (.to(), .double(), load_state_dict(assign=True)) drops it
        (`_apply`, `load_state_dict`), and the next use traces again. Assigning a new
        Parameter to a submodule by hand does not: set trace_inference to False before
        doing that."""
        if self.training or not self.trace_inference:
            return None
        traced = _TRACES.get(self)
        if traced is None:
            with warnings.catch_warnings(), torch.inference_mode():
                # torch 2.13 calls torch.jit deprecated in favour of torch.compile, which
                # took 45 s to compile this network here (docs/model.md)
                warnings.simplefilter("ignore", DeprecationWarning)
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                try:
                    traced = torch.jit.trace(
                        _HighLevel(self), _HighLevel.example(self), check_trace=False
                    )
                except (AttributeError, RuntimeError) as error:  # a torch without the tracer
                    self.trace_inference = False
                    warnings.warn(f"NOPE runs eagerly: tracing failed ({error})", stacklevel=2)
                    return None
            _TRACES[self] = traced
        return traced

    def _apply(self, fn, *args, **kwargs):
        _TRACES.pop(self, None)  # .to(), .double(), ...: new parameter tensors
        return super()._apply(fn, *args, **kwargs)

    def load_state_dict(self, *args, **kwargs):
        _TRACES.pop(self, None)  # with assign=True the parameters are new tensors
        return super().load_state_dict(*args, **kwargs)
