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

Noise model and inliers. Monocular depth is wrong mostly along the viewing ray, by a share
of the range (the world's sensor: 5 %), and only slightly across it (0.3 deg of bearing). An
isotropic threshold must then be loose enough for the ray direction, metres at 40 m, and lets
look-alikes through sideways. Every point therefore carries a covariance C = (s_d r)^2 u u^T
+ (s_b r)^2 (I - u u^T) + s_0^2 I (u its viewing direction, r its range), a match's residual
R p_mate + t - p_ego has covariance C_ego + R C_mate R^T, and a match is an inlier when its
squared Mahalanobis distance is below `inlier_chi2` (99 % of chi^2 with 3 degrees of freedom).
Hypotheses are scored by MSAC on that distance, weighted by the match scores.

Refinement. The best hypothesis' inliers are refit, and the inliers re-chosen, up to
`refine_iters` times. With yaw2, the maximum-likelihood yaw and ground-plane translation
under the covariances above, by Gauss-Newton; weighting each match by its covariance is what
makes it accurate, since two views of one object disagree mostly along the two viewing rays.
On the true correspondences of the default world's test split (pairs with at least 3) it
gives a median 0.70 m / 0.62 deg, against 1.67 m / 2.15 deg for the isotropic threshold and
6-DoF fit used before (bench/ceiling.py). With rigid3 (for worlds with slopes), iteratively
reweighted 6-DoF weighted Kabsch (weights: match score x a Cauchy factor on the Mahalanobis
distance), falling back to the yaw solver when the inliers are (nearly) collinear, where
roll about their line is unobservable.

Code. This module holds the settings, the public functions and what runs once per call;
the loops over hypotheses and matches are compiled (nope.geometry_kernels, numba).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from nope import geometry_kernels as kernels
from nope.pose import matrix_to_quaternion

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])

default_conf: dict[str, Any] = {
    "minimal_solver": "yaw2",  # "yaw2": 2-point yaw + translation; "rigid3": 3-point Kabsch
    "hypothesis_pool": 20,  # minimal sets are drawn from this many best-scored matches
    "max_hypotheses": 1000,  # enumerate all minimal sets up to this many, else sample this many
    "depth_rel_sigma": 0.05,  # assumed range error of a position, as a share of its range
    "bearing_sigma_deg": 0.3,  # assumed angular error across the viewing ray
    "noise_floor_m": 0.2,  # added on every axis: object extent, centre jitter, quantization
    "inlier_chi2": 11.34,  # squared Mahalanobis bound of an inlier (chi^2, 3 dof, 99 %)
    "refine_iters": 3,  # refit-and-reselect rounds on the inliers
    "min_inliers": 3,  # success needs this many inliers (2 points always agree with a 2-pt fit)
    "seed": 0,  # int RNG seed of the tie-breaking shuffle and of sampled minimal sets
}


@dataclass
class RansacResult:
    """A geometric pose estimate."""

    pose: np.ndarray  # [7] mate pose in the ego frame (identity when it failed)
    inliers: np.ndarray  # [K] bool, over the input matches
    success: bool  # at least min_inliers inliers
    num_inliers: int
    rotation: np.ndarray | None = None  # [3 x 3] the pose's rotation, as the fit made it


def _points(x: np.ndarray) -> np.ndarray:
    """Points [K x 3] as the kernels take them (contiguous float64)."""
    return np.ascontiguousarray(np.reshape(x, (-1, 3)), np.float64)


