"""The geometric matcher's inner loops, compiled with numba (plain loops over matches).

nope.geometry holds the method, its settings and its public functions; this module holds
the arithmetic they run per hypothesis and per match. In numpy that arithmetic was a few
hundred calls of a few microseconds each on arrays of 20 to 100 matches, which is what a
pair cost (docs/model.md, "Speed and the compute bound"); compiled, the RANSAC of a real
test pair takes about 50 us instead of 1.9 ms.

Conventions as in nope.geometry: a model (r [3 x 3], t [3]) maps mate points (src) onto ego
points (dst), dst ~ r src + t. A match's noise is alpha I + beta u u^T per side (PointNoise),
passed as its arrays. Every function is compiled on first use and cached on disk
(numba's cache=True), so a new process loads it in well under a second.
"""

from __future__ import annotations

import math
from pathlib import Path

import numba
import numpy as np

jit = numba.njit(cache=True, nogil=True)


@jit
def point_noise(points, bearing_sigma, depth_rel_sigma, floor):
    """nope.geometry.PointNoise of points [K x 3]: alpha [K] (variance across the viewing
    ray, plus the floor), beta [K] (what the variance along it adds) and the unit rays
    [K x 3], for a bearing error in radians and a range error as a share of the range."""
    alpha, beta, ray = np.empty(len(points)), np.empty(len(points)), np.empty_like(points)
    for k in range(len(points)):
        x, y, z = points[k, 0], points[k, 1], points[k, 2]
        r = max(math.sqrt(x * x + y * y + z * z), 1e-6)
        across, along = (bearing_sigma * r) ** 2, (depth_rel_sigma * r) ** 2
        alpha[k], beta[k] = across + floor**2, along - across
        ray[k, 0], ray[k, 1], ray[k, 2] = x / r, y / r, z / r
    return alpha, beta, ray


@jit
def candidates(probs, per_node, min_score):
    """Each ego node's (row's) `per_node` likeliest mate nodes (ties: the lower index) with
    a probability of at least min_score: (ego nodes, mate nodes), row by row."""
    rows, cols = np.empty(probs.size, np.int64), np.empty(probs.size, np.int64)
    best = np.empty(min(per_node, probs.shape[1]), np.int64)  # a row's likeliest, in order
    found = 0
    for i in range(len(probs)):
        kept = 0
        for j in range(probs.shape[1]):  # insertion into `best`; equal ones stay behind
            slot = kept
            while slot > 0 and probs[i, j] > probs[i, best[slot - 1]]:
                slot -= 1
            if slot < len(best):
                kept = min(kept + 1, len(best))
                best[slot + 1 : kept] = best[slot : kept - 1].copy()
                best[slot] = j
        for j in best[:kept]:
            if probs[i, j] >= min_score:
                rows[found], cols[found] = i, j
                found += 1
    return rows[:found], cols[:found]


@jit
def noise_terms(alpha, beta_dst, beta_src):
    """What `woodbury` needs of a match's noise alone: (beta_dst (alpha + beta_src),
    beta_src (alpha + beta_dst), beta_dst beta_src, (alpha + beta_dst) (alpha + beta_src),
    alpha). The RANSAC computes them once per match instead of once per hypothesis."""
    both = beta_dst * beta_src
    a_dst, a_src = alpha + beta_dst, alpha + beta_src
    return beta_dst * a_src, beta_src * a_dst, both, a_dst * a_src, alpha


@jit
def woodbury(dd, x1, x2, c, terms):
    """d^T S^-1 d for S = alpha I + beta_dst p p^T + beta_src v v^T (unit p, v), from
    dd = |d|^2, x1 = p.d, x2 = v.d, c = p.v and the `noise_terms` of alpha and the betas.

    Woodbury on the rank-2 update: (dd - q) / alpha, with q = x^T M^-1 x for x = (x1, x2)
    and M = alpha diag(1 / beta) + [[1, c], [c, 1]], written without dividing by beta.
    """
    w_dst, w_src, both, det, alpha = terms
    q = (x1 * x1) * w_dst + (x2 * x2) * w_src
    q -= 2.0 * (x1 * x2) * (c * both)
    q /= det - (c * c) * both
    return max(dd - q, 0.0) / alpha  # dd - q can round a hair below 0


