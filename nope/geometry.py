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
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from nope.pose import matrix_to_quaternion, row_norms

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
        points = np.asarray(points, np.float64).reshape(-1, 3)
        r = np.maximum(row_norms(points), 1e-6)
        var_across = (np.radians(c["bearing_sigma_deg"]) * r) ** 2
        var_along = (c["depth_rel_sigma"] * r) ** 2
        return cls(
            var_across + c["noise_floor_m"] ** 2, var_along - var_across, points / r[:, None]
        )

    def take(self, index: np.ndarray) -> PointNoise:
        """The noise of the points `index` selects: what `of` gives for those points."""
        return PointNoise(self.alpha[index], self.beta[index], self.ray[index])

    def covariance(self) -> np.ndarray:
        """[K x 3 x 3] matrices."""
        outer = self.ray[:, :, None] * self.ray[:, None, :]
        return self.alpha[:, None, None] * np.eye(3) + self.beta[:, None, None] * outer

    def trace(self) -> np.ndarray:
        """[K] total variance."""
        return 3.0 * self.alpha + self.beta


def point_covariance(points: np.ndarray, conf: dict[str, Any] | None = None) -> np.ndarray:
    """Covariance [K x 3 x 3] of estimated positions [K x 3] under the noise model above."""
    return PointNoise.of(points, conf).covariance()


