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


def test_increment_covariance_follows_the_noise_model():
    from nope.odometry import MIN_SIGMA_M, OdometryNoise

    noise = OdometryNoise()
    zero = np.zeros((3, 3))
    a = Odometry(0, 10, np.array([10.0, 0.0, np.pi / 2]), zero)
    b = Odometry(0, 20, np.array([10.0, 5.0, np.pi / 2]), zero)  # 1 s, 5 m straight ahead
    motion, covariance = a.increment(b)
    np.testing.assert_allclose(motion, [5.0, 0.0, 0.0], atol=1e-12)
    along = (noise.wheel_scale_sigma * 5) ** 2 + noise.wheel_noise_m_per_sqrt_m**2 * 5
    yaw = (
        np.radians(noise.gyro_bias_sigma_deg_s) ** 2
        + np.radians(noise.gyro_noise_deg_s_per_sqrt_hz) ** 2
    )
    assert covariance[0, 0] == pytest.approx(along, rel=1e-3)
    assert covariance[2, 2] == pytest.approx(yaw, rel=1e-3)
    across = 25 / 4 * yaw + MIN_SIGMA_M**2  # the midpoint rule, and the floor
    assert covariance[1, 1] == pytest.approx(across, rel=1e-6)
    assert np.all(np.linalg.eigvalsh(covariance) > 0)  # invertible, even when standing
    _, still = a.increment(Odometry(0, 11, a.pose, zero))
    assert np.all(np.linalg.eigvalsh(still) > 0)
    with pytest.raises(ValueError, match="reference steps"):
        a.increment(Odometry(5, 20, b.pose, zero))


def test_row_by_row_poses_agree_with_gtsam():
    import gtsam

    from nope.tracking.se2 import (
        adjoint_of_inverse_rows,
        between_rows,
        compose_rows,
        from_pose2,
        logmap_rows,
    )

    rng = np.random.default_rng(5)
    poses = np.c_[rng.normal(0, 30, (40, 2)), rng.uniform(-3.1, 3.1, 40)]
    others = np.c_[rng.normal(0, 30, (40, 2)), rng.uniform(-3.1, 3.1, 40)]
    poses[0, 2], poses[1, 2] = 0.0, 1e-12  # no turn: the logarithm's limit
    origin = np.array([3.0, -2.0, 0.7])

    def pose2(row):
        return gtsam.Pose2(*row)

    for k, (p, q) in enumerate(zip(poses, others)):
        np.testing.assert_allclose(
            between_rows(origin, poses)[k], from_pose2(pose2(origin).between(pose2(p))), atol=1e-9
        )
        np.testing.assert_allclose(
            between_rows(others, poses)[k], from_pose2(pose2(q).between(pose2(p))), atol=1e-9
        )
        np.testing.assert_allclose(
            compose_rows(poses, others)[k], from_pose2(pose2(p).compose(pose2(q))), atol=1e-9
        )
        np.testing.assert_allclose(logmap_rows(poses)[k], gtsam.Pose2.Logmap(pose2(p)), atol=1e-9)
        np.testing.assert_allclose(
            adjoint_of_inverse_rows(poses)[k], pose2(p).inverse().AdjointMap(), atol=1e-12
        )
