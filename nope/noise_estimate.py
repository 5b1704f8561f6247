"""A teammate's effective sensor noise, estimated online from the matches the ego verified.

A declaration can be absent, or wrong: a depth network's specification says 5 % while, in
this scene, its error is 10 %. The matcher then rejects true matches whose residuals are
larger than the declaration allows. But every verified match is a measurement of the
error: under the pose, its residual d = R s + t - e has covariance C_ego + R C_mate R^T
(nope.geometry). Split along the mate's viewing ray v = R u and across it, the mate's share
of the variance is (sigma_d r)^2 along and (sigma_b r)^2 across (r its range), and the
ego's own share is known. So each match gives one chi-square(1) sample of the depth error
and two of the bearing error, up to the unknown sigma. Each residual is held out: taken
under the pose fitted to the other matches, since a fit to all of them absorbs part of the
noise (`held_out_residuals`).

The scale is robust: sigma is the value at which the median of the normalized squared
residuals equals chi-square(1)'s median, 0.455. Look-alikes that slip through as matches
have residuals far out in the tail, and move a median little: a fifth of them moves sigma
by under 35 %, where a root mean square grows five-fold (tests/test_sensor_noise.py).
The residuals come from matches the gate admitted under the noise assumed then, so a too
small assumption truncates them and biases the first estimate low; using the estimate
widens the gate, and the loop settles near the true value (tests/test_emulate.py).

The ego keeps one `NoiseEstimator` per teammate (`NoiseEstimates`) and, once it has
`min_samples`, assumes the estimated depth error in place of the declared one when they
differ by more than `depth_tolerance` (a declaration within it is kept, so that it does not
jitter). The bearing error is estimated too, and reported, but not assumed: it is the less
observable of the two (`NoiseEstimator.effective`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from nope import geometry, gravity
from nope import geometry_kernels as kernels
from nope.graph import ObservationGraph
from nope.pose import quaternion_to_matrix
from nope.sensor_noise import (
    BEARING_SIGMA_DEG_RANGE,
    DEPTH_REL_SIGMA_RANGE,
    SensorNoise,
    with_noise,
)

CHI2_1_MEDIAN = 0.454936  # median of chi-square with one degree of freedom
MIN_MATCHES = 4  # a held-out residual needs a pose from 3 others (2 always agree)

default_conf = {
    "window": 1000,  # the newest depth samples per teammate the estimate uses (~70 pairs)
    # The estimate is used from this many depth samples on, about 20 verified pairs. The
    # median's sampling error alone would leave sigma within 7 % (1.17 / sqrt(n)), but the
    # teammate's share is what is left of the ego's own: on synthetic residuals, 150
    # samples still gave 0.036 for a true 0.05, and 1,500 gave 0.049.
    "min_samples": 300,
    # A declared depth error within this factor of the estimate is kept. In an emulation of
    # honest 5 % sensors the estimates came out at 0.038 to 0.045 (convoys, where the ego's
    # own error is half of what is measured); a 5 % declaration of a 10 % sensor is off by 2.
    "depth_tolerance": 1.5,
}


@dataclass
class ResidualSamples:
    """One pair's verified matches as noise samples: squared residual components and the
    variance of each that does not depend on the mate's unknown sigma."""

    along: np.ndarray  # [K] squared residual along the mate's viewing ray, m^2
    along_known: np.ndarray  # [K] its variance from the ego's noise and the floor, m^2
    across: np.ndarray  # [2K] squared residuals across the ray (two directions), m^2
    across_known: np.ndarray  # [2K]
    along_range: np.ndarray  # [K] the mate point's range, m
    across_range: np.ndarray  # [2K]


def held_out_residuals(
    ego: np.ndarray,
    mate: np.ndarray,
    ups: tuple[np.ndarray | None, np.ndarray | None],
    noise: tuple[dict, dict],
) -> np.ndarray:
    """Each match's residual [K x 3] (ego frame) under the pose fitted to the other matches.

    Residuals under a pose fitted to all of them are too small: the fit absorbs part of the
    noise, most of the depth error when both cameras look the same way and a translation
    along the rays explains it. In that geometry the ego's own share is most of the
    variance, so the teammate's remainder shrinks by far more than the fit absorbed. A
    left-out match's residual has the noise's variance plus the fit's own error there,
    about 1 / (K - 1) more. The fits are the matcher's maximum-likelihood planar refit
    (nope.geometry, "Refinement") under `noise`, the (ego's, mate's) nope.geometry settings,
    in the frames levelled by the declared ups."""
    if len(ego) == 0:
        return np.zeros((0, 3))
    ego_level, mate_level = gravity.levelling(ups[0]), gravity.levelling(ups[1])
    e, m = ego @ ego_level.T, mate @ mate_level.T
    alpha_e, beta_e, ray_e = geometry.PointNoise.of(e, noise[0]).arrays()
    alpha_m, beta_m, ray_m = geometry.PointNoise.of(m, noise[1]).arrays()
    fixed = kernels.planar_fixed(alpha_e + alpha_m, beta_e, ray_e)
    start_r, start_t = geometry.kabsch_yaw(m, e)
    residual = np.empty_like(e)
    for k in range(len(e)):
        weights = np.ones(len(e))
        weights[k] = 0.0
        r, t = kernels.refit_planar(weights, start_r, start_t, m, e, ray_m, beta_m, fixed, 4)
        residual[k] = (r @ m[k] + t - e[k]) @ ego_level  # back in the ego's own frame
    return residual