def _woodbury(dd, x1, x2, c, alpha, beta_dst, beta_src) -> np.ndarray:
    """d^T S^-1 d for S = alpha I + beta_dst p p^T + beta_src v v^T (unit p, v), from
    dd = |d|^2, x1 = p.d, x2 = v.d and c = p.v; all broadcast together.

    Woodbury on the rank-2 update: (dd - q) / alpha, with q = x^T M^-1 x for x = (x1, x2)
    and M = alpha diag(1 / beta) + [[1, c], [c, 1]], written without dividing by beta.
    """
    both = beta_dst * beta_src
    a_dst, a_src = alpha + beta_dst, alpha + beta_src
    q = (x1 * x1) * (beta_dst * a_src) + (x2 * x2) * (beta_src * a_dst)
    q -= 2.0 * (x1 * x2) * (c * both)
    q /= a_dst * a_src - (c * c) * both
    return np.maximum(dd - q, 0.0) / alpha  # dd - q can round a hair below 0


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
    the dot products |d|^2, p.d, v.d and p.v are needed (`_woodbury`). For many models each
    of them is bilinear in the model (vec R, t, R^T t, |t|^2, 1) and the match, so one
    [H x 17] @ [17 x 4K] product gives all four: no [H x K x 3 x 3] arrays.
    """
    s, e = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    u, p = noise_src.ray, noise_dst.ray
    alpha = noise_src.alpha + noise_dst.alpha
    if np.ndim(r) == 2:  # one model: the dot products directly
        d = s @ r.T + t - e
        v = u @ r.T
        dots = [np.einsum("ki,ki->k", x, y) for x, y in ((d, d), (p, d), (v, d), (p, v))]
        return _woodbury(*dots, alpha, noise_dst.beta, noise_src.beta)
    k = len(s)

    def outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # [9 x K]: a_i b_j, i major
        return (a[:, :, None] * b[:, None, :]).reshape(k, 9).T

    def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # [1 x K]
        return np.einsum("ki,ki->k", a, b)[None]

    zeros3, zeros1 = np.zeros((3, k)), np.zeros((1, k))
    coefficients = np.hstack([  # rows: vec R (9), t (3), R^T t (3), |t|^2, 1
        np.vstack([-2 * outer(e, s), -2 * e.T, 2 * s.T, np.ones((1, k)), dot(s, s) + dot(e, e)]),
        np.vstack([outer(p, s), p.T, zeros3, zeros1, -dot(p, e)]),  # p.d
        np.vstack([-outer(e, u), zeros3, u.T, zeros1, dot(u, s)]),  # v.d
        np.vstack([outer(p, u), zeros3, zeros3, zeros1, zeros1]),  # p.v
    ])  # fmt: skip
    models = np.hstack([
        r.reshape(-1, 9), t, np.einsum("hji,hj->hi", r, t), (t * t).sum(1, keepdims=True),
        np.ones((len(t), 1)),
    ])  # fmt: skip
    dots = np.split(models @ coefficients, 4, axis=1)
    return _woodbury(*dots, alpha, noise_dst.beta, noise_src.beta)


def pairwise_mahalanobis2(
    r: np.ndarray,
    t: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    noise_src: PointNoise,
    noise_dst: PointNoise,
) -> np.ndarray:
    """`mahalanobis2` of one model for every (dst i, src j) pair: [N x M]; of H models
    (r [H x 3 x 3], t [H x 3]) [H x N x M], each to the bit what it gives alone."""
    r_t = np.swapaxes(r, -1, -2)
    moved = np.asarray(src, np.float64) @ r_t + t[..., None, :]  # [... x M x 3]
    e = np.asarray(dst, np.float64)
    v, p = noise_src.ray @ r_t, noise_dst.ray
    moved_t, v_t = np.swapaxes(moved, -1, -2), np.swapaxes(v, -1, -2)
    dd = (moved * moved).sum(-1)[..., None, :] + (e * e).sum(1)[:, None] - 2.0 * e @ moved_t
    x1 = p @ moved_t - (p * e).sum(1)[:, None]
    x2 = (v * moved).sum(-1)[..., None, :] - e @ v_t
    alpha = noise_dst.alpha[:, None] + noise_src.alpha
    return _woodbury(dd, x1, x2, p @ v_t, alpha, noise_dst.beta[:, None], noise_src.beta)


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


def _refit_rigid(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, ...]:
    """6-DoF weighted Kabsch, or yaw-only when the weighted points are (nearly) collinear.

    For a good fit the cross-covariance's singular values are the variances of the points
    along their principal axes; a tiny second one means a line, about which roll is free.
    """
    if np.count_nonzero(w > 0) >= 3:
        r, t, sv = _kabsch(src, dst, w)
        if sv[1] > 0.0025 * sv[0] and sv[1] > 0.01:  # > 5% and > 0.1 m RMS off the main axis
            return r, t
    return kabsch_yaw(src, dst, w)


class _PlanarFit:
    """Maximum-likelihood yaw and translation of one RANSAC problem, by Gauss-Newton.

    The ground-plane residual e_k = R(yaw) a_k + t_xy - b_k has covariance S_k, the x, y
    block of Cb_k + R Ca_k R^T; we minimize sum_k w_k e_k^T S_k^-1 e_k over (yaw, tx, ty).
    Height is a weighted mean, since yaw does not move it.

    With the information matrices W_k = w_k S_k^-1 held fixed, e_k is linear in (cos, sin,
    t), so the objective, its gradient and its Hessian are fixed combinations of 36 sums
    W_k (entries) x (monomials of a_k, b_k): one [3 x K] @ [K x 12] product, after which
    Gauss-Newton runs on Python floats. S_k turns with yaw only through the mate's viewing
    ray, so one refresh of W_k at the new yaw and a second solve (`max_refreshes`) land
    next to the fixed point of refreshing W_k at every step, where the gradient vanishes
    under the pose's own W_k, in far fewer numpy calls, which is what costs when K is
    small.
    """

    max_refreshes = 2

    def __init__(
        self, src: np.ndarray, dst: np.ndarray, noise_src: PointNoise, noise_dst: PointNoise
    ):
        (ax, ay), (bx, by) = src[:, :2].T, dst[:, :2].T
        self.dz = dst[:, 2] - src[:, 2]
        one = np.ones_like(ax)
        self.monomials = np.stack(
            [one, ax, ay, bx, by, ax * ax, ay * ay, ax * ay, ax * bx, ax * by, ay * bx, ay * by], 1
        )  # [K x 12]
        self.ux, self.uy = noise_src.ray[:, 0], noise_src.ray[:, 1]
        self.beta_src = noise_src.beta
        px, py, beta_dst = noise_dst.ray[:, 0], noise_dst.ray[:, 1], noise_dst.beta
        alpha = noise_src.alpha + noise_dst.alpha
        # S = alpha I + beta_dst p p^T + beta_src v v^T with v = R u: the part that does not turn
        self.fixed = (alpha + beta_dst * px * px, beta_dst * px * py, alpha + beta_dst * py * py)

    def information(self, w: np.ndarray, yaw: float) -> np.ndarray:
        """w_k S_k^-1 at `yaw` as rows (xx, xy, yy): [3 x K]."""
        cos, sin = math.cos(yaw), math.sin(yaw)
        vx, vy = cos * self.ux - sin * self.uy, sin * self.ux + cos * self.uy
        f11, f12, f22 = self.fixed
        s11, s12, s22 = (
            f11 + self.beta_src * vx * vx,
            f12 + self.beta_src * vx * vy,
            f22 + self.beta_src * vy * vy,
        )
        scale = w / (s11 * s22 - s12 * s12)
        # the rows (s22, -s12, s11) x scale, written in place: np.stack costs more than them
        rows = np.empty((3, len(scale)))
        np.multiply(s22, scale, out=rows[0])
        np.multiply(s12, scale, out=rows[1])
        np.negative(rows[1], out=rows[1])
        np.multiply(s11, scale, out=rows[2])
        return rows

    def __call__(
        self, w: np.ndarray, r: np.ndarray, t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Refit from the pose (r, t) with weights w [K] (0: not used)."""
        state = (math.atan2(r[1, 0], r[0, 0]), float(t[0]), float(t[1]))
        for _ in range(self.max_refreshes):
            sums = (self.information(w, state[0]) @ self.monomials).tolist()
            previous, state = state, _planar_gauss_newton(sums, *state)
            if max(abs(a - b) for a, b in zip(state, previous)) < 1e-6:  # radians and metres
                break
        yaw, tx, ty = state
        cos, sin = math.cos(yaw), math.sin(yaw)
        rot = np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])
        return rot, np.array([tx, ty, float(w @ self.dz / w.sum())])


