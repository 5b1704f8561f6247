"""NOPE's decisions on a batch of pairs: matches, overlap and pose from the network's output.

The network (nope.model) gives match probabilities [B x N x M] and, on request, a learned
pose; the numpy decisions made from them live here. The settings come from the model's conf
(match_threshold, min_matches, matcher, geomatch, verify_matches), where a checkpoint stores
them with the weights they were tuned for:

- matcher "geometric" (the default): nope.geomatch finds the matches one rigid motion
  explains, decides overlap by their number and evidence, and gives the geometric pose with
  them.
- matcher "hungarian" (the paper's): thresholded Hungarian matches (nope.matching, as
  `match`), overlap iff at least min_matches of them, then for overlapping pairs a RANSAC
  pose on those matches; with verify_matches, the matches that RANSAC rejects are dropped.

Either way nope.geometry.combine reports the geometric pose when it is well supported and
the learned one otherwise. Call with the model in eval mode; `model.compile()` beforehand
makes the network part faster (bit for bit the same result).

    model, _ = nope.checkpoint.load_model()
    model.compile()
    for pair in predict(model, collate_graphs(egos, mates, model.conf.max_nodes)):
        pair.matches, pair.overlap, pair.pose, pair.pose_source
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from nope import geomatch, geometry, gravity, matching
from nope.batch import declared_noise, declared_up
from nope.model import NOPE
from nope.sensor_noise import with_noise


@dataclass
class PairMatches:
    """One pair's correspondences and overlap decision."""

    matches: np.ndarray  # [K x 2] int64 (ego node, mate node)
    scores: np.ndarray  # [K] float32 match probabilities of those matches
    overlap: bool

    @property
    def num_matches(self) -> int:
        return len(self.matches)


@dataclass
class PairPrediction(PairMatches):
    """One pair's full prediction: its matches, overlap decision and pose."""

    pose: np.ndarray  # [7] the reported mate pose in the ego frame; NaN when none is given
    pose_source: str  # "geometric", "learned", or "none" (no overlap detected, or no pose)
    pose_learned: np.ndarray  # [7] the pose network's estimate; NaN where it was not run
    pose_geometric: np.ndarray  # [7] the geometric estimate (the identity when it failed)
    geometric_success: bool  # the geometric estimate is a pose (enough consistent matches)
    num_inliers: int  # the matches consistent with the geometric estimate
    # [N x M] the network's match probabilities over the pair's real nodes, for decisions
    # made later with more knowledge (a tracker's prior: nope.tracking.gate_correspondences)
    match_probs: np.ndarray | None = None


def update_geomatch(model: NOPE, overrides: dict[str, Any]) -> dict[str, Any]:
    """Merge `overrides` into model.conf.geomatch (the geometric matcher's settings, e.g.
    {"alternatives": 1}); unknown keys raise. Returns the effective settings, defaults of
    nope.geomatch included ({} only checks the model's and returns them)."""
    merged = {**model.conf.geomatch, **overrides}
    geomatch.check_conf(merged)
    model.conf.geomatch = merged
    return {**geomatch.default_conf, **merged}


@torch.inference_mode()
def match(
    model: NOPE, data: dict[str, Tensor], match_probs: Tensor | None = None
) -> list[PairMatches]:
    """Thresholded Hungarian matches (nope.matching.match_batch) of each pair, from
    `match_probs` [B x N x M] (the model's output; run in eval mode when not given)."""
    if match_probs is None:
        match_probs = model.high_level(data)[2]["match_probs"]
    found = matching.match_batch(
        match_probs.cpu().numpy(),
        data["ego_mask"].cpu().numpy(),
        data["mate_mask"].cpu().numpy(),
        threshold=model.conf.match_threshold,
        min_matches=model.conf.min_matches,
    )
    return [
        PairMatches(pairs, scores, bool(overlap))
        for pairs, scores, overlap in zip(found["matches"], found["scores"], found["overlap"])
    ]


@torch.inference_mode()
def predict(
    model: NOPE,
    data: dict[str, Tensor],
    learned_pose: str = "auto",
    ransac_conf: dict[str, Any] | None = None,
) -> list[PairPrediction]:
    """Every pair's prediction, in batch order; call with the model in eval mode.

    learned_pose: "auto" runs the low-level network only where it is needed (overlap
    detected, no geometric pose), which saves most of its cost; "always" runs it on every
    pair. ransac_conf overrides nope.geometry.default_conf.
    """
    if learned_pose not in ("auto", "always"):
        raise ValueError(f"learned_pose must be 'auto' or 'always', got {learned_pose!r}")
    g, h, out = model.high_level(data)
    if model.conf.matcher == "geometric":
        found = match_geometrically(model, data, out["match_probs"], ransac_conf)
    else:
        matched = match(model, data, out["match_probs"])
        found = list(zip(matched, _ransac_on_matches(data, matched, ransac_conf)))
    run_learned = np.array(
        [learned_pose == "always" or (pair.overlap and not est.success) for pair, est in found],
        bool,
    )
    learned = _learned_poses(model, h, g, run_learned)
    verify = model.conf.matcher == "hungarian" and model.conf.verify_matches
    probs = out["match_probs"].cpu().numpy()
    ego_nodes, mate_nodes = data["ego_mask"].sum(1).tolist(), data["mate_mask"].sum(1).tolist()
    predictions = []
    for k, ((pair, est), pose_learned) in enumerate(zip(found, learned)):
        pose, source = np.full(7, np.nan), "none"
        if pair.overlap and (est.success or np.isfinite(pose_learned).all()):
            pose, source = geometry.combine(est, pose_learned)  # pose=False leaves learned NaN
        if verify and est.success:
            # Geometric verification: matches that disagree with the consistent rigid motion
            # RANSAC found are look-alikes, not the same object (the pose is already made)
            pair = replace(pair, matches=pair.matches[est.inliers], scores=pair.scores[est.inliers])
        predictions.append(
            PairPrediction(
                matches=pair.matches,
                scores=pair.scores,
                overlap=pair.overlap,
                pose=pose,
                pose_source=source,
                pose_learned=pose_learned,
                pose_geometric=np.array(est.pose, np.float64),  # a copy: pose may be est.pose
                geometric_success=bool(est.success),
                num_inliers=int(est.num_inliers),
                match_probs=probs[k, : int(ego_nodes[k]), : int(mate_nodes[k])],
            )
        )
    return predictions


