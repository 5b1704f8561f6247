"""A vehicle's own motion (odometry) and the planar rigid motions it is made of.

The world is planar: a vehicle's pose is SE(2), (x ahead, y left, yaw), with x and y in
metres and yaw in radians about +z. Odometry is never a global pose (the project is
GNSS-free, as the paper is): it is the vehicle's pose now in the frame it had at a
reference step it names, dead-reckoned from its wheel speed and gyro, with the covariance
of that estimate. The sender's odometry travels in every packet (docs/wire-format.md); the
vehicle's own odometry model is v2x.world.odometry (docs/world.md).

Two odometry readings of one vehicle with the same reference give its motion between
them (`Odometry.increment`). Their covariances are cumulative since the reference, and the
difference of two of them is not the covariance of the motion between them: a scale error
and a gyro bias that stay constant for a run make the errors of successive steps
correlated, so the motion over 0.1 s is known far better than the difference says in some
directions and worse in others. `increment` therefore gives the motion's covariance from
the odometer's noise model (`OdometryNoise`, the defaults of v2x.world's OdometryConfig):
along the track the scale error and the distance noise, across it and in yaw the gyro's
bias and noise over the interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nope.pose import quaternion_from_yaw, quaternion_to_matrix

SE2_DIM = 3  # x, y, yaw
STEP_HZ = 10.0  # world steps per second
# The smallest standard deviations an increment is given, so that a vehicle standing still
# (no distance, hence no distance error) still has an invertible covariance.
MIN_SIGMA_M = 1e-3
MIN_SIGMA_RAD = 1e-5


@dataclass(frozen=True)
class OdometryNoise:
    """A wheel-speed odometer and a yaw-rate gyro after calibration (docs/world.md,
    Odometry): the noise the world simulates, and what a receiver assumes of a sender."""

    # wheel-speed distance: a scale error drawn once per vehicle (tyre radius, pressure,
    # load), then white noise whose variance grows with the distance travelled
    wheel_scale_sigma: float = 0.01  # 1 sigma, share of distance
    wheel_noise_m_per_sqrt_m: float = 0.01  # white noise: sigma = this x sqrt(distance in m)
    # gyro: a yaw-rate bias drawn once per vehicle (what calibration leaves), white noise
    gyro_bias_sigma_deg_s: float = 0.02  # 1 sigma
    gyro_noise_deg_s_per_sqrt_hz: float = 0.008  # rate noise density

    def increment_covariance(
        self, motion: np.ndarray, seconds: float, constant_weight: float = 1.0
    ) -> np.ndarray:
        """[3 x 3] covariance of a measured motion [3] (in the frame it started from) that
        took `seconds`: along the track the scale error and the distance noise; in yaw the
        gyro's bias and noise over the interval; across the track the yaw error's effect
        on the way (the midpoint rule's half of it), correlated with the yaw error.
        `constant_weight` scales the variance of the constant errors (the scale error and
        the gyro's bias) against the white noise: nope.tracking.motion spreads them."""
        distance = math.hypot(float(motion[0]), float(motion[1]))
        along = constant_weight * (self.wheel_scale_sigma * distance) ** 2
        along += self.wheel_noise_m_per_sqrt_m**2 * distance
        bias, noise = (
            math.radians(self.gyro_bias_sigma_deg_s),
            math.radians(self.gyro_noise_deg_s_per_sqrt_hz),
        )
        yaw = constant_weight * (bias * seconds) ** 2 + noise**2 * seconds
        local = np.array(
            [
                [along + MIN_SIGMA_M**2, 0.0, 0.0],
                [0.0, distance**2 / 4 * yaw + MIN_SIGMA_M**2, distance / 2 * yaw],
                [0.0, distance / 2 * yaw, yaw + MIN_SIGMA_RAD**2],
            ]
        )
        heading = math.atan2(float(motion[1]), float(motion[0])) if distance > 0 else 0.0
        return rotate_covariance(local, -heading)  # (along, across) onto (x, y)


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

    def increment(
        self, later: Odometry, noise: OdometryNoise | None = None, hz: float = STEP_HZ
    ) -> tuple[np.ndarray, np.ndarray]:
        """The motion from this reading to a later one of the same vehicle and reference:
        the later pose in this one's frame [3], and its covariance [3 x 3] in that frame
        from the odometer's noise model (steps at `hz` give the interval's length)."""
        if later.reference_step != self.reference_step:
            raise ValueError(
                f"odometry of reference steps {self.reference_step} and "
                f"{later.reference_step} cannot be compared"
            )
        motion = between(self.pose, later.pose)
        seconds = abs(later.step - self.step) / hz
        return motion, (noise or OdometryNoise()).increment_covariance(motion, seconds)
