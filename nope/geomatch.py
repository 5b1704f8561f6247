"""Geometric matching: correspondences that one rigid motion explains, and the pose with them.

Look-alike objects defeat any matcher that reads only appearance and local structure: a
lamp post looks like every other lamp post. What a look-alike cannot do is sit where the
true object would sit under the pose that explains the other matches. Every node carries
a 3D position, so we use that:

1. Candidates: each ego node's `candidates_per_node` best-scored mate nodes with a match
   probability of at least `min_score` (many-to-many, so that the right partner need not
   be the top one).
2. Consensus pose: robust RANSAC over the candidates (nope.geometry.ransac_poses, scores as
   weights, no minimal set using a node twice), with the covariance-weighted noise model.
   With `alternatives` > 1 its best distinct poses compete: each goes through step 3, and
   the one with the most matches minus `unmatched_penalty` per object it predicts both
   cameras see that nobody matched is kept (periodic look-alikes can outvote the true
   objects under a wrong pose, but leave that pose's other objects unmatched).
3. Assignment under that pose: Hungarian on cost = Mahalanobis^2 / chi^2 - score, over the
   node pairs that are inliers of the pose and score at least `min_score`.
4. Overlap, from two pieces of evidence:
   - at least `min_inliers` matches: fewer cannot be told from a chance alignment of
     look-alikes (two points always fit a planar motion);
   - negative evidence: under the pose, each camera should see some of the other's objects
     (those inside its field of view and range). A chance alignment of a few look-alikes
     leaves most of them unmatched; a true pose with few matches usually predicts few
     co-visible objects. So the matches must be at least `min_covisible_share` of the
     smaller of the two expected counts. On the test split this tells true from chance
     alignments with an AUC of 0.75 at 3 matches and 0.84 at 4 (bench/ceiling.py).
   - or, with a `verifier` (fitted at export by `fit_verifier`), both pieces and the
     matches' mean and lowest probability and mean residual go through a logistic model
     of P(the pose is right), and the pair overlaps when that is at least
     `accept_probability`. Accepting a pair adds its n matches, right or wrong together;
     that raises F1 exactly when the share of them that is right exceeds F1 / 2, so the
     cut is F1 / 2 of the held-out towns, about 0.45. On 8,000 pairs of 30 towns
     generated apart (seed 7) it raised F1 from 0.874 to 0.889 and NDA from 0.950 to
     0.968 over the share rule, for the shipped weights (docs/model.md).
   Without overlap the pair gets no matches and no pose.

Each side's positions are modelled with that side's declared sensor noise (`noise`,
nope.sensor_noise), and with declared up vectors (`up`, nope.gravity) the search runs in
gravity-levelled frames; `graph_matches` takes both from the graphs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment, minimize

from nope import geometry, gravity
from nope import geometry_kernels as kernels
from nope.graph import ObservationGraph
from nope.sensor_noise import SensorNoise, with_noise

default_conf: dict[str, Any] = {
    "candidates_per_node": 3,  # each ego node proposes its best-scored mate nodes
    "min_score": 0.05,  # candidates and final matches need at least this match probability
    "hypothesis_pool": 40,  # minimal sets come from this many best-scored candidates
    "alternatives": 1,  # the RANSAC's best distinct poses that compete on the evidence below
    "unmatched_penalty": 0.2,  # pose score: matches - this x (expected co-visible - matches)
    "min_inliers": 3,  # overlap needs this many mutually consistent matches
    "min_covisible_share": 0.4,  # ... that are this share of the objects expected co-visible
    "verifier": None,  # or logistic weights of VERIFIER_FEATURES (bias first); replaces the share
    "accept_probability": 0.45,  # with a verifier: overlap iff P(pose right) is at least this
    "view_half_angle_deg": 45.0,  # the cameras' horizontal half field of view (world: 90 deg)
    "view_range_m": 80.0,  # and their detection range
}


@dataclass
class GeometricMatches:
    """The outcome for one pair."""

    matches: np.ndarray  # [K x 2] int64 (ego node, mate node); empty without overlap
    scores: np.ndarray  # [K] float32 match probabilities of those matches
    pose: np.ndarray  # [7] mate pose in the ego frame (identity when none was found)
    num_inliers: int  # consistent matches found under the consensus pose
    covisible_share: float  # num_inliers / objects expected co-visible under that pose
    overlap: bool
    expected: int = 0  # objects expected co-visible under that pose (the smaller count)
    residual: float = 0.0  # the matches' mean squared Mahalanobis distance / inlier_chi2
    depth_noise: float = 0.05  # the two sides' assumed depth error (share of range), mean


# The verifier's inputs, after a bias. Append only: a verifier of 1 + k weights reads the
# first k (checkpoints fitted before a feature was added keep working).
VERIFIER_FEATURES = (
    "log_matches",
    "log_expected_covisible",
    "mean_match_probability",
    "mean_residual",  # how tightly the pose fits its matches (chance alignments fit loosely)
    "min_match_probability",  # the weakest match: one look-alike can carry a chance pose
    # the sensors' assumed depth error: wider gates let more chance alignments through
    "log_depth_noise",
)
MIN_VERIFIER_FEATURES = 3


def check_conf(conf: dict[str, Any]) -> None:
    """Raise ValueError for unknown keys or a malformed verifier."""
    unknown = set(conf) - set(default_conf)
    if unknown:
        raise ValueError(f"unknown geomatch conf keys: {sorted(unknown)}")
    weights = conf.get("verifier")
    if weights is not None:
        weights = np.asarray(weights, np.float64)
        lengths = range(MIN_VERIFIER_FEATURES + 1, len(VERIFIER_FEATURES) + 2)
        if weights.ndim != 1 or len(weights) not in lengths or not np.isfinite(weights).all():
            raise ValueError(
                f"verifier must be {lengths[0]} to {lengths[-1]} finite weights (a bias, then "
                f"one per feature of VERIFIER_FEATURES, in order)"
            )
    if not 0.0 < conf.get("accept_probability", 0.5) < 1.0:
        raise ValueError("accept_probability must be in (0, 1)")


def verifier_features(found: GeometricMatches) -> np.ndarray:
    """[1, then VERIFIER_FEATURES] of an undecided outcome: log n, log max(expected, 1),
    the mean match probability, the mean residual, the lowest match probability and the
    log of the assumed depth error."""
    n = max(found.num_inliers, 1)
    scores = found.scores
    mean, low = (float(scores.mean()), float(scores.min())) if len(scores) else (0.0, 0.0)
    counts = math.log(n), math.log(max(found.expected, 1))
    return np.array([1.0, *counts, mean, found.residual, low, math.log(found.depth_noise)])


def verified_probability(found: GeometricMatches, weights: Sequence[float]) -> float:
    """The verifier's P(the pose is right) for an undecided outcome."""
    features = verifier_features(found).tolist()  # Python floats: a few numbers
    z = math.fsum(float(w) * f for w, f in zip(weights, features))
    return 1.0 / (1.0 + math.exp(-min(max(z, -50.0), 50.0)))