def match_geometrically(
    model: NOPE,
    data: dict[str, Tensor],
    match_probs: Tensor,
    ransac_conf: dict[str, Any] | None = None,
) -> list[tuple[PairMatches, geometry.RansacResult]]:
    """nope.geomatch on every pair of the batch (match_probs [B x N x M]): its matches and
    overlap, and its pose as an estimate that succeeded where overlap was found."""
    probs = match_probs.cpu().numpy()
    ego_mask, mate_mask = data["ego_mask"].cpu().numpy(), data["mate_mask"].cpu().numpy()
    ego_p, mate_p = data["ego_positions"].cpu().numpy(), data["mate_positions"].cpu().numpy()
    out = []
    for k in range(len(probs)):
        rows, cols = np.flatnonzero(ego_mask[k]), np.flatnonzero(mate_mask[k])
        if len(rows) == probs.shape[1] and len(cols) == probs.shape[2]:  # no padding
            pair = ego_p[k], mate_p[k], probs[k]
        else:
            pair = ego_p[k, rows], mate_p[k, cols], probs[k][np.ix_(rows, cols)]
        noise = declared_noise(data, "ego", k), declared_noise(data, "mate", k)
        up = declared_up(data, "ego", k), declared_up(data, "mate", k)
        found = geomatch.geometric_matches(
            *pair, model.conf.geomatch, ransac_conf, noise=noise, up=up
        )
        nodes = np.stack([rows[found.matches[:, 0]], cols[found.matches[:, 1]]], 1)
        every_match = np.ones(len(found.matches), bool)  # the matcher kept its inliers only
        estimate = geometry.RansacResult(found.pose, every_match, found.overlap, found.num_inliers)
        out.append((PairMatches(nodes, found.scores, bool(found.overlap)), estimate))
    return out


def _ransac_on_matches(
    data: dict[str, Tensor], matched: list[PairMatches], ransac_conf: dict[str, Any] | None
) -> list[geometry.RansacResult]:
    """The paper's matcher: a RANSAC pose on each overlapping pair's Hungarian matches."""
    ego_p, mate_p = data["ego_positions"].cpu().numpy(), data["mate_positions"].cpu().numpy()
    estimates = []
    for k, pair in enumerate(matched):
        if pair.overlap:
            src, dst = mate_p[k, pair.matches[:, 1]], ego_p[k, pair.matches[:, 0]]
            ego_level = gravity.levelling(declared_up(data, "ego", k))
            mate_level = gravity.levelling(declared_up(data, "mate", k))
            src, dst = src @ mate_level.T, dst @ ego_level.T  # gravity-aligned frames
            rc = {**geometry.default_conf, **(ransac_conf or {})}
            noise = (  # (the mate's, the ego's), each under its own sensor's noise
                geometry.PointNoise.of(src, with_noise(rc, declared_noise(data, "mate", k))),
                geometry.PointNoise.of(dst, with_noise(rc, declared_noise(data, "ego", k))),
            )
            est = geometry.ransac_poses(src, dst, pair.scores, count=1, noise=noise, **rc)
            est = est[0] if est else _no_pose(len(src))
            if est.success:
                est.pose = gravity.unlevel_pose(est.pose, ego_level, mate_level)
        else:
            est = _no_pose(0)
        estimates.append(est)
    return estimates


def _no_pose(matches: int) -> geometry.RansacResult:
    return geometry.RansacResult(geometry.IDENTITY_POSE.copy(), np.zeros(matches, bool), False, 0)


def _learned_poses(model: NOPE, h: Tensor, g: dict[str, Tensor], run: np.ndarray) -> np.ndarray:
    """The pose network's poses [B x 7] (float64) for the pairs where `run` [B] is True, NaN
    elsewhere and everywhere for a model built without the pose network."""
    learned = np.full((len(run), 7), np.nan)
    if run.any() and model.pose is not None:
        index = torch.from_numpy(np.flatnonzero(run)).to(h.device)
        p = model.regress_pose(h, g, index)
        learned[run] = torch.cat([p["pose_t"], p["pose_q"]], -1).double().cpu().numpy()
    return learned
