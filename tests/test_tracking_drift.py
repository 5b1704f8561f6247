"""A coasting track's drift (nope.tracking.drift): the odometers' constant errors, seen
through the track's own fixes."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from test_tracking import make_drive, position_error, run

from nope.odometry import Odometry, compose
from nope.tracking import Tracker, TrackerConfig
from nope.tracking.drift import FixRecord, estimate_drift

STEP_S = 0.1
CONF = TrackerConfig()
FIX_SIGMAS = np.array([0.1, 0.1, np.radians(0.3)])


def fixes_with_drift(
    drift: np.ndarray, anchor_error: np.ndarray, steps: int, seed: int
) -> list[FixRecord]:
    """A teammate driving at 10 m/s, turning gently, whose odometry is exact; its fixes
    follow F_k = F_0 Exp(anchor_error) M_k Exp(drift t_k), with noise of FIX_SIGMAS, and
    the oldest one is off by anchor_error."""
    rng = np.random.default_rng(seed)
    start = gtsam.Pose2(30.0, 5.0, 0.2)
    pose, records = np.zeros(3), []
    for k in range(steps):
        if k:
            pose = compose(pose, np.array([1.0, 0.0, 0.002]))
        reading = Odometry(0, k, pose.copy(), np.zeros((3, 3)))
        motion = gtsam.Pose2(*pose)
        truth = start.compose(motion).compose(gtsam.Pose2.Expmap(drift * k * STEP_S))
        error = anchor_error if k == 0 else rng.normal(0.0, FIX_SIGMAS)
        mean = truth.compose(gtsam.Pose2.Expmap(error))
        distance = float(np.hypot(*truth.translation()))
        records.append(FixRecord(k, mean, np.diag(FIX_SIGMAS**2), reading, distance))
    return records


def drift_of(records: list[FixRecord]):
    c = CONF
    return estimate_drift(
        records, c.odometry_noise, c.drift_min_fixes, 20, c.drift_outlier_sigmas, STEP_S, 0.01
    )


def test_the_drift_of_known_fixes_is_recovered_within_its_sigma():
    drift = np.array([0.15, -0.04, np.radians(0.03)])
    for seed in range(5):
        # the oldest fix 0.5 deg off in yaw: a sideways drift of 9 cm/s if taken as truth
        found = drift_of(fixes_with_drift(drift, np.array([0.0, 0.0, np.radians(0.5)]), 60, seed))
        sigma = np.sqrt(found.variance)
        assert np.all(np.abs(found.twist - drift) < 3.5 * sigma), (found.twist, drift, sigma)
        assert sigma[0] < 0.03 and sigma[2] < np.radians(0.05)


def test_one_wrong_fix_does_not_tilt_the_drift():
    drift = np.array([0.15, 0.0, 0.0])
    records = fixes_with_drift(drift, np.zeros(3), 60, seed=1)
    without_it = drift_of(records[:45] + records[46:])
    wrong = records[45]  # a look-alike alignment 8 m to the side
    off = wrong.mean.compose(gtsam.Pose2(0.0, 8.0, 0.0))
    records[45] = FixRecord(wrong.step, off, wrong.covariance, wrong.reading, wrong.distance)
    # the fit drops it; it moves only the median distance that the prior takes
    assert drift_of(records).twist == pytest.approx(without_it.twist, abs=1e-5)


def test_too_few_fixes_or_too_short_a_span_give_no_drift():
    records = fixes_with_drift(np.zeros(3), np.zeros(3), 60, seed=2)
    assert drift_of(records[:9]) is None  # fewer than drift_min_fixes
    assert drift_of(records[:15]) is None  # 1.4 s, under the 2 s span
    assert drift_of([]) is None
    assert drift_of(records[:21]) is not None


def test_a_long_coast_with_its_drift_stays_closer_to_the_truth():
    # 9 s of fixes, then 20 s with odometry alone: both odometers' constant errors
    # (drawn per drive, as the world draws them) carry the track away.
    fixes_until, steps = 90, 290
    errors = {True: [], False: []}
    for seed in range(8):
        drive = make_drive(seed, steps=steps)
        for on in (True, False):
            tracker = Tracker(TrackerConfig(estimate_drift=on))
            _, estimates, _ = run(drive, tracker=tracker, fixes=lambda s: s < fixes_until)
            last = estimates[steps - 1]
            assert last.confident
            errors[on].append(position_error(last, drive.truth(steps - 1)))
    with_drift, without = np.mean(errors[True]), np.mean(errors[False])
    assert with_drift < 0.6 * without, (errors[True], errors[False])
    assert with_drift < 1.2


def test_a_short_coast_gets_no_drift():
    # A packet's latency makes a track coast for a few frames; only a coast longer than
    # drift_after_s gets a drift, so links never depend on the order packets came in.
    drive = make_drive(seed=3, steps=60)

    def poses(estimate_drift: bool, gap: range) -> np.ndarray:
        tracker = Tracker(TrackerConfig(estimate_drift=estimate_drift))
        _, estimates, _ = run(drive, tracker=tracker, fixes=lambda s: s not in gap)
        return np.array([estimates[s].pose for s in range(drive.steps)])

    short, long = range(40, 47), range(40, 60)  # 0.7 s and 2 s without a fix
    np.testing.assert_array_equal(poses(True, short), poses(False, short))
    assert np.abs(poses(True, long) - poses(False, long)).max() > 1e-3
