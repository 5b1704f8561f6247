"""Prior-guided matching: the tracked pose decides which correspondences are possible.

With the teammate's pose predicted, with its covariance, an object the teammate reports can
only be an object the ego sees near where the prediction puts it. A pair (ego object i,
teammate object j) is kept when the ground-plane residual R m_j + t - e_i is within
`chi2` in the Mahalanobis distance of its covariance C_e,i + R C_m,j R^T + J_j P J_j^T: both
objects' position noise (nope.geometry.PointNoise) and the pose covariance P carried to the
point through J_j = d(R m_j + t) / d(x, y, yaw). The uncertain yaw so widens the gate in
proportion to an object's distance from the teammate, as it should. Heights are not gated:
the tracked pose is planar.

A single shared object that passes the gate is evidence of overlap that one frame alone
cannot give; a look-alike metres away from where the prediction puts it does not pass.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from nope.tracking.fixes import (
    fit_information,
    point_covariances,
    residual_covariances,
    residual_jacobians,
    turned_covariances,
)

GATE_CHI2_2DOF = 9.21  # chi^2 with 2 degrees of freedom at 99 %


def moved(mate_points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The teammate's points [M x 3] on the ground plane of the ego frame, R m + t: [M x 2]."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    x, y = mate_points[:, 0], mate_points[:, 1]
    return np.stack([c * x - s * y + pose[0], s * x + c * y + pose[1]], -1)


def correspondence_mahalanobis2(
    ego_points: np.ndarray,
    mate_points: np.ndarray,
    pose: np.ndarray,
    covariance: np.ndarray,
    ego_noise: Any,
    mate_noise: Any,
) -> np.ndarray:
    """Squared Mahalanobis distance [N x M] of every (ego i, teammate j) pair under a
    predicted pose (x, y, yaw) with its [3 x 3] covariance (component form, as
    Tracker.predict gives it). Points [N x 3], [M x 3] in their own vehicles' frames;
    noise: PointNoise or [K x 3 x 3] covariances."""
    ego, mate = np.asarray(ego_points, np.float64), np.asarray(mate_points, np.float64)
    n, m = len(ego), len(mate)
    if n == 0 or m == 0:
        return np.zeros((n, m))
    pose, covariance = np.asarray(pose, np.float64), np.asarray(covariance, np.float64)
    residual = moved(mate, pose)[None, :, :] - ego[:, None, :2]  # [N x M x 2]
    jacobians = residual_jacobians(mate, pose)  # [M x 2 x 3]
    of_pose = jacobians @ covariance @ jacobians.transpose(0, 2, 1)  # [M x 2 x 2]
    # The residual's covariance is the ego side's [N x 2 x 2] plus the teammate side's
    # [M x 2 x 2], R C_m R^T + J P J^T: only its three entries are formed, [N x M] each.
    ego_side = point_covariances(ego_noise, n)[:, :2, :2]
    mate_side = turned_covariances(point_covariances(mate_noise, m), pose[2]) + of_pose
    a = ego_side[:, None, 0, 0] + mate_side[None, :, 0, 0]
    b = ego_side[:, None, 0, 1] + mate_side[None, :, 0, 1]
    d = ego_side[:, None, 1, 1] + mate_side[None, :, 1, 1]
    x, y = residual[..., 0], residual[..., 1]
    return (d * x * x - 2.0 * b * x * y + a * y * y) / (a * d - b * b)


def gate_correspondences(
    ego_points: np.ndarray,
    mate_points: np.ndarray,
    pose: np.ndarray,
    covariance: np.ndarray,
    ego_noise: Any,
    mate_noise: Any,
    chi2: float = GATE_CHI2_2DOF,
) -> np.ndarray:
    """The boolean mask [N x M] of the pairs consistent with the predicted pose: squared
    Mahalanobis distance (`correspondence_mahalanobis2`) at most `chi2`."""
    return (
        correspondence_mahalanobis2(
            ego_points, mate_points, pose, covariance, ego_noise, mate_noise
        )
        <= chi2
    )


# A guided fix's pose is weakly held where the prediction puts it in the directions its
# points leave free (one point does not fix the yaw): sigmas this large add next to nothing
# to the prediction the graph already has, and keep the fix's covariance finite.
FREE_SIGMAS = np.array([100.0, 100.0, np.pi])


def guided_fix(
    ego_points: np.ndarray,
    mate_points: np.ndarray,
    pose: np.ndarray,
    covariance: np.ndarray,
    ego_noise: Any,
    mate_noise: Any,
    match_probs: np.ndarray,
    min_probability: float,
    chi2: float = GATE_CHI2_2DOF,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """What the correspondences a prediction allows say of the pose, or None without one.

    The allowed pairs with a match probability of at least `min_probability` are made one
    to one (Hungarian on their Mahalanobis distances); one Gauss-Newton step from the
    predicted pose on those pairs alone, with only the points' noise, gives the pose
    (x, y, yaw) [3] and its covariance [3 x 3]: the inverse of sum_k J_k^T S_k^-1 J_k,
    held in the directions the points leave free by FREE_SIGMAS. The prediction enters
    only as the point of linearization, so that a tracker may fuse the result with it.
    Returns (pose, covariance, number of pairs)."""
    ego, mate = np.asarray(ego_points, np.float64), np.asarray(mate_points, np.float64)
    if not (len(ego) and len(mate)) or match_probs is None or not np.size(match_probs):
        return None
    likely = np.asarray(match_probs) >= min_probability
    if not likely.any():  # no pair is likely enough, wherever the gate would put it
        return None
    distances = correspondence_mahalanobis2(ego, mate, pose, covariance, ego_noise, mate_noise)
    allowed = (distances <= chi2) & likely
    if not allowed.any():
        return None
    rows, cols = linear_sum_assignment(np.where(allowed, distances, 1e9))
    keep = allowed[rows, cols]
    rows, cols = rows[keep], cols[keep]
    pose = np.asarray(pose, np.float64)
    m = mate[cols]
    residual = moved(m, pose) - ego[rows, :2]  # [K x 2]
    noise = residual_covariances(
        point_covariances(ego_noise, len(ego))[rows],
        point_covariances(mate_noise, len(mate))[cols],
        pose[2],
    )  # [K x 2 x 2]
    jacobians, weights, information = fit_information(m, pose, noise)
    information = information + np.diag(1.0 / FREE_SIGMAS**2)
    gradient = np.einsum("kai,kab,kb->i", jacobians, weights, residual)
    fix_covariance = np.linalg.inv(information)
    fix_covariance = 0.5 * (fix_covariance + fix_covariance.T)
    return pose - fix_covariance @ gradient, fix_covariance, len(rows)