def _planar_gauss_newton(sums: list[list[float]], yaw: float, tx: float, ty: float):
    """Gauss-Newton on (yaw, tx, ty) for fixed W_k, from sums[i][j] = sum_k W_k[i] m_k[j]
    (i: xx, xy, yy; m: the monomials of `_PlanarFit`). With a_p = (-a_y, a_x), R a = c a +
    s a_p and d(R a)/d yaw = R a_p, so every term below is a sum over k of W_k-weighted
    products of a_k, a_p,k, b_k."""
    (xx0, xx1, xx2, xx3, xx4, xx5, xx6, xx7, xx8, xx9, xx10, xx11) = sums[0]
    (xy0, xy1, xy2, xy3, xy4, xy5, xy6, xy7, xy8, xy9, xy10, xy11) = sums[1]
    (yy0, yy1, yy2, yy3, yy4, yy5, yy6, yy7, yy8, yy9, yy10, yy11) = sums[2]
    wa_x, wa_y = xx1 + xy2, xy1 + yy2  # sum W a
    wp_x, wp_y = xy1 - xx2, yy1 - xy2  # sum W a_p
    wb_x, wb_y = xx3 + xy4, xy3 + yy4  # sum W b
    a_wa = xx5 + 2.0 * xy7 + yy6  # sum a^T W a
    p_wp = xx6 - 2.0 * xy7 + yy5  # sum a_p^T W a_p
    p_wa = xy5 - xy6 + yy7 - xx7  # sum a_p^T W a
    b_wa = xx8 + xy10 + xy9 + yy11  # sum b^T W a
    b_wp = xy8 - xx10 + yy9 - xy11  # sum b^T W a_p
    for _ in range(6):  # Gauss-Newton from a good start converges in a few steps
        c, s = math.cos(yaw), math.sin(yaw)
        j_x, j_y = c * wp_x - s * wa_x, c * wp_y - s * wa_y  # sum W d(e)/d yaw
        g_x = c * wa_x + s * wp_x + xx0 * tx + xy0 * ty - wb_x  # sum W e
        g_y = c * wa_y + s * wp_y + xy0 * tx + yy0 * ty - wb_y
        h_yaw = c * c * p_wp - 2.0 * c * s * p_wa + s * s * a_wa
        g_yaw = (c * c - s * s) * p_wa + c * s * (p_wp - a_wa) + tx * j_x + ty * j_y
        g_yaw += s * b_wa - c * b_wp
        step = _solve_symmetric3(
            h_yaw + 1e-9, j_x, j_y, xx0 + 1e-9, xy0, yy0 + 1e-9, g_yaw, g_x, g_y
        )
        yaw, tx, ty = yaw - step[0], tx - step[1], ty - step[2]
        if max(map(abs, step)) < 1e-6:  # radians and metres
            break
    return yaw, tx, ty