def residual_samples(
    ego_points: np.ndarray,
    mate_points: np.ndarray,
    pose: np.ndarray,
    ego_noise: SensorNoise | None,
    conf: dict | None = None,
    ups: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
    mate_noise: SensorNoise | None = None,
) -> ResidualSamples:
    """Samples of matched points [K x 3] (ego frame, mate frame) of a pair whose pose [7]
    was fitted to them: each match's held-out residual (`held_out_residuals`), split along
    and across the mate's rays under that pose. ego_noise is the ego's own sensor (None:
    nope.geometry's default); ups the declared up vectors; mate_noise what the ego assumes
    of the teammate (for the fits' weights). Fewer than MIN_MATCHES give none."""
    c = {**geometry.default_conf, **(conf or {})}
    ego = np.asarray(ego_points, np.float64).reshape(-1, 3)
    mate = np.asarray(mate_points, np.float64).reshape(-1, 3)
    if len(ego) < MIN_MATCHES:
        ego, mate = ego[:0], mate[:0]
    rotation = quaternion_to_matrix(np.asarray(pose[3:7], np.float64))
    mate_assumed = with_noise(c, mate_noise)
    residual = held_out_residuals(ego, mate, ups, (with_noise(c, ego_noise), mate_assumed))
    ranges = np.maximum(np.linalg.norm(mate, axis=1), 1e-6)
    along_dir = (mate / ranges[:, None]) @ rotation.T  # [K x 3] v = R u
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(up, along_dir)
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
    lift = np.cross(along_dir, side)  # [K x 3]: v, side, lift are orthonormal
    # The ego's own depth and bearing error, without the matcher's floor: the floor is a
    # margin for what the model leaves out, and what it leaves out is what is estimated.
    ego_conf = {**with_noise(c, ego_noise), "noise_floor_m": 0.0}
    ego_cov = geometry.PointNoise.of(ego, ego_conf).covariance()  # [K x 3 x 3]

    def known(direction: np.ndarray) -> np.ndarray:
        return np.einsum("ki,kij,kj->k", direction, ego_cov, direction)

    def squared(direction: np.ndarray) -> np.ndarray:
        return np.einsum("ki,ki->k", residual, direction) ** 2

    return ResidualSamples(
        along=squared(along_dir),
        along_known=known(along_dir),
        across=np.concatenate([squared(side), squared(lift)]),
        across_known=np.concatenate([known(side), known(lift)]),
        along_range=ranges,
        across_range=np.concatenate([ranges, ranges]),
    )


def warm() -> None:
    """Load (or, after an install, compile) the refit's kernels for the arrays this module
    gives them, which differ from the matcher's: a process calls it before its real time
    starts, so that its first verified pair does not stall it (an ego skipped 30 pairs)."""
    mate = np.array([[10.0, 0.0, 1.0], [12.0, 5.0, 1.0], [20.0, -4.0, 1.5], [15.0, 2.0, 0.5]])
    residual_samples(mate + [1.0, 0.5, 0.0], mate, np.array([1.0, 0.5, 0, 1, 0, 0, 0]), None)


def robust_sigma(
    squared: np.ndarray, known: np.ndarray, scale: np.ndarray, bounds: tuple[float, float]
) -> float:
    """The sigma in `bounds` at which median(squared / (known + (sigma scale)^2)) is
    chi-square(1)'s median; squared, known and scale [K]. Bisection in log sigma: the
    median falls as sigma grows."""

    def median_at(sigma: float) -> float:
        return float(np.median(squared / (known + (sigma * scale) ** 2)))

    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    if median_at(bounds[0]) <= CHI2_1_MEDIAN:
        return bounds[0]  # the ego's own noise and the floor explain the residuals already
    if median_at(bounds[1]) >= CHI2_1_MEDIAN:
        return bounds[1]
    for _ in range(40):  # 2^-40 of the log range: far below any meaningful digit
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if median_at(float(np.exp(mid))) > CHI2_1_MEDIAN else (lo, mid)
    return float(np.exp(0.5 * (lo + hi)))