@jit
def turn(r, t, src, ray_src, moved, rays):
    """moved[k] = r src[k] + t and rays[k] = r ray_src[k]: the mate's points and viewing
    rays in the ego frame under the model, into the [K x 3] buffers."""
    for k in range(len(src)):
        for i in range(3):
            moved[k, i] = r[i, 0] * src[k, 0] + r[i, 1] * src[k, 1] + r[i, 2] * src[k, 2] + t[i]
            rays[k, i] = r[i, 0] * ray_src[k, 0] + r[i, 1] * ray_src[k, 1] + r[i, 2] * ray_src[k, 2]


@jit
def residual(moved, rays, j, dst, ray_dst, i, terms):
    """Squared Mahalanobis distance between the moved mate point j (`turn`) and the ego
    point i: d = r s + t - e has covariance alpha I + beta_dst p p^T + beta_src v v^T, with
    p the ego's ray and v = r u the mate's, turned; `terms`: their `noise_terms`."""
    dx, dy, dz = moved[j, 0] - dst[i, 0], moved[j, 1] - dst[i, 1], moved[j, 2] - dst[i, 2]
    vx, vy, vz = rays[j, 0], rays[j, 1], rays[j, 2]
    px, py, pz = ray_dst[i, 0], ray_dst[i, 1], ray_dst[i, 2]
    dd = dx * dx + dy * dy + dz * dz
    x1 = px * dx + py * dy + pz * dz
    x2 = vx * dx + vy * dy + vz * dz
    c = px * vx + py * vy + pz * vz
    return woodbury(dd, x1, x2, c, terms)


@jit
def match_terms(alpha, beta_dst, beta_src):
    """`noise_terms` of every match: [K x 5]."""
    terms = np.empty((len(alpha), 5))
    for k in range(len(alpha)):
        terms[k] = noise_terms(alpha[k], beta_dst[k], beta_src[k])
    return terms


@jit
def mahalanobis_models(r, t, src, dst, ray_src, ray_dst, alpha, beta_dst, beta_src):
    """`residual` of models r [H x 3 x 3], t [H x 3] on every match k -> [H x K]; alpha:
    both sides' alphas summed."""
    out = np.empty((len(r), len(src)))
    moved, rays = np.empty_like(src), np.empty_like(src)
    terms = match_terms(alpha, beta_dst, beta_src)
    for h in range(len(r)):
        turn(r[h], t[h], src, ray_src, moved, rays)
        for k in range(len(src)):
            m = terms[k]
            out[h, k] = residual(moved, rays, k, dst, ray_dst, k, (m[0], m[1], m[2], m[3], m[4]))
    return out


@jit
def mahalanobis_pairwise(r, t, src, dst, ray_src, ray_dst, a_src, a_dst, b_src, b_dst):
    """`residual` of models r [H x 3 x 3], t [H x 3] for every (dst i, src j): [H x N x M]."""
    out = np.empty((len(r), len(dst), len(src)))
    moved, rays = np.empty_like(src), np.empty_like(src)
    for h in range(len(r)):
        turn(r[h], t[h], src, ray_src, moved, rays)
        for i in range(len(dst)):
            for j in range(len(src)):
                terms = noise_terms(a_src[j] + a_dst[i], b_dst[i], b_src[j])
                out[h, i, j] = residual(moved, rays, j, dst, ray_dst, i, terms)
    return out