def _solve_symmetric3(a, b, c, d, e, f, g0, g1, g2) -> tuple[float, float, float]:
    """x with [[a, b, c], [b, d, e], [c, e, f]] x = (g0, g1, g2), by cofactors (Python
    floats: np.linalg.solve costs tens of microseconds on a 3 x 3)."""
    c11, c12, c13 = d * f - e * e, c * e - b * f, b * e - c * d
    c22, c23, c33 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * c11 + b * c12 + c * c13
    if det == 0.0:
        return 0.0, 0.0, 0.0
    return (
        (c11 * g0 + c12 * g1 + c13 * g2) / det,
        (c12 * g0 + c22 * g1 + c23 * g2) / det,
        (c13 * g0 + c23 * g1 + c33 * g2) / det,
    )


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
    src = np.asarray(mate_points, np.float64).reshape(-1, 3)
    dst = np.asarray(ego_points, np.float64).reshape(-1, 3)
    k = len(src)
    w = np.ones(k) if scores is None else np.clip(np.asarray(scores, np.float64), 1e-6, None)
    size = {"yaw2": 2, "rigid3": 3}[c["minimal_solver"]]
    if k < size:
        return []
    noise_src, noise_dst = noise or (PointNoise.of(src, c), PointNoise.of(dst, c))
    refit_planar = _PlanarFit(src, dst, noise_src, noise_dst) if size == 2 else None
    # Hypotheses come from the best-scored matches only (PROSAC's idea, without the
    # schedule): confident matches are the likeliest inliers, and it bounds the cost at
    # C(pool, 2) hypotheses. Every match still votes on every hypothesis.
    shuffle = _seeded_permutation(k, c["seed"])  # breaks ties between equal scores
    pool = np.lexsort((shuffle, -w))[: c["hypothesis_pool"]]
    sets = pool[_minimal_sets(len(pool), size, c["max_hypotheses"], c["seed"])]
    # A rigid motion preserves distances: drop minimal sets whose lengths disagree beyond the
    # noise, whose points coincide (no direction to fit yaw from), or that use one node twice.
    spread = np.sqrt(noise_src.trace() + noise_dst.trace())
    bound = np.sqrt(c["inlier_chi2"])
    ok = np.ones(len(sets), bool)
    for a, b in itertools.combinations(range(size), 2):
        i, j = sets[:, a], sets[:, b]
        len_s = row_norms(src[i] - src[j])
        len_d = row_norms(dst[i] - dst[j])
        ok &= np.abs(len_s - len_d) < bound * np.hypot(spread[i], spread[j])
        ok &= np.minimum(len_s, len_d) > 1e-3
        if nodes is not None:
            ok &= (nodes[0][i] != nodes[0][j]) & (nodes[1][i] != nodes[1][j])
    if not ok.any():
        return []
    sets = sets[ok]
    solver = kabsch_yaw if size == 2 else kabsch
    r_all, t_all = solver(src[sets], dst[sets], w[sets])  # [H x 3 x 3], [H x 3]
    d2_all = mahalanobis2(r_all, t_all, src, dst, noise_src, noise_dst)  # [H x K]
    cost = (w * np.minimum(d2_all / c["inlier_chi2"], 1.0)).sum(-1)  # MSAC: truncated quadratic

    def refined(h: int) -> RansacResult:
        r, t, d2 = r_all[h], t_all[h], d2_all[h]
        inliers = d2 < c["inlier_chi2"]
        for _ in range(c["refine_iters"]):
            if np.count_nonzero(inliers) < 2:  # (bool .sum() costs 3x more)
                break
            weights = w * inliers / (1.0 + d2 / c["inlier_chi2"])  # Cauchy down-weighting
            if size == 2:
                r, t = refit_planar(weights, r, t)
            else:
                r, t = _refit_rigid(src, dst, weights)
            d2 = mahalanobis2(r, t, src, dst, noise_src, noise_dst)
            previous, inliers = inliers, d2 < c["inlier_chi2"]
            if (previous == inliers).all():
                break  # the consensus set is stable; further reweighting barely moves the fit
        n_in = np.count_nonzero(inliers)
        pose = np.concatenate([t, matrix_to_quaternion(r)])
        return RansacResult(pose, inliers, n_in >= c["min_inliers"], n_in)

    found: list[RansacResult] = []
    order = np.argsort(cost, kind="stable")  # ties: the first set, deterministic
    ordered_sets = sets[order]
    open_sets = np.ones(len(order), bool)  # along `order`: not yet explained by a found pose
    for _ in range(count + 2):  # a few refinements may land on a pose already found
        if not open_sets.any():
            break
        pick = int(np.argmax(open_sets))
        candidate = refined(int(order[pick]))
        # A minimal set whose matches a found pose explains would refine to that pose.
        open_sets &= ~candidate.inliers[ordered_sets].all(1)
        open_sets[pick] = False
        if not any(_same_pose(candidate.pose, other.pose) for other in found):
            found.append(candidate)
        if len(found) == count:
            break
    return found


def _same_pose(a: np.ndarray, b: np.ndarray) -> bool:
    """Within 0.5 m and 1 degree of each other: translation_error and rotation_error_deg of
    two [7] poses, on Python floats (a RANSAC compares every pose it refines with every
    pose found, where numpy's per-call cost on 7 numbers dominated)."""
    (*ta, wa, xa, ya, za), (*tb, wb, xb, yb, zb) = a.tolist(), b.tolist()
    if math.dist(ta, tb) >= 0.5:
        return False
    dot = abs(wa * wb + xa * xb + ya * yb + za * zb)
    dot /= math.hypot(wa, xa, ya, za) * math.hypot(wb, xb, yb, zb)
    return math.degrees(2.0 * math.acos(min(dot, 1.0))) < 1.0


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
