"""Training losses: L_high for correspondence identification, L_low for the pose.

Why the paper's L_high is not trainable as written: it averages S^_ij - Y*_ij where
S^ = epsilon(S + D, tau) is an indicator (a step function). Its derivative is zero almost
everywhere and undefined at tau, so no gradient reaches the network; it is also signed, so
false positives (+1) and false negatives (-1) cancel instead of adding up. We train the
quantity the indicator thresholds instead: a binary cross-entropy on the logits S + D, whose
sigmoid is the match probability later compared with tau. Ground-truth matches are rare (at
most min(N, M) positives among N * M pairs, none at all for non-overlapping pairs), so a
plain mean would be minimized by predicting "no match" everywhere; the balanced BCE averages
positives and negatives separately and weighs the two halves equally.

The dustbin head is trained with SuperGlue's negative log-likelihood of the augmented
assignment: log P_ij for true matches and the dustbin entries for unmatched real nodes,
balanced the same way (LightGlue's weighting).

L_low = ||t^ - t||^2 + 2 d^2 (4 - d^2), d = min(||q^ - q||, ||q^ + q||). The min makes the
rotation term invariant to the sign of either quaternion (q and -q are one rotation), and
2 d^2 (4 - d^2) = ||R^ - R||_F^2, the squared chordal distance between rotation matrices. The
pose is supervised only on truly overlapping pairs: without a shared object the relative
pose is not observable from the two graphs, and the model only reports it after deciding
there is an overlap.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def _masked_mean(values: Tensor, mask: Tensor) -> Tensor:
    """Mean of values over mask, 0 (with a gradient path) when the mask is empty."""
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp(min=1.0)


def balanced_bce(logits: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Balanced BCE: 0.5 mean over positive pairs + 0.5 mean over negative pairs.

    logits, target [B x N x M], mask [B x N x M] bool (valid node pairs). Pooled over the
    batch, so a batch of non-overlapping pairs still trains the negatives.
    """
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    positive = mask & (target > 0.5)
    return 0.5 * (_masked_mean(bce, positive) + _masked_mean(bce, mask & ~positive))


def dustbin_nll(log_assignment: Tensor, target: Tensor, mask0: Tensor, mask1: Tensor) -> Tensor:
    """Balanced NLL of the dustbin head's log assignment [B x N+1 x M+1].

    target [B x N x M] ground truth, mask0 [B x N], mask1 [B x M] valid nodes.
    """
    n, m = target.shape[1:]
    pair = mask0.unsqueeze(-1) & mask1.unsqueeze(-2)
    positive = pair & (target > 0.5)
    nll_pos = _masked_mean(-log_assignment[:, :n, :m], positive)
    unmatched0 = mask0 & ~positive.any(-1)
    unmatched1 = mask1 & ~positive.any(-2)
    neg = torch.cat([-log_assignment[:, :n, m], -log_assignment[:, n, :m]], dim=1)
    nll_neg = _masked_mean(neg, torch.cat([unmatched0, unmatched1], dim=1))
    return 0.5 * (nll_pos + nll_neg)


def chordal_loss(q: Tensor, q_gt: Tensor) -> Tensor:
    """2 d^2 (4 - d^2) with d = min(||q - q*||, ||q + q*||): [B x 4] x 2 -> [B], in [0, 8].

    Both inputs are normalized first, so the bound holds whatever the network outputs.
    """
    q, q_gt = F.normalize(q, dim=-1), F.normalize(q_gt, dim=-1)
    d2 = torch.minimum((q - q_gt).pow(2).sum(-1), (q + q_gt).pow(2).sum(-1))
    return 2.0 * d2 * (4.0 - d2)


def position_loss(t: Tensor, t_gt: Tensor) -> Tensor:
    """Squared Euclidean error ||t - t*||^2: [B x 3] x 2 -> [B] (metres^2)."""
    return (t - t_gt).pow(2).sum(-1)


class NOPELoss(nn.Module):
    """L = high_weight * L_high + low_weight * L_low, dict in (pred, data) and dict out.

    pred: the NOPE output (assignment_logits, initial_scores, pose_t, pose_q).
    data: the batch (gt_assignment, ego_mask, mate_mask, relative_pose, overlap).
    Returns scalars: total, high, initial, low, pos, rot. The head is recognised from the
    shape of assignment_logits: [B x N x M] sigmoid, [B x N+1 x M+1] dustbin.
    """

    default_conf: dict[str, Any] = {
        "high_weight": 1.0,  # weight of L_high (matching)
        "initial_weight": 0.5,  # BCE on the pre-consensus S too (DGMC supervises S_0 and S_L)
        "low_weight": 1.0,  # weight of L_low (pose)
        "pos_weight": 1.0,  # weight of the position term inside L_low (metres^2)
        "rot_weight": 1.0,  # weight of the chordal rotation term inside L_low
    }

    def __init__(self, conf: dict[str, Any] | None = None) -> None:
        super().__init__()
        unknown = set(conf or {}) - set(self.default_conf)
        if unknown:
            raise ValueError(f"unknown NOPELoss conf keys: {sorted(unknown)}")
        self.conf = SimpleNamespace(**{**self.default_conf, **(conf or {})})

    def forward(self, pred: dict[str, Tensor], data: dict[str, Tensor]) -> dict[str, Tensor]:
        c = self.conf
        target = data["gt_assignment"]
        mask0, mask1 = data["ego_mask"], data["mate_mask"]
        pair = mask0.unsqueeze(-1) & mask1.unsqueeze(-2)
        logits = pred["assignment_logits"]
        if logits.shape == target.shape:
            high = balanced_bce(logits, target, pair)
        else:
            high = dustbin_nll(logits, target, mask0, mask1)
        initial = balanced_bce(pred["initial_scores"], target, pair)
        out = {"high": high, "initial": initial}
        total = c.high_weight * high + c.initial_weight * initial
        if "pose_t" in pred:
            gt = data["relative_pose"].to(pred["pose_t"].dtype)
            overlap = data["overlap"]
            pos = _masked_mean(position_loss(pred["pose_t"], gt[:, :3]), overlap)
            rot = _masked_mean(chordal_loss(pred["pose_q"], gt[:, 3:7]), overlap)
            low = c.pos_weight * pos + c.rot_weight * rot
            out.update(pos=pos, rot=rot, low=low)
            total = total + c.low_weight * low
        out["total"] = total
        return out
