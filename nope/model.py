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

The consensus (nope.consensus, after DGMC, Fey et al., ICLR 2020): for `consensus_steps`
steps, random node colours J are transported to the mate graph by softmax(S), a small
message-passing network Psi_2 on colours and edge lengths only compares the neighbourhoods
on both sides, and an MLP turns their disagreement into the correction D, S <- S + D. In
eval mode J is a fixed buffer, so inference is deterministic and a pair gives the same result
whatever batch it is padded into. nope.consensus explains why this, not the paper's
equation as written.

Assignment heads (conf "head"): "sigmoid" (the paper's NOPE head) scores every pair
independently with sigmoid(S + D), trained with balanced BCE; "dustbin" (SuperGlue/LightGlue
style; the default and the shipped model's) appends a learnable dustbin score and normalizes
with a dual softmax, or with log-space Sinkhorn when `sinkhorn_iters` > 0, trained with the
matching NLL (nope.assignment).

Low level (III-C, nope.pose_network). Index embeddings U[i] (eq. 8), bidirectional
position-aware cross-attention (eqs. 9-10), attention-gate pooling (eqs. 11-13) and an MLP
from both pooled embeddings to a translation [3] and a unit quaternion [4] (w, x, y, z). No
sign is imposed on the quaternion; the loss is sign invariant.

Two levels, two losses. By default L_low does not reach the encoder (`detach_pose_input`):
the paper gives the levels separate losses, and the position term (metres^2, ~100 at the
start) otherwise dominates the shared encoder's gradient; in our overfit runs it slowed the
matching several-fold. The pose network still reads the encoder's embeddings.

Padding. Inside `forward` both graphs are padded to one length L = max(N, M, 1) so ego and mate
run through shared modules as one [2B x L] batch. Every softmax is masked, and a fully masked
row gives zeros rather than NaN, so empty graphs are safe and padding never changes a result.

The parts live in modules of their own: nope.layers (the masked softmax helpers, the graph
encoder Psi and the position MLP), nope.consensus (the similarity S and the consensus D),
nope.assignment (the dustbin head) and nope.pose_network (the low level). This module is the
network as a whole, and the network alone: NOPE builds the parts from one conf and runs
them. The decisions made from its output (matches, overlap, the reported pose) are
nope.predict's, checkpoints are nope.checkpoint's, and `NOPE.compile()` opts in to running
the high level as a TorchScript trace for inference.
"""

from __future__ import annotations

import warnings
import weakref
from types import SimpleNamespace
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nope.assignment import DustbinAssignment
from nope.consensus import ConsensusNet, GraphConsensus, Similarity
from nope.layers import NEG, GraphEncoder, PositionEncoder
from nope.pose_network import PoseNetwork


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