def geometric_matches(
    ego_positions: np.ndarray,
    mate_positions: np.ndarray,
    probs: np.ndarray,
    conf: dict[str, Any] | None = None,
    ransac_conf: dict[str, Any] | None = None,
    *,
    decided: bool = True,
    noise: tuple[SensorNoise | None, SensorNoise | None] = (None, None),
    up: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
) -> GeometricMatches:
    """Verified matches, overlap and pose from positions [N x 3], [M x 3] and probs [N x M].

    decided=False stops before the overlap rule (step 4): the matches and the evidence for
    it, with overlap False, so that a sweep can try many rules on one search (`decide`).
    noise: the (ego's, mate's) declared sensor noise, each in place of ransac_conf's.
    up: their declared up vectors (nope.gravity): the search runs in frames levelled by
    them, and the pose is returned between the original frames."""
    if up[0] is None and up[1] is None:
        found = _find(ego_positions, mate_positions, probs, conf, ransac_conf, noise)
    else:
        levels = gravity.levelling(up[0]), gravity.levelling(up[1])
        ego_level = np.reshape(ego_positions, (-1, 3)) @ levels[0].T
        mate_level = np.reshape(mate_positions, (-1, 3)) @ levels[1].T
        found = _find(ego_level, mate_level, probs, conf, ransac_conf, noise)
        if found.num_inliers:
            found = replace(found, pose=gravity.unlevel_pose(found.pose, *levels))
    return decide(found, conf) if decided else found


