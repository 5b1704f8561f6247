"""A vehicle's motion between two steps, as the tracker's links take it: measured or guessed.

**Measured.** Two odometry readings of one reference give the motion between them, and the
odometer's noise model (nope.odometry.OdometryNoise, what a receiver assumes of every
vehicle) gives its covariance. That model has two kinds of error. White noise (the wheel's
distance noise, the gyro's rate noise) is independent from one interval to the next, as a
chain of between-factors assumes. The wheel's scale error and the gyro's bias are constant
for a run: over n intervals of t seconds their effect grows as (n t)^2, not as n t^2,
which a chain of independent links would understate by a factor of n. The tracker does
not estimate these constants; instead each link carries their variance spread over a
horizon H (`bias_horizon_s`): scaled by H / t for a link of t < H seconds, so that a chain
of links spanning H accumulates exactly their effect over H. A shorter chain is given more
than the truth (by up to sqrt(H / t) in sigma), a longer one less (by sqrt(T / H) after
T seconds).

**Guessed.** A motion no odometry gives (a packet without odometry, a change of the
odometry's reference between two packets, the time after the newest packet) is the last
known twist held for the time, with a sigma that grows as 0.5 a t^2 for an unknown
acceleration a; before any twist is known, standing still with an unknown speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from nope.odometry import MIN_SIGMA_M, MIN_SIGMA_RAD, Odometry, OdometryNoise, between
from nope.tracking.config import TrackerConfig
from nope.tracking.se2 import symmetric, tangent_covariance, to_pose2


def odometry_covariance(
    motion: np.ndarray, seconds: float, noise: OdometryNoise, bias_horizon_s: float
) -> np.ndarray:
    """The component covariance [3 x 3] of a measured motion [3] that took `seconds`, with
    the constant errors' share spread over `bias_horizon_s` (see the module's docstring)."""
    spread = max(1.0, bias_horizon_s / seconds) if seconds > 0 else 1.0
    return symmetric(noise.increment_covariance(motion, seconds, constant_weight=spread))


def measured_motion(
    start: Odometry, end: Odometry, conf: TrackerConfig
) -> tuple[gtsam.Pose2, np.ndarray]:
    """The motion from reading `start` to a later `end` of the same reference, and its
    tangent covariance."""
    if start.reference_step != end.reference_step:
        raise ValueError("readings of different references give no motion")
    motion = between(start.pose, end.pose)
    seconds = (end.step - start.step) * conf.step_seconds
    covariance = odometry_covariance(motion, seconds, conf.odometry_noise, conf.bias_horizon_s)
    return to_pose2(motion), tangent_covariance(covariance, float(motion[2]))


@dataclass(frozen=True)
class Twist:
    """A vehicle's speed and turn rate from a measured motion: (forward, left in m/s, turn
    in rad/s), and the tangent covariance of a motion of one second at that twist."""

    value: np.ndarray  # [3]
    covariance: np.ndarray  # [3 x 3]

    @classmethod
    def of(cls, motion: gtsam.Pose2, covariance: np.ndarray, seconds: float) -> Twist:
        """The twist that makes `motion` (tangent `covariance`) in `seconds`."""
        return cls(gtsam.Pose2.Logmap(motion) / seconds, covariance / seconds**2)


def guessed_motion(
    twist: Twist | None, seconds: float, conf: TrackerConfig
) -> tuple[gtsam.Pose2, np.ndarray]:
    """The motion over `seconds` with `twist` held, or standing still when it is None, and
    its tangent covariance: the twist's own uncertainty over the time, plus 0.5 a t^2 of an
    unknown acceleration (and, without a twist, an unknown speed and turn rate)."""
    t = abs(seconds)
    position = 0.5 * conf.accel_sigma * t * t
    yaw = 0.5 * conf.yaw_accel_sigma * t * t
    if twist is None:
        position += conf.unknown_speed_sigma * t
        yaw += conf.unknown_yaw_rate_sigma * t
        held, of_twist = np.zeros(3), np.zeros((3, 3))
    else:
        held, of_twist = twist.value, twist.covariance * t * t
    motion = gtsam.Pose2.Expmap(held * seconds)
    position, yaw = max(position, MIN_SIGMA_M), max(yaw, MIN_SIGMA_RAD)
    return motion, symmetric(of_twist + np.diag([position**2, position**2, yaw**2]))