class NoiseEstimator:
    """One teammate's noise estimate over its newest verified residuals."""

    def __init__(self, conf: dict | None = None):
        self.conf = {**default_conf, **(conf or {})}
        window = int(self.conf["window"])
        self._along: deque[tuple[float, float, float]] = deque(maxlen=window)
        self._across: deque[tuple[float, float, float]] = deque(maxlen=2 * window)
        # estimate() of the samples as they are: a bisection over a window of medians,
        # which the ego would otherwise repeat for every packet of the teammate
        self._estimate: SensorNoise | None = None

    def add(self, samples: ResidualSamples) -> None:
        self._along.extend(zip(samples.along, samples.along_known, samples.along_range))
        self._across.extend(zip(samples.across, samples.across_known, samples.across_range))
        self._estimate = None

    @property
    def num_samples(self) -> int:
        return len(self._along)

    def estimate(self) -> SensorNoise | None:
        """The robust estimate, or None before `min_samples` depth samples."""
        if self.num_samples < int(self.conf["min_samples"]):
            return None
        if self._estimate is None:
            along, across = np.array(self._along), np.array(self._across)
            depth = robust_sigma(along[:, 0], along[:, 1], along[:, 2], DEPTH_REL_SIGMA_RANGE)
            low, high = np.radians(BEARING_SIGMA_DEG_RANGE)
            bearing = robust_sigma(across[:, 0], across[:, 1], across[:, 2], (low, high))
            self._estimate = SensorNoise(depth, float(np.degrees(bearing)))
        return self._estimate

    def effective(self, declared: SensorNoise | None) -> SensorNoise | None:
        """What the ego should assume: the declaration while its depth error agrees with
        the estimate (or there is no estimate yet), else the estimated depth error with the
        declared bearing error (nope.geometry's default when nothing is declared).

        The bearing estimate is not assumed: the held-out fits' own yaw error and the ego's
        depth error leaking across the teammate's rays bias it upward. In an emulation of
        honest sensors (0.3 degrees) it came out at 0.50 to 0.55."""
        estimate = self.estimate()
        if estimate is None:
            return declared
        tolerance = float(self.conf["depth_tolerance"])
        if declared is not None:
            ratio = declared.depth_rel_sigma / estimate.depth_rel_sigma
            if 1 / tolerance <= ratio <= tolerance:
                return declared
        if declared is None:
            return SensorNoise(estimate.depth_rel_sigma, geometry.default_conf["bearing_sigma_deg"])
        return SensorNoise(estimate.depth_rel_sigma, declared.bearing_sigma_deg)


class NoiseEstimates:
    """The ego's estimators, one per teammate id."""

    def __init__(self, conf: dict | None = None):
        self.conf = conf
        self.by_teammate: dict[Hashable, NoiseEstimator] = {}

    def add(self, teammate: Hashable, samples: ResidualSamples) -> None:
        if teammate not in self.by_teammate:
            self.by_teammate[teammate] = NoiseEstimator(self.conf)
        self.by_teammate[teammate].add(samples)

    def learn(self, teammate: Hashable, ego: ObservationGraph, mate: ObservationGraph, prediction):
        """Add a decided pair's matches when they are verified: the pair overlaps and its
        pose is the geometric fit of those matches (a nope.predict.PairPrediction, or
        anything with its matches, overlap, pose and pose_source)."""
        if not (prediction.overlap and prediction.pose_source == "geometric"):
            return
        matches = np.asarray(prediction.matches)
        ego_points, mate_points = ego.positions[matches[:, 0]], mate.positions[matches[:, 1]]
        samples = residual_samples(
            ego_points, mate_points, prediction.pose, ego.noise, ups=(ego.up, mate.up),
            mate_noise=mate.noise,
        )  # fmt: skip
        self.add(teammate, samples)

    def samples(self, teammate: Hashable) -> int:
        """The depth samples the teammate's estimate holds (0 before its first)."""
        estimator = self.by_teammate.get(teammate)
        return 0 if estimator is None else estimator.num_samples

    def effective(self, teammate: Hashable, declared: SensorNoise | None) -> SensorNoise | None:
        estimator = self.by_teammate.get(teammate)
        return declared if estimator is None else estimator.effective(declared)