@jit
def covisible(r, t, ego, mate, half_angle, reach):
    """Objects each camera should see of the other's under models r [H x 3 x 3], t [H x 3]
    (pose of the mate in the ego frame): the smaller of the mate's objects that land in the
    ego's field of view and range and the ego's that land in the mate's. -> [H] counts."""
    counts = np.empty(len(r), np.int64)
    for h in range(len(r)):
        seen_by_ego = seen_by_mate = 0
        for k in range(len(mate)):  # r m + t, in the ego's frame
            x = r[h, 0, 0] * mate[k, 0] + r[h, 0, 1] * mate[k, 1] + r[h, 0, 2] * mate[k, 2]
            y = r[h, 1, 0] * mate[k, 0] + r[h, 1, 1] * mate[k, 1] + r[h, 1, 2] * mate[k, 2]
            seen_by_ego += in_view(x + t[h, 0], y + t[h, 1], half_angle, reach)
        for k in range(len(ego)):  # r^T (e - t), in the mate's frame
            dx, dy, dz = ego[k, 0] - t[h, 0], ego[k, 1] - t[h, 1], ego[k, 2] - t[h, 2]
            x = r[h, 0, 0] * dx + r[h, 1, 0] * dy + r[h, 2, 0] * dz
            y = r[h, 0, 1] * dx + r[h, 1, 1] * dy + r[h, 2, 1] * dz
            seen_by_mate += in_view(x, y, half_angle, reach)
        counts[h] = min(seen_by_ego, seen_by_mate)
    return counts


@jit
def assignment_costs(r, t, ego, mate, probs, noise_ego, noise_mate, chi2, min_score):
    """Under each model r [H x 3 x 3], t [H x 3]: which (ego i, mate j) pairs may match
    (inliers of the model with a probability of at least min_score), their squared
    Mahalanobis distances / chi2 and the Hungarian costs (that minus the probability; 1e6
    where they may not match), each [H x N x M]."""
    (a_e, b_e, ray_e), (a_m, b_m, ray_m) = noise_ego, noise_mate
    scaled = mahalanobis_pairwise(r, t, mate, ego, ray_m, ray_e, a_m, a_e, b_m, b_e)
    admissible = np.empty(scaled.shape, np.bool_)
    costs = np.empty(scaled.shape)
    for h in range(len(r)):
        for i in range(len(ego)):
            for j in range(len(mate)):
                ok = scaled[h, i, j] < chi2 and probs[i, j] >= min_score
                scaled[h, i, j] /= chi2
                admissible[h, i, j] = ok
                costs[h, i, j] = scaled[h, i, j] - probs[i, j] if ok else 1e6
    return admissible, scaled, costs


@jit
def in_view(x, y, half_angle, reach):
    """Whether a point at (x, y) of a camera's vehicle frame (x forward) lies within its
    horizontal half field of view (radians) and range (metres)."""
    return abs(math.atan2(y, x)) < half_angle and math.hypot(x, y) < reach


@jit
def share_of(weight, total, count):
    """A weight clipped at 0 as a share of the weights' sum (`total`, of the clipped ones);
    1 / count when they sum to 0."""
    return max(weight, 0.0) / total if total > 0 else 1.0 / count


@jit
def centroids(src, dst, w, index):
    """Weighted centroids (3-tuples) of src[index] and dst[index], weights w[index] clipped
    at 0 and normalized (uniform when they sum to 0), and the weights' sum."""
    total = 0.0
    for k in index:
        total += max(w[k], 0.0)
    s0 = s1 = s2 = d0 = d1 = d2 = 0.0
    for k in index:
        share = share_of(w[k], total, len(index))
        s0, s1, s2 = s0 + share * src[k, 0], s1 + share * src[k, 1], s2 + share * src[k, 2]
        d0, d1, d2 = d0 + share * dst[k, 0], d1 + share * dst[k, 1], d2 + share * dst[k, 2]
    return (s0, s1, s2), (d0, d1, d2), total


@jit
def set_yaw_rotation(yaw, r):
    """r = Rz(yaw), into r [3 x 3]."""
    c, s = math.cos(yaw), math.sin(yaw)
    r[:] = 0.0
    r[0, 0], r[0, 1], r[1, 0], r[1, 1], r[2, 2] = c, -s, s, c, 1.0


