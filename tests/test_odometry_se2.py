"""Planar rigid motions and odometry increments (nope.odometry)."""

from __future__ import annotations

import numpy as np
import pytest

from nope.odometry import (
    Odometry,
    between,
    compose,
    inverse,
    pose_from_se2,
    se2_from_pose,
    wrap_angle,
)


def test_compose_inverse_and_between_agree():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = np.array([*rng.normal(0, 20, 2), rng.uniform(-np.pi, np.pi)])
        b = np.array([*rng.normal(0, 20, 2), rng.uniform(-np.pi, np.pi)])
        np.testing.assert_allclose(compose(a, inverse(a)), 0.0, atol=1e-9)
        np.testing.assert_allclose(compose(a, between(a, b)), b, atol=1e-9)
        np.testing.assert_allclose(se2_from_pose(pose_from_se2(a)), a, atol=1e-12)


def test_a_quarter_turn():
    ahead_then_left = compose(np.array([1.0, 0.0, np.pi / 2]), np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(ahead_then_left, [1.0, 1.0, np.pi / 2], atol=1e-12)
    assert wrap_angle(3 * np.pi) == pytest.approx(-np.pi)


def test_increment_between_two_readings():
    cov_a = np.diag([0.01, 0.01, 1e-4])
    cov_b = np.diag([0.05, 0.02, 4e-4])
    a = Odometry(0, 10, np.array([10.0, 0.0, np.pi / 2]), cov_a)
    b = Odometry(0, 20, np.array([10.0, 5.0, np.pi / 2]), cov_b)
    motion, covariance = a.increment(b)
    np.testing.assert_allclose(motion, [5.0, 0.0, 0.0], atol=1e-12)  # 5 m straight ahead
    # the growth (0.04, 0.01) in the reference frame is (0.01, 0.04) in a's turned frame
    np.testing.assert_allclose(np.diag(covariance), [0.01, 0.04, 3e-4], atol=1e-12)
    with pytest.raises(ValueError, match="reference steps"):
        a.increment(Odometry(5, 20, b.pose, cov_b))
