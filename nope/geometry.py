"""Geometric pose from matched objects: weighted Kabsch inside RANSAC, pose errors, combining.

Convention (nope.pose): a pose [7] = (t, q as w, x, y, z) maps mate-frame points into the ego
frame, p_ego = R p_mate + t, so every fit here maps mate points (src) onto ego points (dst).

Minimal solver. The road world is nearly planar: objects and both sensors sit within a few
metres of one ground plane, so the relative pose is dominated by yaw and a translation. We
hypothesise with a 2-point yaw-only solver (rotation about z plus a 3D translation) rather
than 3-point Kabsch: (a) two points already fix a planar rigid motion, so fewer hypotheses
are needed: every pair among the `hypothesis_pool` (20) best-scored matches is enumerated,
C(20, 2) = 190 hypotheses, with no random sampling at all; (b) three near-coplanar, often
nearly collinear road objects make 3-point Kabsch hypotheses badly conditioned in roll and
pitch, whereas the yaw solver is stable whenever the two points are apart. The 3-point
rigid solver remains available ("rigid3") for non-planar data; it samples (seeded) once its
minimal sets exceed `max_hypotheses`. Results are deterministic given the seed, which also
breaks ties between equal scores when choosing the pool.

Refinement. The best hypothesis' inliers are refit by iteratively reweighted least squares:
weights = match score x a Cauchy factor 1 / (1 + (r / thr)^2), full 6-DoF weighted Kabsch
(with the reflection fix), falling back to the yaw solver when the inliers are (nearly)
collinear, where roll about their line is unobservable. The final fit is 6-DoF so real slopes
are not forced flat.

Inlier threshold. Depth noise grows with range (about 5% of range per observation), so a
fixed threshold is either too tight far away or too loose nearby. Point k's threshold is
inlier_abs + inlier_rel * max(range_ego_k, range_mate_k); the default 0.15 is about 2 sigma
of the difference of two independent 5%-of-range errors (sqrt(2) * 5% = 7%).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from math import comb
from typing import Any

import numpy as np

from nope.pose import matrix_to_quaternion, quaternion_to_matrix

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])

default_conf: dict[str, Any] = {
    "minimal_solver": "yaw2",  # "yaw2": 2-point yaw + translation; "rigid3": 3-point Kabsch
    "hypothesis_pool": 20,  # minimal sets are drawn from this many best-scored matches
    "max_hypotheses": 1000,  # enumerate all minimal sets up to this many, else sample this many
    "inlier_abs": 0.5,  # metres, floor of the per-point inlier threshold
    "inlier_rel": 0.15,  # threshold growth per metre of range (depth noise ~5% of range)
    "refine_iters": 3,  # IRLS iterations on the inliers
    "min_inliers": 3,  # success needs this many inliers (2 points always agree with a 2-pt fit)
    "seed": 0,  # RNG seed used only when minimal sets are sampled
}


@dataclass
class RansacResult:
    """A geometric pose estimate."""

    pose: np.ndarray  # [7] mate pose in the ego frame (identity when it failed)
    inliers: np.ndarray  # [K] bool, over the input matches
    success: bool  # at least min_inliers inliers
    num_inliers: int


def _centre(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Normalized weights [... x K], weighted centroids [... x 3] and centred points."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if weights is None:
        w = np.full(src.shape[:-1], 1.0 / max(src.shape[-2], 1))
    else:
        w = np.clip(np.asarray(weights, np.float64), 0.0, None)
        total = w.sum(-1, keepdims=True)
        w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / w.shape[-1])
    mu_s = (w[..., None] * src).sum(-2)
    mu_d = (w[..., None] * dst).sum(-2)
    return w, mu_s, mu_d, src - mu_s[..., None, :], dst - mu_d[..., None, :]


def _kabsch(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kabsch plus the singular values [... x 3] of the weighted cross-covariance (m^2)."""
    w, mu_s, mu_d, a, b = _centre(src, dst, weights)
    cov = np.swapaxes(b * w[..., None], -1, -2) @ a  # sum_k w_k b_k a_k^T: [... x 3 x 3]
    u, sv, vt = np.linalg.svd(cov)
    # Reflection fix: flip the weakest axis when U V^T is a reflection (det -1).
    u[..., :, 2] *= np.sign(np.linalg.det(u) * np.linalg.det(vt))[..., None]
    r = u @ vt
    return r, mu_d - (r @ mu_s[..., None])[..., 0], sv


