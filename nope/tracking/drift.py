"""The odometers' constant errors, seen through a track's own fixes: its drift.

Both vehicles' odometers err by constants for a run, a wheel scale and a gyro bias
(nope.tracking.motion). A track that odometry alone carries therefore drifts at a nearly
constant rate: in the teammate's frame, its own scale and bias errors, plus the ego's seen
from the teammate (at 100 m from the ego, a gyro bias of 0.02 deg/s moves it 3.5 cm
sideways every second). While fixes come in they hold the track; once the views stop
overlapping, this drift is what moves it past 2 m.

The fixes of the last `drift_window_s` show the rate. Every accepted matcher fix k gives
the teammate's pose F_k in the frame of the ego's dead reckoning (what the track's fix
factor holds), and the teammate's odometry gives its motion M_k since the oldest of those
fixes, F_0. If F_0 itself is off by c, the fixes follow F_k = F_0 Exp(c) M_k Exp(beta t_k),
so to first order the residual r_k = Log((F_0 M_k)^-1 F_k) = Ad(M_k^-1) c + beta t_k:
beta is the drift (x, y, yaw per second, in the teammate's frame). c matters: the oldest
fix's yaw error turns every later motion, and would otherwise pass for a sideways drift.

Weighted least squares over the fixes (each under its own covariance) gives c, beta and
beta's covariance, with a zero-mean prior on beta from the odometers' own noise model
(`drift_prior`): both wheel scales at the teammate's speed along the track, the ego's gyro
bias at the teammate's distance across it, both gyros' biases in yaw. Fixes more than
`drift_outlier_sigmas` off the fit are dropped and the fit repeated until the set holds,
so that one wrong fix does not tilt it; when the fixes scatter more than their
covariances say, their information is divided by the fit's reduced chi^2 before the last
fit, so that the prior holds more. Only a confirmed track's fixes count: a tentative
track's may still be look-alikes. A coasting track then moves each of its teammate's
measured motions by Exp(beta t).

What it assumes: that the vehicles' speeds and their relative pose change slowly. The
teammate's own errors are constant in its frame when its speed is, but the ego's, seen from
the teammate, turn with the relative heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from nope.odometry import Odometry, OdometryNoise
from nope.tracking.se2 import (
    adjoint_of_inverse_rows,
    between_rows,
    compose_rows,
    from_pose2,
    logmap_rows,
)


@dataclass(frozen=True)
class FixRecord:
    """An accepted matcher fix, as the drift needs it."""

    step: int
    mean: gtsam.Pose2  # F_k: the teammate in the frame of the ego's dead reckoning
    covariance: np.ndarray  # [3 x 3] its tangent covariance
    reading: Odometry  # the teammate's odometry of the step
    distance: float  # m, from the ego to the teammate (the fix's own translation)


@dataclass(frozen=True)
class Drift:
    """The track's drift: a twist (x, y in m/s, yaw in rad/s, in the teammate's frame)."""

    twist: np.ndarray  # [3]
    variance: np.ndarray  # [3], of each component

    def motion(self, seconds: float) -> gtsam.Pose2:
        """What the drift adds to a measured motion of `seconds`."""
        return gtsam.Pose2.Expmap(self.twist * seconds)


def design_matrices(seconds: np.ndarray, adjoints: np.ndarray) -> np.ndarray:
    """[K x 3 x 6]: the residuals' derivatives by (c, beta)."""
    return np.concatenate([adjoints, seconds[:, None, None] * np.eye(3)], axis=2)


