"""A vehicle's own motion (odometry) and the planar rigid motions it is made of.

The world is planar: a vehicle's pose is SE(2), (x ahead, y left, yaw), with x and y in
metres and yaw in radians about +z. Odometry is never a global pose (the project is
GNSS-free, as the paper is): it is the vehicle's pose now in the frame it had at a
reference step it names, dead-reckoned from its wheel speed and gyro, with the covariance
of that estimate. The sender's odometry travels in every packet (docs/wire-format.md); the
vehicle's own odometry model is v2x.world.odometry (docs/world.md).

Two odometry readings of one vehicle with the same reference give its motion between
them (`Odometry.increment`). Their covariances are cumulative since the reference; for a
random walk with independent increments, the covariance of the motion between two
readings, in the reference frame, is the later one minus the earlier one, which
`increment` rotates into the earlier reading's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nope.pose import quaternion_from_yaw, quaternion_to_matrix

SE2_DIM = 3  # x, y, yaw


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """The angle in [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a * b: the pose b, given in a's frame, in the frame a is given in. [3] each."""
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array(
        [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2])]
    )


def inverse(a: np.ndarray) -> np.ndarray:
    """a^-1: the frame a is given in, seen from a. [3]"""
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], wrap_angle(-a[2])])


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a^-1 * b: pose b seen from pose a (both in one frame). [3]"""
    return compose(inverse(a), b)


def rotate_covariance(covariance: np.ndarray, yaw: float) -> np.ndarray:
    """A [3 x 3] (x, y, yaw) covariance expressed in a frame turned by -yaw: R^T C R."""
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rotation.T @ covariance @ rotation


def se2_from_pose(pose: np.ndarray) -> np.ndarray:
    """A [7] pose (tx, ty, tz, qw, qx, qy, qz) as planar (x, y, yaw); z and tilt dropped."""
    forward = quaternion_to_matrix(np.asarray(pose, dtype=np.float64)[3:7])[:2, 0]
    return np.array([pose[0], pose[1], np.arctan2(forward[1], forward[0])])


def pose_from_se2(planar: np.ndarray, z: float = 0.0) -> np.ndarray:
    """A planar (x, y, yaw) as a [7] pose on the plane at height z."""
    return np.concatenate([[planar[0], planar[1], z], quaternion_from_yaw(planar[2])])


@dataclass(frozen=True)
class Odometry:
    """A vehicle's pose at `step` in the frame it had at `reference_step`, from its own
    wheel speed and gyro, with the covariance of that estimate."""

    reference_step: int
    step: int
    pose: np.ndarray  # [3] x, y (m), yaw (rad)
    covariance: np.ndarray  # [3 x 3] of (x, y, yaw), in the reference frame

    def increment(self, later: Odometry) -> tuple[np.ndarray, np.ndarray]:
        """The motion from this reading to a later one of the same vehicle and reference:
        the later pose in this one's frame [3], and its covariance [3 x 3] in that frame."""
        if later.reference_step != self.reference_step:
            raise ValueError(
                f"odometry of reference steps {self.reference_step} and "
                f"{later.reference_step} cannot be compared"
            )
        grown = later.covariance - self.covariance
        # Cumulative covariances never shrink; rounding in the packet's float32 may make a
        # tiny negative eigenvalue, which would not be a covariance.
        values, vectors = np.linalg.eigh((grown + grown.T) / 2)
        grown = (vectors * np.maximum(values, 0.0)) @ vectors.T
        return between(self.pose, later.pose), rotate_covariance(grown, float(self.pose[2]))