def graph_matches(
    ego: ObservationGraph,
    mate: ObservationGraph,
    probs: np.ndarray,
    conf: dict[str, Any] | None = None,
    *,
    decided: bool = True,
) -> GeometricMatches:
    """`geometric_matches` of two graphs, with what each declares of its sensor (noise, up)."""
    return geometric_matches(
        ego.positions, mate.positions, probs, conf, decided=decided,
        noise=(ego.noise, mate.noise), up=(ego.up, mate.up),
    )  # fmt: skip


def decide(found: GeometricMatches, conf: dict[str, Any] | None = None) -> GeometricMatches:
    """Apply the overlap rule (step 4) to an undecided outcome."""
    c = {**default_conf, **(conf or {})}
    overlap = found.num_inliers >= max(c["min_inliers"], 2)
    if overlap and c["verifier"] is None:
        overlap = found.covisible_share >= c["min_covisible_share"]
    elif overlap:
        overlap = verified_probability(found, c["verifier"]) >= c["accept_probability"]
    if overlap:
        return replace(found, overlap=True)
    empty = np.zeros((0, 2), np.int64)
    return replace(found, matches=empty, scores=np.zeros(0, np.float32), overlap=False)


def _find(ego_positions, mate_positions, probs, conf, ransac_conf, noise) -> GeometricMatches:
    """Steps 1 to 3, with the evidence for step 4 but no decision yet (overlap False)."""
    c = {**default_conf, **(conf or {})}
    ego = np.ascontiguousarray(np.reshape(ego_positions, (-1, 3)), np.float64)
    mate = np.ascontiguousarray(np.reshape(mate_positions, (-1, 3)), np.float64)
    probs = np.ascontiguousarray(np.reshape(probs, (len(ego), len(mate))), np.float64)
    nothing = GeometricMatches(
        np.zeros((0, 2), np.int64), np.zeros(0, np.float32), geometry.IDENTITY_POSE.copy(),
        0, 0.0, False,
    )  # fmt: skip
    if probs.size == 0:
        return nothing
    rows, cols = kernels.candidates(probs, int(c["candidates_per_node"]), float(c["min_score"]))
    rc = {**geometry.default_conf, **(ransac_conf or {})}
    sides = with_noise(rc, noise[0]), with_noise(rc, noise[1])
    depth_noise = 0.5 * (float(sides[0]["depth_rel_sigma"]) + float(sides[1]["depth_rel_sigma"]))
    noise = (  # every pose's, each side under its own sensor's noise
        geometry.PointNoise.of(ego, sides[0]),
        geometry.PointNoise.of(mate, sides[1]),
    )
    ransac = {"hypothesis_pool": c["hypothesis_pool"], "min_inliers": 2, **(ransac_conf or {})}
    estimates = geometry.ransac_poses(
        mate[cols], ego[rows], probs[rows, cols], nodes=(rows, cols), count=c["alternatives"],
        noise=(noise[1].take(cols), noise[0].take(rows)), **ransac,
    )  # fmt: skip
    estimates = [est for est in estimates if est.num_inliers >= 2]
    if not estimates:
        return nothing
    # Every alternative at once: distances, co-visible objects and assignment costs
    poses = np.stack([est.pose for est in estimates])  # [A x 7]
    rotations = np.stack([est.rotation for est in estimates])
    translations = np.ascontiguousarray(poses[:, :3])
    admissible, scaled, costs = kernels.assignment_costs(  # each [A x N x M]
        rotations, translations, ego, mate, probs, noise[0].arrays(), noise[1].arrays(),
        float(rc["inlier_chi2"]), float(c["min_score"]),
    )  # fmt: skip
    expected = kernels.covisible(
        rotations, translations, ego, mate,
        math.radians(c["view_half_angle_deg"]), float(c["view_range_m"]),
    ).tolist()  # fmt: skip
    best, best_score = nothing, -np.inf
    for a, pose in enumerate(poses):
        matches = _assign(costs[a], admissible[a])
        # Among the alternatives, matched objects count for a pose and objects it says both
        # cameras see but nobody matched count against it (ties: the better MSAC score).
        score = len(matches) - c["unmatched_penalty"] * max(expected[a] - len(matches), 0)
        if score > best_score:
            i, j = matches[:, 0], matches[:, 1]
            scores = probs[i, j].astype(np.float32)
            share = len(matches) / max(expected[a], 1)
            residual = float(scaled[a, i, j].mean()) if len(matches) else 0.0
            best = GeometricMatches(
                matches, scores, pose, len(matches), share, False, expected[a], residual,
                depth_noise,
            )  # fmt: skip
            best_score = score
    return best