@jit
def set_yaw_model(yaw, mu_s, mu_d, r, t):
    """r = Rz(yaw) and t = mu_d - r mu_s, into r [3 x 3] and t [3]."""
    set_yaw_rotation(yaw, r)
    c, s = r[0, 0], r[1, 0]
    t[0] = mu_d[0] - (c * mu_s[0] - s * mu_s[1])
    t[1] = mu_d[1] - (s * mu_s[0] + c * mu_s[1])
    t[2] = mu_d[2] - mu_s[2]


@jit
def fit_yaw_into(src, dst, w, index, r, t):
    """Weighted fit dst ~ Rz(yaw) src + t of the matches `index`, into r and t: yaw =
    atan2(sum w a x b, sum w a . b) on the centred ground-plane coordinates."""
    mu_s, mu_d, total = centroids(src, dst, w, index)
    cos = sin = 0.0
    for k in index:
        share = share_of(w[k], total, len(index))
        ax, ay = src[k, 0] - mu_s[0], src[k, 1] - mu_s[1]
        bx, by = dst[k, 0] - mu_d[0], dst[k, 1] - mu_d[1]
        cos += share * (ax * bx + ay * by)
        sin += share * (ax * by - ay * bx)
    set_yaw_model(math.atan2(sin, cos), mu_s, mu_d, r, t)


@jit
def fit_yaw(src, dst, w, index):
    """`fit_yaw_into`, returning new (r, t)."""
    r, t = np.empty((3, 3)), np.empty(3)
    fit_yaw_into(src, dst, w, index, r, t)
    return r, t


@jit
def fit_rigid(src, dst, w, index):
    """Weighted Kabsch dst ~ r src + t (det r = +1) of the matches `index` -> (r, t,
    singular values [3] of the weighted cross-covariance)."""
    mu_s, mu_d, total = centroids(src, dst, w, index)
    cov = np.zeros((3, 3))
    for k in index:
        share = share_of(w[k], total, len(index))
        for i in range(3):
            for j in range(3):
                cov[i, j] += share * (dst[k, i] - mu_d[i]) * (src[k, j] - mu_s[j])
    u, sv, vt = np.linalg.svd(cov)
    # Reflection fix: flip the weakest axis when u vt is a reflection (det -1).
    u[:, 2] *= np.sign(np.linalg.det(u) * np.linalg.det(vt))
    r = u @ vt
    t = np.empty(3)
    for i in range(3):
        t[i] = mu_d[i] - (r[i, 0] * mu_s[0] + r[i, 1] * mu_s[1] + r[i, 2] * mu_s[2])
    return r, t, sv


@jit
def refit_rigid(src, dst, w, index):
    """6-DoF weighted Kabsch, or the yaw fit when the weighted points are (nearly)
    collinear: a tiny second singular value means a line, about which roll is free."""
    if np.count_nonzero(w > 0) >= 3:
        r, t, sv = fit_rigid(src, dst, w, index)
        if sv[1] > 0.0025 * sv[0] and sv[1] > 0.01:  # > 5% and > 0.1 m RMS off the main axis
            return r, t
    return fit_yaw(src, dst, w, index)


@jit
def solve_symmetric3(a, b, c, d, e, f, g0, g1, g2):
    """x with [[a, b, c], [b, d, e], [c, e, f]] x = (g0, g1, g2), by cofactors."""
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


