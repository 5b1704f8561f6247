"""Geometric matching: correspondences that one rigid motion explains, and the pose with them.

Look-alike objects defeat any matcher that reads only appearance and local structure: a
lamp post looks like every other lamp post. What a look-alike cannot do is sit where the
true object would sit under the pose that explains the other matches. Every node carries
a 3D position, so we use that:

1. Candidates: each ego node's `candidates_per_node` best-scored mate nodes with a match
   probability of at least `min_score` (many-to-many, so that the right partner need not
   be the top one).
2. Consensus pose: robust RANSAC over the candidates (nope.geometry.ransac_pose, scores as
   weights, no minimal set using a node twice), with the covariance-weighted noise model.
3. Assignment under that pose: Hungarian on cost = Mahalanobis^2 / chi^2 - score, over the
   node pairs that are inliers of the pose and score at least `min_score`.
4. Overlap: the views overlap when at least `min_inliers` matches survive. Fewer cannot be
   told from a chance alignment of look-alikes (two points always fit a planar motion), so
   the pair is then reported as non-overlapping with no matches, which is what the measured
   trade-off favours (docs/model.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from nope import geometry
from nope.pose import quaternion_to_matrix

default_conf: dict[str, Any] = {
    "candidates_per_node": 3,  # each ego node proposes its best-scored mate nodes
    "min_score": 0.05,  # candidates and final matches need at least this match probability
    "hypothesis_pool": 40,  # minimal sets come from this many best-scored candidates
    "min_inliers": 4,  # overlap needs this many mutually consistent matches
}


@dataclass
class GeometricMatches:
    """The outcome for one pair."""

    matches: np.ndarray  # [K x 2] int64 (ego node, mate node), empty unless overlap
    scores: np.ndarray  # [K] float32 match probabilities of those matches
    pose: np.ndarray  # [7] mate pose in the ego frame (identity unless overlap)
    num_inliers: int  # consistent matches found (before the min_inliers decision)
    overlap: bool


def _nothing(num_inliers: int = 0) -> GeometricMatches:
    return GeometricMatches(
        np.zeros((0, 2), np.int64),
        np.zeros(0, np.float32),
        geometry.IDENTITY_POSE.copy(),
        num_inliers,
        False,
    )


def geometric_matches(
    ego_positions: np.ndarray,
    mate_positions: np.ndarray,
    probs: np.ndarray,
    conf: dict[str, Any] | None = None,
    ransac_conf: dict[str, Any] | None = None,
) -> GeometricMatches:
    """Verified matches, overlap and pose from positions [N x 3], [M x 3] and probs [N x M]."""
    c = {**default_conf, **(conf or {})}
    ego = np.asarray(ego_positions, np.float64).reshape(-1, 3)
    mate = np.asarray(mate_positions, np.float64).reshape(-1, 3)
    probs = np.asarray(probs, np.float64).reshape(len(ego), len(mate))
    if probs.size == 0:
        return _nothing()
    top = np.argsort(-probs, axis=1, kind="stable")[:, : c["candidates_per_node"]]
    rows = np.repeat(np.arange(len(ego)), top.shape[1])
    cols = top.ravel()
    keep = probs[rows, cols] >= c["min_score"]
    rows, cols = rows[keep], cols[keep]
    if len(rows) < c["min_inliers"]:
        return _nothing()
    ransac = {"hypothesis_pool": c["hypothesis_pool"], **(ransac_conf or {})}
    est = geometry.ransac_pose(
        mate[cols], ego[rows], probs[rows, cols], nodes=(rows, cols), **ransac
    )
    if est.num_inliers < c["min_inliers"]:
        return _nothing(est.num_inliers)
    matches = _assign(ego, mate, probs, est.pose, c["min_score"], ransac_conf)
    if len(matches) < c["min_inliers"]:
        return _nothing(len(matches))
    scores = probs[matches[:, 0], matches[:, 1]].astype(np.float32)
    return GeometricMatches(matches, scores, est.pose, len(matches), True)


def _assign(
    ego: np.ndarray,
    mate: np.ndarray,
    probs: np.ndarray,
    pose: np.ndarray,
    min_score: float,
    ransac_conf: dict[str, Any] | None,
) -> np.ndarray:
    """One-to-one matches [K x 2] under `pose`: inliers of it, likeliest and closest first."""
    rc = {**geometry.default_conf, **(ransac_conf or {})}
    r = quaternion_to_matrix(pose[3:7])
    n, m = len(ego), len(mate)
    # Every (ego i, mate j) pair as one "match" of the Mahalanobis test: [N*M] rows.
    src, dst = np.repeat(mate[None], n, 0).reshape(-1, 3), np.repeat(ego, m, 0)
    cov_src = np.repeat(geometry.point_covariance(mate, rc)[None], n, 0).reshape(-1, 3, 3)
    cov_dst = np.repeat(geometry.point_covariance(ego, rc), m, 0)
    d2 = geometry.mahalanobis2(r, pose[:3], src, dst, cov_src, cov_dst).reshape(n, m)
    admissible = (d2 < rc["inlier_chi2"]) & (probs >= min_score)
    if not admissible.any():
        return np.zeros((0, 2), np.int64)
    cost = np.where(admissible, d2 / rc["inlier_chi2"] - probs, 1e6)
    i, j = linear_sum_assignment(cost)
    ok = admissible[i, j]
    return np.stack([i[ok], j[ok]], 1).astype(np.int64)
