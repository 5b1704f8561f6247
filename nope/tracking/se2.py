"""Planar poses as GTSAM's Pose2, and the two ways their covariance is written.

The project writes a planar pose as an array (x, y, yaw) and its covariance on those
components, in the frame the pose is given in (nope.odometry). GTSAM perturbs a Pose2 on
the right, X exp(xi), with xi = (x, y, yaw) in the pose's own frame. To first order the two
differ only by the pose's rotation of the translation part, so each covariance here says
which one it is: a *component* covariance (the project's) or a *tangent* covariance
(GTSAM's).
"""

from __future__ import annotations

import gtsam
import numpy as np

from nope.odometry import rotate_covariance


def to_pose2(pose: np.ndarray) -> gtsam.Pose2:
    """An (x, y, yaw) array as a Pose2."""
    return gtsam.Pose2(float(pose[0]), float(pose[1]), float(pose[2]))


def from_pose2(pose: gtsam.Pose2) -> np.ndarray:
    """A Pose2 as an (x, y, yaw) array [3]."""
    return np.array([pose.x(), pose.y(), pose.theta()])


def tangent_covariance(covariance: np.ndarray, yaw: float) -> np.ndarray:
    """A component covariance [3 x 3] of a pose of heading `yaw` as its tangent covariance:
    the translation part turned into the pose's own frame."""
    return rotate_covariance(np.asarray(covariance, np.float64), yaw)


def component_covariance(covariance: np.ndarray, yaw: float) -> np.ndarray:
    """The inverse of `tangent_covariance`."""
    return rotate_covariance(np.asarray(covariance, np.float64), -yaw)


def transport(covariance: np.ndarray, motion: gtsam.Pose2) -> np.ndarray:
    """The tangent covariance of X at X * motion, from the one at X (motion exact):
    X exp(xi) motion = X motion exp(Ad(motion^-1) xi)."""
    adjoint = motion.inverse().AdjointMap()
    return adjoint @ covariance @ adjoint.T


def symmetric(covariance: np.ndarray) -> np.ndarray:
    """The symmetric part, so rounding never makes GTSAM's Cholesky fail."""
    return 0.5 * (covariance + covariance.T)


# Many poses at once: rows (x, y, yaw) of [K x 3] arrays, in GTSAM's conventions.


def between_rows(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """origin^-1 * pose for every row: [K x 3] from poses [K x 3] and one origin [3] or
    one per row [K x 3]."""
    c, s = np.cos(origin[..., 2]), np.sin(origin[..., 2])
    dx, dy = poses[:, 0] - origin[..., 0], poses[:, 1] - origin[..., 1]
    turn = np.arctan2(np.sin(poses[:, 2] - origin[..., 2]), np.cos(poses[:, 2] - origin[..., 2]))
    return np.stack([c * dx + s * dy, -s * dx + c * dy, turn], axis=1)


def compose_rows(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """first * second row by row, [K x 3] each."""
    c, s = np.cos(first[:, 2]), np.sin(first[:, 2])
    x = first[:, 0] + c * second[:, 0] - s * second[:, 1]
    y = first[:, 1] + s * second[:, 0] + c * second[:, 1]
    yaw = first[:, 2] + second[:, 2]
    return np.stack([x, y, np.arctan2(np.sin(yaw), np.cos(yaw))], axis=1)


def logmap_rows(poses: np.ndarray) -> np.ndarray:
    """Pose2.Logmap of every row [K x 3]: the tangent vector (x, y, yaw)."""
    yaw = poses[:, 2]
    half = 0.5 * yaw
    small = np.abs(yaw) < 1e-10
    safe = np.where(small, 1.0, yaw)
    along = np.where(small, 1.0, half * np.sin(safe) / (1.0 - np.cos(safe)))
    x, y = poses[:, 0], poses[:, 1]
    return np.stack([along * x + half * y, -half * x + along * y, yaw], axis=1)


def adjoint_of_inverse_rows(poses: np.ndarray) -> np.ndarray:
    """Pose2.inverse().AdjointMap() of every row: [K x 3 x 3]."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x, y = poses[:, 0], poses[:, 1]
    inverse_x, inverse_y = -c * x - s * y, s * x - c * y  # the inverse's translation
    adjoint = np.zeros((len(poses), 3, 3))
    adjoint[:, 0, 0], adjoint[:, 0, 1], adjoint[:, 0, 2] = c, s, inverse_y
    adjoint[:, 1, 0], adjoint[:, 1, 1], adjoint[:, 1, 2] = -s, c, -inverse_x
    adjoint[:, 2, 2] = 1.0
    return adjoint