@jit
def planar_gauss_newton(sums, yaw, tx, ty):
    """Gauss-Newton on (yaw, tx, ty) for fixed information matrices W_k, from
    sums[i, j] = sum_k W_k[i] m_k[j] (i: xx, xy, yy; m: the monomials of `planar_sums`).
    With a_p = (-a_y, a_x), R a = c a + s a_p and d(R a)/d yaw = R a_p, so every term below
    is a sum over k of W_k-weighted products of a_k, a_p,k and b_k."""
    xx, xy, yy = sums[0], sums[1], sums[2]
    wa_x, wa_y = xx[1] + xy[2], xy[1] + yy[2]  # sum W a
    wp_x, wp_y = xy[1] - xx[2], yy[1] - xy[2]  # sum W a_p
    wb_x, wb_y = xx[3] + xy[4], xy[3] + yy[4]  # sum W b
    a_wa = xx[5] + 2.0 * xy[7] + yy[6]  # sum a^T W a
    p_wp = xx[6] - 2.0 * xy[7] + yy[5]  # sum a_p^T W a_p
    p_wa = xy[5] - xy[6] + yy[7] - xx[7]  # sum a_p^T W a
    b_wa = xx[8] + xy[10] + xy[9] + yy[11]  # sum b^T W a
    b_wp = xy[8] - xx[10] + yy[9] - xy[11]  # sum b^T W a_p
    for _ in range(6):  # Gauss-Newton from a good start converges in a few steps
        c, s = math.cos(yaw), math.sin(yaw)
        j_x, j_y = c * wp_x - s * wa_x, c * wp_y - s * wa_y  # sum W d(e)/d yaw
        g_x = c * wa_x + s * wp_x + xx[0] * tx + xy[0] * ty - wb_x  # sum W e
        g_y = c * wa_y + s * wp_y + xy[0] * tx + yy[0] * ty - wb_y
        h_yaw = c * c * p_wp - 2.0 * c * s * p_wa + s * s * a_wa
        g_yaw = (c * c - s * s) * p_wa + c * s * (p_wp - a_wa) + tx * j_x + ty * j_y
        g_yaw += s * b_wa - c * b_wp
        s0, s1, s2 = solve_symmetric3(
            h_yaw + 1e-9, j_x, j_y, xx[0] + 1e-9, xy[0], yy[0] + 1e-9, g_yaw, g_x, g_y
        )
        yaw, tx, ty = yaw - s0, tx - s1, ty - s2
        if max(abs(s0), abs(s1), abs(s2)) < 1e-6:  # radians and metres
            break
    return yaw, tx, ty


@jit
def planar_sums(w, yaw, src, dst, ray_src, beta_src, fixed):
    """sums[i, j] = sum_k W_k[i] m_k[j]: the information matrices W_k = w_k S_k^-1 at `yaw`
    as (xx, xy, yy), times the monomials m_k = (1, ax, ay, bx, by, ax^2, ay^2, ax ay, ax bx,
    ax by, ay bx, ay by) of the ground-plane points a = src, b = dst. fixed [K x 3]: the
    part of S_k that does not turn with yaw."""
    sums = np.zeros((3, 12))
    c, s = math.cos(yaw), math.sin(yaw)
    for k in range(len(w)):
        if w[k] == 0.0:
            continue
        vx = c * ray_src[k, 0] - s * ray_src[k, 1]  # the mate's ray, turned by yaw
        vy = s * ray_src[k, 0] + c * ray_src[k, 1]
        s11 = fixed[k, 0] + beta_src[k] * vx * vx
        s12 = fixed[k, 1] + beta_src[k] * vx * vy
        s22 = fixed[k, 2] + beta_src[k] * vy * vy
        scale = w[k] / (s11 * s22 - s12 * s12)
        rows = (s22 * scale, -s12 * scale, s11 * scale)
        ax, ay, bx, by = src[k, 0], src[k, 1], dst[k, 0], dst[k, 1]
        m = (1.0, ax, ay, bx, by, ax * ax, ay * ay, ax * ay, ax * bx, ax * by, ay * bx, ay * by)
        for i in range(3):
            for j in range(12):
                sums[i, j] += rows[i] * m[j]
    return sums