def _assign(costs: np.ndarray, admissible: np.ndarray) -> np.ndarray:
    """One-to-one matches [K x 2] (ego node, mate node) among the admissible pairs [N x M]
    of minimal total cost (Hungarian)."""
    if not admissible.any():
        return np.zeros((0, 2), np.int64)
    i, j = linear_sum_assignment(costs)
    keep = admissible[i, j]
    return np.stack([i[keep], j[keep]], 1).astype(np.int64)


def fit_verifier(
    found: Sequence[GeometricMatches],
    true_matches: Sequence[np.ndarray],
    min_inliers: int,
    l2: float = 0.5,
) -> list[float]:
    """Logistic weights of P(the pose is right) from undecided outcomes and the true matches
    [K x 2] of their pairs: one example per outcome with at least `min_inliers` matches,
    right when at least half of its matches are true, weighted by its number of matches
    (what it adds to F1 either way). Fitted on standardized features with an L2 penalty of
    `l2`, returned for the raw features (bias first, as VERIFIER_FEATURES)."""
    rows, right, weight = [], [], []
    for f, truth in zip(found, true_matches):
        if f.num_inliers < max(min_inliers, 2):
            continue
        true = {tuple(pair) for pair in np.asarray(truth).reshape(-1, 2).tolist()}
        hits = sum(tuple(pair) in true for pair in f.matches.tolist())
        rows.append(verifier_features(f)[1:])
        right.append(2 * hits >= f.num_inliers)
        weight.append(f.num_inliers)
    if len(set(right)) < 2:
        raise ValueError("fit_verifier needs both right and wrong poses among the outcomes")
    x, y, w = np.array(rows), np.array(right, np.float64), np.array(weight, np.float64)
    mean, scale = x.mean(0), np.maximum(x.std(0), 1e-9)
    z = np.c_[np.ones(len(x)), (x - mean) / scale]

    def loss(b: np.ndarray) -> tuple[float, np.ndarray]:
        logits = z @ b
        value = (w * (np.logaddexp(0.0, logits) - y * logits)).sum() + l2 * (b[1:] ** 2).sum()
        grad = z.T @ (w * (1.0 / (1.0 + np.exp(-logits)) - y))
        grad[1:] += 2.0 * l2 * b[1:]
        return float(value), grad

    b = minimize(loss, np.zeros(z.shape[1]), jac=True, method="BFGS").x
    slopes = b[1:] / scale
    return [float(b[0] - slopes @ mean), *map(float, slopes)]
