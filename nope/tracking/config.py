"""The tracker's settings, in one place, with the reason for every default."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from nope.odometry import OdometryNoise

ROBUST_LOSSES = ("huber", "cauchy", "none")


@dataclass(frozen=True)
class TrackerConfig:
    """Every setting of nope.tracking. Times are in seconds; the tracker turns them into
    steps with `step_seconds`."""

    step_seconds: float = 0.1  # one world step: the vehicles capture at 10 Hz

    # The factor graph
    window_s: float = 3.0  # fixed lag: older variables are marginalized into a prior
    relinearize_threshold: float = 0.01  # iSAM2: relinearize a variable that moved this much
    relinearize_skip: int = 1  # iSAM2: consider relinearizing at every update

    # Fixes (the geometric matcher's relative poses)
    robust_loss: str = "huber"  # "huber", "cauchy" or "none" (plain Gaussian)
    # In sigmas of the fix's own covariance (the whole 3-vector's Mahalanobis norm):
    # sqrt(7.81), chi^2 with 3 dof at 95 %, so a consistent fix counts in full.
    robust_threshold: float = 2.8
    # A fix is consistent with the track when its innovation's squared Mahalanobis distance
    # (prediction and fix covariances summed) is below this: chi^2, 3 dof, 99 %.
    gate_chi2: float = 11.34
    fix_covariance_scale: float = 1.0  # multiplies every fix's covariance (1: as given)

    # Starting and confirming
    # Consistent fixes that confirm a tentative track, or one fix with this many inliers.
    # Look-alike alignments repeat over a few frames (parked cars in a row), so three
    # fixes confirm too easily. Chosen with only confirmed tracks giving poses, on the 300
    # training tracks of tracks8080 and a validation set of 300 tracks of seed 4242 (never
    # the test splits the docs report); false-track rate, overlap accuracy and pose
    # availability, train / validation:
    #   3 fixes or 8 inliers, sigma 5 m:  1.21 / 2.80 %, 0.870 / 0.883, 0.955 / 0.932
    #   4 fixes or 8 inliers, sigma 3 m:  0.08 / 1.16 %, 0.862 / 0.875, 0.975 / 0.952
    #   5 fixes or 8 inliers, sigma 3 m:  0.04 / 0.37 %, 0.858 / 0.874, 0.978 / 0.963
    #   5 fixes or 12 inliers, sigma 3 m: 0.00 / 0.21 %, 0.856 / 0.874, 0.980 / 0.968
    confirm_fixes: int = 5
    confirm_inliers: int = 12
    tentative_timeout_s: float = 1.0  # a tentative track without a new fix for this long ends
    # A tentative track that rejects this many fixes in a row, with none accepted between,
    # was wrong: it ends and the latest fix starts a new one. A confident one gives way to
    # its challenger (nope.tracking.track, "Challenge"). Rejections count in a row only
    # within the window of each other: while a confident track coasts, look-alike fixes
    # trickle in, and before the window five of them spread over 10 s ended a right track
    # in an emulation of 8 vehicles. On the 300 training tracks of tracks8080 and the
    # validation set of seed 4242 (train / validation), against the earlier rule (any five
    # rejections in a row end any track):
    #   pose availability 0.989 / 0.974 instead of 0.979 / 0.967
    #   overlap accuracy 0.885 / 0.900, NDA 0.979 / 0.978, as before
    #   the same false-track rates (0.04 / 0.21 %)
    # Without a window, and for confident tracks only the challenger's confirmation: 0.994
    # / 0.982, but in `v2x bench team` at 16 vehicles a false-pose rate of 0.61 % instead
    # of 0.15 % (wrong tracks held on longer; the team's bound on a pose's sigma was 3 m).
    max_rejections_in_row: int = 5
    rejection_window_s: float = 1.0  # ... each within this of the one before

    # Coasting and dropping
    coast_after_s: float = 0.25  # a confirmed track without an accepted fix this long coasts
    max_packet_gap_s: float = 1.5  # a track without a packet for this long ends (silent)
    # ... or whose position sigma (largest axis) exceeds this: 3 m (above; with 5 fixes,
    # 2 m gave the same false-track rate on validation and lower overlap accuracy).
    max_position_sigma_m: float = 3.0
    max_yaw_sigma_deg: float = 15.0  # ... or whose yaw sigma exceeds this
    # The position bound for a tentative track. A fix of three or four distant objects can
    # be less certain than 3 m, and several of them, fused, are not; at 3 m such a track
    # ended at its first frame. With the decisions of nope.tracking.decisions, on the 300
    # training tracks of tracks8080 and the validation set of seed 4242 (train / val):
    #   3 m:  overlap accuracy 0.881 / 0.892, pose availability 0.980 / 0.968
    #   6 m:  overlap accuracy 0.885 / 0.900, pose availability 0.979 / 0.967
    #   10 m: overlap accuracy 0.887 / 0.900, pose availability 0.976 / 0.966
    # with the same NDA (0.978) and false-track rates (0.04 / 0.21 %). A yaw bound of 30
    # deg instead of 15 changed nothing.
    tentative_max_position_sigma_m: float = 6.0

    # Odometry: what the tracker assumes of every vehicle's odometer (the world's model),
    # and the horizon over which its constant errors (wheel scale, gyro bias) are spread
    # on the links (nope.tracking.motion): a 3 s coast gets their full effect.
    odometry_noise: OdometryNoise = OdometryNoise()
    bias_horizon_s: float = 3.0
    # Their effect as a coasting track's drift (nope.tracking.drift), from the accepted
    # fixes of the last drift_window_s: at least drift_min_fixes over drift_min_span_s.
    estimate_drift: bool = True
    drift_window_s: float = 20.0
    drift_min_fixes: int = 10
    drift_min_span_s: float = 2.0
    drift_after_s: float = 1.0  # a coast this long gets its drift (not one of latency)
    # The drift's prior comes from odometry_noise (nope.tracking.drift.drift_prior), never
    # below this in m/s: a vehicle standing still has no scale error to show.
    drift_prior_floor_m_s: float = 0.01
    drift_outlier_sigmas: float = 4.0  # a fix this far off the fit (chi^2 16, 3 dof, 99.9 %)

    # Motion no odometry gives (a packet without odometry, a change of the odometry's
    # reference, and the time after the newest packet): the last speed and turn held.
    accel_sigma: float = 3.0  # m/s^2, the unknown acceleration: 0.5 a t^2 of position
    yaw_accel_sigma: float = 0.5  # rad/s^2, the same for the turn rate
    unknown_speed_sigma: float = 10.0  # m/s, before the teammate's speed is known
    unknown_yaw_rate_sigma: float = 0.5  # rad/s, before its turn rate is known

    def __post_init__(self) -> None:
        if self.robust_loss not in ROBUST_LOSSES:
            raise ValueError(
                f"robust_loss must be one of {ROBUST_LOSSES}, got {self.robust_loss!r}"
            )
        for field in fields(self):
            value = getattr(self, field.name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if number and not value > 0:
                raise ValueError(f"{field.name} must be > 0, got {value}")
        if self.confirm_fixes < 1 or self.confirm_inliers < 1 or self.relinearize_skip < 1:
            raise ValueError("confirm_fixes, confirm_inliers and relinearize_skip must be >= 1")

    def steps(self, seconds: float) -> int:
        """Whole steps in `seconds` (rounded; a bound given in seconds is at least a step)."""
        if math.isinf(seconds):
            return 2**62
        return max(1, round(seconds / self.step_seconds))

    @property
    def window_steps(self) -> int:
        return self.steps(self.window_s)
