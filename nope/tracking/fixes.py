"""A fix: the geometric matcher's relative pose of a teammate, with the covariance it has.

The matcher (nope.geometry) models every estimated object position with a covariance that
is long along the camera's viewing ray and thin across it (PointNoise), and fits the planar
pose (yaw and ground-plane translation) of a match set by Gauss-Newton under those
covariances. The covariance of that fit is the inverse of its Gauss-Newton information
matrix at the solution: `fix_covariance` computes it from the inlier point pairs and their
noise. It holds when the inliers are true correspondences and the noise model is right; a
wrong match set gives a confident and wrong fix, which the tracker's gate and robust noise
model are there for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nope.odometry import se2_from_pose


def point_covariances(noise: Any, count: int) -> np.ndarray:
    """[K x 3 x 3] covariances from a nope.geometry.PointNoise (anything with
    `covariance()`) or from the matrices themselves."""
    matrices = noise.covariance() if hasattr(noise, "covariance") else noise
    matrices = np.asarray(matrices, np.float64)
    if matrices.shape != (count, 3, 3):
        raise ValueError(f"need {count} point covariances [3 x 3], got shape {matrices.shape}")
    return matrices


def _planar(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be [K x 3], got shape {points.shape}")
    return points[:, :2]


def residual_jacobians(mate_points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """d(R(yaw) m + t) / d(x, y, yaw) on the ground plane, for mate points m [K x 3] moved
    by a pose (x, y, yaw): [K x 2 x 3]."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    m = _planar(mate_points)
    turned_x, turned_y = c * m[:, 0] - s * m[:, 1], s * m[:, 0] + c * m[:, 1]
    jacobians = np.zeros((len(m), 2, 3))
    jacobians[:, 0, 0] = jacobians[:, 1, 1] = 1.0
    jacobians[:, 0, 2], jacobians[:, 1, 2] = -turned_y, turned_x
    return jacobians


def residual_covariances(
    ego_covariances: np.ndarray, mate_covariances: np.ndarray, yaw: float
) -> np.ndarray:
    """Ground-plane covariance [.. x 2 x 2] of R m + t - e for fixed (R, t):
    C_e + R C_m R^T, on their broadcast shapes."""
    return ego_covariances[..., :2, :2] + turned_covariances(mate_covariances, yaw)


def turned_covariances(covariances: np.ndarray, yaw: float) -> np.ndarray:
    """The ground-plane part [.. x 2 x 2] of point covariances [.. x 3 x 3] turned by a
    yaw: R C R^T."""
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s], [s, c]])
    return rotation @ covariances[..., :2, :2] @ rotation.T


def fix_covariance(
    ego_points: np.ndarray,
    mate_points: np.ndarray,
    pose: np.ndarray,
    ego_noise: Any,
    mate_noise: Any,
) -> np.ndarray:
    """The covariance [3 x 3] of (x, y, yaw) of a planar fit from its inliers.

    ego_points, mate_points [K x 3]: the inlier pairs, each in its own vehicle's frame (row k
    of one matches row k of the other). pose [3]: the fit, (x, y, yaw) of the teammate in the
    ego frame. ego_noise, mate_noise: their nope.geometry.PointNoise, or [K x 3 x 3]
    covariances. Needs two inliers at least (one leaves the yaw free).
    """
    k = len(np.asarray(ego_points))
    if k != len(np.asarray(mate_points)):
        raise ValueError("ego_points and mate_points must pair row by row")
    if k < 2:
        raise ValueError("a planar fit needs at least 2 inliers")
    _planar(ego_points)
    covariances = residual_covariances(
        point_covariances(ego_noise, k), point_covariances(mate_noise, k), float(pose[2])
    )
    _, _, information = fit_information(mate_points, pose, covariances)
    covariance = np.linalg.inv(information)
    return 0.5 * (covariance + covariance.T)


def fit_information(
    mate_points: np.ndarray, pose: np.ndarray, covariances: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Gauss-Newton pieces of a planar fit on point pairs: the Jacobians J_k [K x 2 x 3]
    (`residual_jacobians`), the weights S_k^-1 [K x 2 x 2] of the residuals' covariances
    [K x 2 x 2], and the information sum_k J_k^T S_k^-1 J_k [3 x 3]."""
    jacobians = residual_jacobians(mate_points, pose)
    weights = np.linalg.inv(covariances)
    return jacobians, weights, np.einsum("kai,kab,kbj->ij", jacobians, weights, jacobians)


@dataclass(frozen=True)
class Fix:
    """The teammate's pose in the ego frame at a packet's capture step, from the matcher."""

    pose: np.ndarray  # [3] x, y (m), yaw (rad) of the teammate in the ego frame
    covariance: np.ndarray  # [3 x 3] of (x, y, yaw), in the ego frame (component form)
    num_inliers: int = 0  # the matches that support it
    # From prior-guided matching (nope.tracking.gating.guided_fix): found under the track's
    # own prediction, so the track fuses it but never counts it as evidence for itself.
    guided: bool = False

    @classmethod
    def from_pose(cls, pose: np.ndarray, covariance: np.ndarray, num_inliers: int = 0) -> Fix:
        """A fix from a [7] pose (tx, ty, tz, qw, qx, qy, qz), as the matcher reports it."""
        return cls(se2_from_pose(pose), np.asarray(covariance, np.float64), int(num_inliers))

    def __post_init__(self) -> None:
        pose, covariance = (
            np.asarray(self.pose, np.float64),
            np.asarray(self.covariance, np.float64),
        )
        if pose.shape != (3,) or covariance.shape != (3, 3):
            raise ValueError("a fix needs a pose [3] and a covariance [3 x 3]")
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(covariance))):
            raise ValueError("a fix's pose and covariance must be finite")
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "covariance", covariance)