def fit_drift(
    seconds: np.ndarray,
    adjoints: np.ndarray,
    residuals: np.ndarray,
    information: np.ndarray,
    prior_sigma: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least squares for (c, beta) in r_k = Ad_k c + beta t_k.

    seconds [K], adjoints Ad(M_k^-1) [K x 3 x 3], residuals [K x 3], information (inverse
    covariances) [K x 3 x 3], prior_sigma [3] on beta. Returns beta [3], its covariance
    [3 x 3], and the whole solution (c, beta) [6]."""
    design = design_matrices(seconds, adjoints)
    normal = np.einsum("kai,kab,kbj->ij", design, information, design)
    normal[3:, 3:] += np.diag(1.0 / prior_sigma**2)
    rhs = np.einsum("kai,kab,kb->i", design, information, residuals)
    covariance = np.linalg.inv(normal)
    solution = covariance @ rhs
    return solution[3:], covariance[3:, 3:], solution


def misfits(
    seconds: np.ndarray,
    adjoints: np.ndarray,
    residuals: np.ndarray,
    information: np.ndarray,
    solution: np.ndarray,
) -> np.ndarray:
    """Each fix's squared Mahalanobis distance from the fit [K]."""
    misfit = residuals - design_matrices(seconds, adjoints) @ solution
    return np.einsum("ka,kab,kb->k", misfit, information, misfit)


def drift_prior(noise: OdometryNoise, speed: float, distance: float, floor: float) -> np.ndarray:
    """The prior sigmas [3] of a drift (x, y in m/s, yaw in rad/s) between two vehicles
    with the odometers of `noise`, the teammate at `speed` (m/s) and `distance` (m) from
    the ego: along the track both wheel scales, across it the ego's gyro bias at that
    distance and a wheel scale, in yaw both gyros' biases."""
    bias = math.radians(noise.gyro_bias_sigma_deg_s)
    along = math.sqrt(2.0) * noise.wheel_scale_sigma * speed
    across = math.hypot(bias * distance, noise.wheel_scale_sigma * speed)
    return np.array([max(along, floor), max(across, floor), math.sqrt(2.0) * bias])


OUTLIER_ROUNDS = 4  # fits at most: dropping the fixes off the fit, until the set holds


def estimate_drift(
    fixes: list[FixRecord],
    noise: OdometryNoise,
    min_fixes: int,
    min_span_steps: int,
    outlier_sigmas: float,
    step_seconds: float,
    prior_floor: float,
) -> Drift | None:
    """The drift from a track's accepted fixes, oldest first (those of the newest fix's
    odometry reference); None with fewer than `min_fixes` spanning `min_span_steps`."""
    reference = fixes[-1].reading.reference_step if fixes else None
    usable = [f for f in fixes if f.reading.reference_step == reference]
    if len(usable) < min_fixes or usable[-1].step - usable[0].step < min_span_steps:
        return None
    first, last = usable[0], usable[-1]
    # every fix at once: M_k, r_k = Log((F_0 M_k)^-1 F_k), Ad(M_k^-1), its information
    motions = between_rows(first.reading.pose, np.array([f.reading.pose for f in usable]))
    span_s = (last.step - first.step) * step_seconds
    speed = float(np.hypot(*motions[-1, :2])) / span_s
    distance = float(np.median([f.distance for f in usable]))
    prior_sigma = drift_prior(noise, speed, distance, prior_floor)
    means = np.array([from_pose2(f.mean) for f in usable])
    predicted = compose_rows(np.broadcast_to(means[0], means.shape), motions)  # F_0 M_k
    residuals = logmap_rows(between_rows(predicted, means))
    information = np.linalg.inv(np.array([f.covariance for f in usable]))
    seconds = np.array([f.step - first.step for f in usable]) * step_seconds
    arrays = [seconds, adjoint_of_inverse_rows(motions), residuals, information]
    inliers = np.ones(len(usable), bool)
    for _ in range(OUTLIER_ROUNDS):
        twist, covariance, solution = fit_drift(*(x[inliers] for x in arrays), prior_sigma)
        kept = misfits(*arrays, solution) <= outlier_sigmas**2
        if kept.sum() < min_fixes or np.array_equal(kept, inliers):
            break
        inliers = kept
    # Fixes that scatter more than their covariances say weigh less against the prior:
    # their information is divided by the fit's reduced chi^2 (6 unknowns), when above 1.
    seconds, adjoints, residuals, information = (x[inliers] for x in arrays)
    chi2 = misfits(seconds, adjoints, residuals, information, solution).sum()
    scatter = chi2 / max(3 * len(seconds) - 6, 1)
    if scatter > 1.0:
        twist, covariance, _ = fit_drift(
            seconds, adjoints, residuals, information / scatter, prior_sigma
        )
    return Drift(twist, np.diag(covariance).copy())
