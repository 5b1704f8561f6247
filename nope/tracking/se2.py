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