def kabsch(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted rigid fit (no scale) dst ~ R src + t, batched.

    src, dst [... x K x 3], weights [... x K] -> R [... x 3 x 3] (det +1), t [... x 3].
    """
    r, t, _ = _kabsch(src, dst, weights)
    return r, t


def kabsch_yaw(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted fit dst ~ Rz(yaw) src + t (rotation about z only, 3D translation), batched.

    Closed form: yaw = atan2(sum w a x b, sum w a . b) on the centred ground-plane (x, y)
    coordinates. Shapes as in `kabsch`.
    """
    w, mu_s, mu_d, a, b = _centre(src, dst, weights)
    cos = (w * (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1])).sum(-1)
    sin = (w * (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])).sum(-1)
    yaw = np.arctan2(sin, cos)
    r = np.zeros(yaw.shape + (3, 3))
    r[..., 0, 0] = r[..., 1, 1] = np.cos(yaw)
    r[..., 0, 1], r[..., 1, 0] = -np.sin(yaw), np.sin(yaw)
    r[..., 2, 2] = 1.0
    return r, mu_d - (r @ mu_s[..., None])[..., 0]


def _residuals(r: np.ndarray, t: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """||R src + t - dst|| for [H] models and [K] points -> [H x K] (or [K] for one model)."""
    # One [3H x 3] @ [3 x K] product instead of H tiny batched matmuls.
    pred = (r.reshape(-1, 3) @ src.T).reshape(r.shape[:-2] + (3, len(src)))
    diff = pred + t[..., None] - dst.T
    return np.sqrt((diff * diff).sum(-2))


def _minimal_sets(k: int, size: int, max_sets: int, seed: int) -> np.ndarray:
    """All size-subsets of range(k) if few enough, else `max_sets` seeded random ones."""
    if comb(k, size) <= max_sets:
        if size == 2:
            return np.stack(np.triu_indices(k, 1), axis=1)
        return np.array(list(itertools.combinations(range(k), size)), np.int64)
    rng = np.random.default_rng(seed)
    return np.argsort(rng.random((max_sets, k)), axis=1)[:, :size]


def _refit(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """6-DoF weighted Kabsch, or yaw-only when the weighted points are (nearly) collinear.

    For a good fit the cross-covariance's singular values are the variances of the points
    along their principal axes; a tiny second one means a line, about which roll is free.
    """
    if (w > 0).sum() >= 3:
        r, t, sv = _kabsch(src, dst, w)
        if sv[1] > 0.0025 * sv[0] and sv[1] > 0.01:  # > 5% and > 0.1 m RMS off the main axis
            return r, t
    return kabsch_yaw(src, dst, w)


def ransac_pose(
    mate_points: np.ndarray,
    ego_points: np.ndarray,
    scores: np.ndarray | None = None,
    **conf: Any,
) -> RansacResult:
    """Robust mate-to-ego rigid pose from matched object positions.

    mate_points, ego_points [K x 3] (row k is one match), scores [K] match probabilities used
    as weights. Keys of `conf` override `default_conf`. Deterministic for a given seed.
    """
    c = {**default_conf, **conf}
    src = np.asarray(mate_points, np.float64).reshape(-1, 3)
    dst = np.asarray(ego_points, np.float64).reshape(-1, 3)
    k = len(src)
    w = np.ones(k) if scores is None else np.clip(np.asarray(scores, np.float64), 1e-6, None)
    size = {"yaw2": 2, "rigid3": 3}[c["minimal_solver"]]
    failed = RansacResult(IDENTITY_POSE.copy(), np.zeros(k, bool), False, 0)
    if k < size:
        return failed
    thr = c["inlier_abs"] + c["inlier_rel"] * np.maximum(
        np.linalg.norm(src, axis=1), np.linalg.norm(dst, axis=1)
    )
    # Hypotheses come from the best-scored matches only (PROSAC's idea, without the
    # schedule): confident matches are the likeliest inliers, and it bounds the cost at
    # C(pool, 2) hypotheses. Every match still votes on every hypothesis.
    rng = np.random.default_rng(c["seed"])
    pool = np.lexsort((rng.permutation(k), -w))[: c["hypothesis_pool"]]  # ties: seeded shuffle
    sets = pool[_minimal_sets(len(pool), size, c["max_hypotheses"], c["seed"])]
    # A rigid motion preserves distances: drop minimal sets whose lengths disagree, or whose
    # points coincide (no direction to fit yaw from), before solving.
    ok = np.ones(len(sets), bool)
    for a, b in itertools.combinations(range(size), 2):
        i, j = sets[:, a], sets[:, b]
        len_s = np.linalg.norm(src[i] - src[j], axis=1)
        len_d = np.linalg.norm(dst[i] - dst[j], axis=1)
        ok &= (np.abs(len_s - len_d) < thr[i] + thr[j]) & (np.minimum(len_s, len_d) > 1e-3)
    if not ok.any():
        return failed
    sets = sets[ok]
    solver = kabsch_yaw if size == 2 else kabsch
    r, t = solver(src[sets], dst[sets], w[sets])  # [H x 3 x 3], [H x 3]
    residual = _residuals(r, t, src, dst)  # [H x K]
    cost = (w * np.minimum((residual / thr) ** 2, 1.0)).sum(-1)  # MSAC: truncated quadratic
    best = int(np.argmin(cost))  # ties go to the first set: deterministic
    r, t, res = r[best], t[best], residual[best]
    inliers = res < thr
    for _ in range(c["refine_iters"]):
        if inliers.sum() < 2:
            break
        r, t = _refit(src, dst, w * inliers / (1.0 + (res / thr) ** 2))
        res = _residuals(r, t, src, dst)
        previous, inliers = inliers, res < thr
        if np.array_equal(previous, inliers):
            break  # the consensus set is stable; further reweighting barely moves the fit
    n_in = int(inliers.sum())
    pose = np.concatenate([t, matrix_to_quaternion(r)])
    return RansacResult(pose, inliers, n_in >= c["min_inliers"], n_in)


def translation_error(pose: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean translation error in metres of poses [... x 7] (or [... x 3])."""
    return np.linalg.norm(np.asarray(pose)[..., :3] - np.asarray(gt)[..., :3], axis=-1)


def _quaternions(q: np.ndarray) -> np.ndarray:
    """The unit quaternion part of poses [... x 7] or quaternions [... x 4]."""
    q = np.asarray(q, np.float64)
    q = q[..., 3:7] if q.shape[-1] == 7 else q
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotation_error_deg(q: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    """Geodesic rotation error 2 acos(|<q, q*>|) in degrees; poses [... x 7] or q [... x 4]."""
    dot = np.abs((_quaternions(q) * _quaternions(q_gt)).sum(-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def chordal_error(q: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    """The paper's rotation loss 2 d^2 (4 - d^2), d = min(||q - q*||, ||q + q*||), in [0, 8].

    It equals ||R - R*||_F^2, the squared chordal distance of the rotation matrices,
    = 8 sin^2(theta / 2) for a geodesic error theta; see nope.losses.chordal_loss.
    """
    q, q_gt = _quaternions(q), _quaternions(q_gt)
    d2 = np.minimum(((q - q_gt) ** 2).sum(-1), ((q + q_gt) ** 2).sum(-1))
    return 2.0 * d2 * (4.0 - d2)


def transform(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a [7] pose to points [K x 3]."""
    pose = np.asarray(pose, np.float64)
    return np.asarray(points, np.float64) @ quaternion_to_matrix(pose[3:7]).T + pose[:3]


def combine(
    geometric: RansacResult | None, learned: np.ndarray, min_inliers: int = 3
) -> tuple[np.ndarray, str]:
    """The pose to report: geometric when RANSAC has >= min_inliers inliers, else learned.

    With three or more mutually consistent matches the rigid fit is accurate to the
    detection noise (decimetres) and verified by at least one point beyond the 2-point
    hypothesis. With fewer, the geometric fit is under-determined (1 match) or unverified
    (2 matches always agree with a 2-point fit), and the regressed pose, which uses the
    whole scene, is the better guess. Returns (pose [7], "geometric" | "learned").
    """
    if geometric is not None and geometric.success and geometric.num_inliers >= min_inliers:
        return np.asarray(geometric.pose, np.float64), "geometric"
    learned = np.asarray(learned, np.float64).copy()
    learned[3:7] /= max(np.linalg.norm(learned[3:7]), 1e-12)
    return learned, "learned"