def _models(r: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One model or a stack of them as [H x 3 x 3], [H x 3] for the kernels."""
    return np.ascontiguousarray(np.reshape(r, (-1, 3, 3)), np.float64), _points(t)


def _batched(fit, src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None):
    """A kernel's fit of one point set [K x 3], over the leading axes of [... x K x 3]."""
    lead, k = np.shape(src)[:-2], np.shape(src)[-2]
    w = np.ones(k) if weights is None else np.asarray(weights, np.float64)
    w = np.ascontiguousarray(np.broadcast_to(w, lead + (k,)).reshape(-1, k))
    src, dst = _points(src).reshape(-1, k, 3), _points(dst).reshape(-1, k, 3)
    every = np.arange(k)
    fits = [fit(*arrays, every)[:2] for arrays in zip(src, dst, w)]
    r = np.array([r for r, _ in fits]).reshape(lead + (3, 3))
    return r, np.array([t for _, t in fits]).reshape(lead + (3,))


def kabsch(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted rigid fit (no scale) dst ~ R src + t, batched.

    src, dst [... x K x 3], weights [... x K] -> R [... x 3 x 3] (det +1), t [... x 3].
    """
    return _batched(kernels.fit_rigid, src, dst, weights)


def kabsch_yaw(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted fit dst ~ Rz(yaw) src + t (rotation about z only, 3D translation), batched.

    Closed form: yaw = atan2(sum w a x b, sum w a . b) on the centred ground-plane (x, y)
    coordinates. Shapes as in `kabsch`.
    """
    return _batched(kernels.fit_yaw, src, dst, weights)


@dataclass
class PointNoise:
    """The noise model of K estimated positions: covariance alpha I + beta u u^T each.

    u is the viewing ray, alpha the variance across it plus the floor, alpha + beta the
    variance along it. Kept in this form, not as 3 x 3 matrices, because the Mahalanobis
    distance of a match then reduces to a few dot products (`mahalanobis2`).
    """

    alpha: np.ndarray  # [K] m^2
    beta: np.ndarray  # [K] m^2
    ray: np.ndarray  # [K x 3] unit

    @classmethod
    def of(cls, points: np.ndarray, conf: dict[str, Any] | None = None) -> PointNoise:
        c = {**default_conf, **(conf or {})}
        bearing = math.radians(c["bearing_sigma_deg"])
        return cls(*kernels.point_noise(
            _points(points), bearing, float(c["depth_rel_sigma"]), float(c["noise_floor_m"])
        ))  # fmt: skip

    def take(self, index: np.ndarray) -> PointNoise:
        """The noise of the points `index` selects: what `of` gives for those points."""
        return PointNoise(self.alpha[index], self.beta[index], self.ray[index])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(alpha, beta, ray) as the kernels take them (contiguous float64)."""
        return tuple(np.ascontiguousarray(x, np.float64) for x in (self.alpha, self.beta, self.ray))

    def covariance(self) -> np.ndarray:
        """[K x 3 x 3] matrices."""
        outer = self.ray[:, :, None] * self.ray[:, None, :]
        return self.alpha[:, None, None] * np.eye(3) + self.beta[:, None, None] * outer


def point_covariance(points: np.ndarray, conf: dict[str, Any] | None = None) -> np.ndarray:
    """Covariance [K x 3 x 3] of estimated positions [K x 3] under the noise model above."""
    return PointNoise.of(points, conf).covariance()


def mahalanobis2(
    r: np.ndarray,
    t: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    noise_src: PointNoise,
    noise_dst: PointNoise,
) -> np.ndarray:
    """Squared Mahalanobis residuals of [H] models on [K] matches -> [H x K] ([K] for one).

    The residual d = R s + t - e of a match has covariance S = A I + b_e p p^T + b_s v v^T,
    with A = alpha_s + alpha_e, p the ego ray and v = R u_s the rotated mate ray, so only
    the dot products |d|^2, p.d, v.d and p.v are needed (Woodbury on the rank-2 update:
    nope.geometry_kernels.woodbury).
    """
    (alpha_s, beta_s, ray_s), (alpha_d, beta_d, ray_d) = noise_src.arrays(), noise_dst.arrays()
    d2 = kernels.mahalanobis_models(
        *_models(r, t), _points(src), _points(dst), ray_s, ray_d, alpha_s + alpha_d, beta_d, beta_s
    )
    return d2[0] if np.ndim(r) == 2 else d2


def pairwise_mahalanobis2(
    r: np.ndarray,
    t: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    noise_src: PointNoise,
    noise_dst: PointNoise,
) -> np.ndarray:
    """`mahalanobis2` of one model for every (dst i, src j) pair: [N x M]; of H models
    (r [H x 3 x 3], t [H x 3]) [H x N x M]."""
    (alpha_s, beta_s, ray_s), (alpha_d, beta_d, ray_d) = noise_src.arrays(), noise_dst.arrays()
    d2 = kernels.mahalanobis_pairwise(
        *_models(r, t), _points(src), _points(dst), ray_s, ray_d, alpha_s, alpha_d, beta_s, beta_d
    )
    return d2[0] if np.ndim(r) == 2 else d2


# Both depend only on their arguments, and RANSAC asks for the same few on every pair:
# cached (read-only), they cost a lookup instead of tens of microseconds.
@functools.lru_cache(maxsize=1024)
def _minimal_sets(k: int, size: int, max_sets: int, seed: int) -> np.ndarray:
    """All size-subsets of range(k) if few enough, else `max_sets` seeded random ones."""
    if math.comb(k, size) <= max_sets:
        if size == 2:
            sets = np.stack(np.triu_indices(k, 1), axis=1)
        else:
            sets = np.array(list(itertools.combinations(range(k), size)), np.int64)
    else:
        rng = np.random.default_rng(seed)
        sets = np.argsort(rng.random((max_sets, k)), axis=1)[:, :size]
    sets.flags.writeable = False
    return sets


@functools.lru_cache(maxsize=1024)
def _seeded_permutation(k: int, seed: int) -> np.ndarray:
    """np.random.default_rng(seed).permutation(k), read-only."""
    order = np.random.default_rng(seed).permutation(k)
    order.flags.writeable = False
    return order


def ransac_pose(
    mate_points: np.ndarray,
    ego_points: np.ndarray,
    scores: np.ndarray | None = None,
    nodes: tuple[np.ndarray, np.ndarray] | None = None,
    **conf: Any,
) -> RansacResult:
    """Robust mate-to-ego rigid pose from matched object positions.

    mate_points, ego_points [K x 3] (row k is one match), scores [K] match probabilities used
    as weights. nodes: (ego node [K], mate node [K]) of each match, when the matches are
    candidates rather than one-to-one, so that no minimal set uses a node twice. Keys of
    `conf` override `default_conf`. Deterministic for a given seed.
    """
    found = ransac_poses(mate_points, ego_points, scores, nodes, count=1, **conf)
    if found:
        return found[0]
    k = len(np.reshape(mate_points, (-1, 3)))
    return RansacResult(IDENTITY_POSE.copy(), np.zeros(k, bool), False, 0)


def ransac_poses(
    mate_points: np.ndarray,
    ego_points: np.ndarray,
    scores: np.ndarray | None = None,
    nodes: tuple[np.ndarray, np.ndarray] | None = None,
    count: int = 1,
    noise: tuple[PointNoise, PointNoise] | None = None,
    **conf: Any,
) -> list[RansacResult]:
    """The `count` best distinct refined poses, best MSAC score first (maybe fewer, or none
    when no minimal set survives). Arguments as in `ransac_pose`; `noise`, the (mate's,
    ego's) PointNoise of the points under `conf`, when the caller has them already.

    Look-alike objects can line up under a wrong pose as well as the true objects do under
    the true one, so a caller with other evidence (nope.geomatch) may want the runners-up.
    Distinct: each refined pose differs from every earlier one by 0.5 m or 1 degree, and
    comes from a minimal set that no earlier pose explains (at most count + 2 refinements).
    """
    c = {**default_conf, **conf}
    src, dst = _points(mate_points), _points(ego_points)
    k = len(src)
    w = np.ones(k) if scores is None else np.clip(np.asarray(scores, np.float64), 1e-6, None)
    size = {"yaw2": 2, "rigid3": 3}[c["minimal_solver"]]
    if k < size:
        return []
    noise_src, noise_dst = noise or (PointNoise.of(src, c), PointNoise.of(dst, c))
    # Hypotheses come from the best-scored matches only (PROSAC's idea, without the
    # schedule): confident matches are the likeliest inliers, and it bounds the cost at
    # C(pool, 2) hypotheses. Every match still votes on every hypothesis.
    shuffle = _seeded_permutation(k, c["seed"])  # breaks ties between equal scores
    pool = np.lexsort((shuffle, -w))[: c["hypothesis_pool"]]
    # A rigid motion preserves distances: drop minimal sets whose lengths disagree beyond the
    # noise, whose points coincide (no direction to fit yaw from), or that use one node twice.
    node_dst, node_src = (np.arange(k), np.arange(k)) if nodes is None else nodes
    noise_arrays = noise_src.arrays(), noise_dst.arrays()
    sets = kernels.consistent_sets(
        pool, _minimal_sets(len(pool), size, c["max_hypotheses"], c["seed"]), src, dst,
        *noise_arrays, math.sqrt(c["inlier_chi2"]),
        np.ascontiguousarray(node_dst, np.int64), np.ascontiguousarray(node_src, np.int64),
    )  # fmt: skip
    if not len(sets):
        return []
    rotations, translations, inliers = kernels.ransac(
        src, dst, w, sets, *noise_arrays, float(c["inlier_chi2"]), int(c["refine_iters"]),
        int(count), size == 2,
    )  # fmt: skip
    found = []
    for r, t, model_inliers in zip(rotations, translations, inliers):
        n_in = int(np.count_nonzero(model_inliers))
        pose = np.concatenate([t, matrix_to_quaternion(r)])
        found.append(RansacResult(pose, model_inliers, n_in >= c["min_inliers"], n_in, r))
    return found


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