@jit
def planar_fixed(alpha, beta_dst, ray_dst):
    """The ground-plane block (xx, xy, yy) [K x 3] of S_k = alpha I + beta_dst p p^T +
    beta_src v v^T without its last term, the only one that turns with yaw."""
    fixed = np.empty((len(alpha), 3))
    fixed[:, 0] = alpha + beta_dst * ray_dst[:, 0] * ray_dst[:, 0]
    fixed[:, 1] = beta_dst * ray_dst[:, 0] * ray_dst[:, 1]
    fixed[:, 2] = alpha + beta_dst * ray_dst[:, 1] * ray_dst[:, 1]
    return fixed


@jit
def refit_planar(w, r, t, src, dst, ray_src, beta_src, fixed, max_refreshes=2):
    """Maximum-likelihood yaw and ground-plane translation from the model (r, t) with
    weights w (0: not used); height is their weighted mean offset. See nope.geometry,
    "Refinement": W_k is held fixed within a Gauss-Newton solve and refreshed at the new
    yaw `max_refreshes` times. fixed: `planar_fixed`. -> (r, t)."""
    yaw, tx, ty = math.atan2(r[1, 0], r[0, 0]), t[0], t[1]
    for _ in range(max_refreshes):
        before = (yaw, tx, ty)
        yaw, tx, ty = planar_gauss_newton(
            planar_sums(w, yaw, src, dst, ray_src, beta_src, fixed), yaw, tx, ty
        )
        if max(abs(yaw - before[0]), abs(tx - before[1]), abs(ty - before[2])) < 1e-6:
            break
    num = den = 0.0
    for k in range(len(w)):
        num += w[k] * (dst[k, 2] - src[k, 2])
        den += w[k]
    r, t = np.empty((3, 3)), np.empty(3)
    set_yaw_rotation(yaw, r)
    t[0], t[1], t[2] = tx, ty, num / den
    return r, t


@jit
def same_pose(r_a, t_a, r_b, t_b):
    """Within 0.5 m and 1 degree of each other."""
    d = t_a - t_b
    if math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) >= 0.5:
        return False
    cos = (np.sum(r_a * r_b) - 1.0) / 2.0  # trace(r_a^T r_b) = 1 + 2 cos(angle)
    return math.degrees(math.acos(min(max(cos, -1.0), 1.0))) < 1.0


@jit
def distance(points, i, j):
    """|points[i] - points[j]|."""
    total = 0.0
    for axis in range(3):
        total += (points[i, axis] - points[j, axis]) ** 2
    return math.sqrt(total)


@jit
def consistent_sets(pool, minimal, src, dst, noise_src, noise_dst, bound, node_dst, node_src):
    """The minimal sets pool[minimal] [H x size] a rigid motion could explain: every two of
    their points equally far apart in both frames up to `bound` noise deviations, not
    coincident (no direction to fit yaw from) and from distinct nodes on both sides."""
    (alpha_s, beta_s, _), (alpha_d, beta_d, _) = noise_src, noise_dst
    sets = np.empty(minimal.shape, np.int64)
    kept = 0
    for h in range(len(minimal)):
        ok = True
        for a in range(minimal.shape[1]):
            for b in range(a + 1, minimal.shape[1]):
                i, j = pool[minimal[h, a]], pool[minimal[h, b]]
                len_s, len_d = distance(src, i, j), distance(dst, i, j)
                # the RMS noise of a match: its total variance is 3 alpha + beta per side
                spread_i = math.sqrt(3.0 * alpha_s[i] + beta_s[i] + 3.0 * alpha_d[i] + beta_d[i])
                spread_j = math.sqrt(3.0 * alpha_s[j] + beta_s[j] + 3.0 * alpha_d[j] + beta_d[j])
                ok = ok and (
                    abs(len_s - len_d) < bound * math.hypot(spread_i, spread_j)
                    and min(len_s, len_d) > 1e-3
                    and node_dst[i] != node_dst[j]
                    and node_src[i] != node_src[j]
                )
        if ok:
            for a in range(minimal.shape[1]):
                sets[kept, a] = pool[minimal[h, a]]
            kept += 1
    return sets[:kept]


@jit
def ransac(src, dst, w, sets, noise_src, noise_dst, chi2, refine_iters, count, planar):
    """MSAC over the minimal sets [H x size] (from `consistent_sets`), then
    the `count` best distinct refined models, as nope.geometry.ransac_poses describes.

    noise_*: (alpha [K], beta [K], ray [K x 3]). planar: yaw fits and the planar refit,
    else rigid ones. -> (r [F x 3 x 3], t [F x 3], inliers [F x K]) of the F <= count found.
    """
    (alpha_s, beta_s, ray_s), (alpha_d, beta_d, ray_d) = noise_src, noise_dst
    alpha = alpha_s + alpha_d
    k_all, h_all = len(src), len(sets)
    r_all, t_all = np.empty((h_all, 3, 3)), np.empty((h_all, 3))
    for h in range(h_all):
        if planar:
            fit_yaw_into(src, dst, w, sets[h], r_all[h], t_all[h])
        else:
            r_all[h], t_all[h], _ = fit_rigid(src, dst, w, sets[h])
    d2_all = mahalanobis_models(r_all, t_all, src, dst, ray_s, ray_d, alpha, beta_d, beta_s)
    cost = np.zeros(h_all)  # MSAC: truncated quadratic, weighted by the scores
    for h in range(h_all):
        for k in range(k_all):
            cost[h] += w[k] * min(d2_all[h, k] / chi2, 1.0)
    order = np.argsort(cost, kind="mergesort")  # stable: ties go to the first set
    fixed = planar_fixed(alpha, beta_d, ray_d)

    found_r, found_t = np.empty((count, 3, 3)), np.empty((count, 3))
    found_inliers = np.zeros((count, k_all), np.bool_)
    found = 0
    open_sets = np.ones(h_all, np.bool_)  # along `order`: not yet explained by a found model
    d2, weights, every = np.empty(k_all), np.empty(k_all), np.arange(k_all)
    for _ in range(count + 2):  # a few refinements may land on a model already found
        pick = np.argmax(open_sets)
        if not open_sets[pick]:
            break
        h = order[pick]
        r, t = r_all[h], t_all[h]
        d2[:] = d2_all[h]
        inliers = d2 < chi2
        for _ in range(refine_iters):
            if np.count_nonzero(inliers) < 2:
                break
            for k in range(k_all):  # Cauchy down-weighting of the inliers
                weights[k] = w[k] * inliers[k] / (1.0 + d2[k] / chi2)
            if planar:
                r, t = refit_planar(weights, r, t, src, dst, ray_s, beta_s, fixed)
            else:
                r, t = refit_rigid(src, dst, weights, every)
            d2[:] = mahalanobis_models(
                r[None], t[None], src, dst, ray_s, ray_d, alpha, beta_d, beta_s
            )[0]
            previous, inliers = inliers, d2 < chi2
            if (previous == inliers).all():
                break  # the consensus set is stable; further reweighting barely moves the fit
        # A minimal set whose matches a found model explains would refine to that model.
        for o in range(h_all):
            if open_sets[o]:
                explained = True
                for k in sets[order[o]]:
                    explained = explained and inliers[k]
                open_sets[o] = not explained
        open_sets[pick] = False
        distinct = True
        for f in range(found):
            if same_pose(r, t, found_r[f], found_t[f]):
                distinct = False
        if distinct:
            found_r[found], found_t[found], found_inliers[found] = r, t, inliers
            found += 1
            if found == count:
                break
    return found_r[:found], found_t[:found], found_inliers[:found]


def cached_on_disk() -> bool | None:
    """Whether every kernel has an entry in numba's on-disk cache, so that the first call
    loads it (well under a second) instead of compiling it (about 30 s on 2 cores).

    None when numba's cache layout is not the one known here (it is not a public API).
    """
    kernels = [v for v in globals().values() if isinstance(v, numba.core.dispatcher.Dispatcher)]
    try:
        indexes = [Path(k._cache._cache_file._index_path) for k in kernels]
    except AttributeError:
        return None
    return all(index.exists() for index in indexes)
