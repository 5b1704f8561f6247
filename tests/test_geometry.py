"""Geometric pose: Kabsch, RANSAC, pose errors and the combination rule."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nope.geometry import (
    PointNoise,
    RansacResult,
    chordal_error,
    combine,
    kabsch,
    kabsch_yaw,
    ransac_pose,
    ransac_poses,
    rotation_error_deg,
    translation_error,
)
from nope.pose import (
    inverse_transform_points,
    quaternion_from_yaw,
    quaternion_to_matrix,
    transform_points,
)


def wxyz(rotation: Rotation) -> np.ndarray:
    return rotation.as_quat()[[3, 0, 1, 2]]  # scipy stores (x, y, z, w)


def random_pose(
    rng: np.random.Generator, planar: bool = False, tilt_deg: float = 0.0
) -> np.ndarray:
    """A mate pose in the ego frame; planar: yaw plus an optional pitch of tilt_deg (a slope)."""
    if planar:
        yaw = rng.uniform(-np.pi, np.pi)
        q = wxyz(Rotation.from_euler("zy", [yaw, np.radians(tilt_deg)]))
        t = np.r_[rng.uniform(-20, 20, 2), rng.uniform(-0.2, 0.2)]
    else:
        q = wxyz(Rotation.random(random_state=int(rng.integers(1 << 31))))
        t = rng.uniform(-20, 20, 3)
    return np.r_[t, q]


def road_scene(rng: np.random.Generator, k: int) -> np.ndarray:
    """Object positions in the ego frame: ahead of the car, near the ground."""
    return np.c_[rng.uniform(3, 50, k), rng.uniform(-15, 15, k), rng.normal(0.5, 0.3, k)]


def mate_view(pose: np.ndarray, ego_points: np.ndarray) -> np.ndarray:
    """The same points in the mate frame: R^T (p - t)."""
    return (ego_points - pose[:3]) @ quaternion_to_matrix(pose[3:7])


def test_kabsch_recovers_a_known_pose_exactly():
    rng = np.random.default_rng(0)
    for _ in range(10):
        pose = random_pose(rng)
        ego = rng.normal(size=(6, 3)) * 10
        r, t = kabsch(mate_view(pose, ego), ego)
        np.testing.assert_allclose(r, quaternion_to_matrix(pose[3:7]), atol=1e-9)
        np.testing.assert_allclose(t, pose[:3], atol=1e-9)


def test_kabsch_is_batched_weighted_and_never_reflects():
    rng = np.random.default_rng(1)
    pose = random_pose(rng)
    ego = rng.normal(size=(8, 3)) * 10
    mate = mate_view(pose, ego)
    corrupted = ego.copy()
    corrupted[0] += 30.0  # an outlier with zero weight must not matter
    w = np.r_[0.0, np.ones(7)]
    r, t = kabsch(mate, corrupted, w)
    np.testing.assert_allclose(t, pose[:3], atol=1e-9)
    # A mirrored target: the best proper rotation, det +1, not the reflection.
    r, _ = kabsch(mate, ego * np.array([1, 1, -1]))
    assert np.isclose(np.linalg.det(r), 1.0)
    src, dst = rng.normal(size=(5, 4, 3)), rng.normal(size=(5, 4, 3))
    rs, ts = kabsch(src, dst)
    assert rs.shape == (5, 3, 3) and ts.shape == (5, 3)
    np.testing.assert_allclose(np.linalg.det(rs), 1.0)
    np.testing.assert_allclose(rs[2], kabsch(src[2], dst[2])[0], atol=1e-12)


def test_yaw_solver_recovers_planar_pose_from_two_points():
    rng = np.random.default_rng(2)
    pose = random_pose(rng, planar=True)
    ego = road_scene(rng, 2)
    r, t = kabsch_yaw(mate_view(pose, ego), ego)
    np.testing.assert_allclose(r, quaternion_to_matrix(pose[3:7]), atol=1e-9)
    np.testing.assert_allclose(t, pose[:3], atol=1e-9)


@pytest.mark.parametrize("solver", ["yaw2", "rigid3"])
def test_ransac_exact_without_noise(solver):
    rng = np.random.default_rng(3)
    pose = random_pose(rng, planar=True)
    ego = road_scene(rng, 8)
    est = ransac_pose(mate_view(pose, ego), ego, minimal_solver=solver)
    assert est.success and est.num_inliers == 8 and est.inliers.all()
    assert translation_error(est.pose, pose) < 1e-6
    assert rotation_error_deg(est.pose, pose) < 1e-4


def ray_noise(rng: np.random.Generator, points: np.ndarray, depth: float) -> np.ndarray:
    """The world's sensor error: a share `depth` of the range along the ray, 0.3 deg across."""
    r = np.linalg.norm(points, axis=1)
    azimuth = np.arctan2(points[:, 1], points[:, 0]) + rng.normal(0, np.radians(0.3), len(r))
    r = r * (1 + rng.normal(0, depth, len(r)))
    return np.c_[r * np.cos(azimuth), r * np.sin(azimuth), points[:, 2]]


def corrupt(rng, pose, ego, outliers: int, depth: float):
    """Noisy ego and mate views of `ego`, with `outliers` wrong matches; also the truth mask."""
    k = len(ego)
    ego_noisy, mate_noisy = ray_noise(rng, ego, depth), ray_noise(rng, mate_view(pose, ego), depth)
    bad = rng.choice(k, outliers, replace=False)
    mate_noisy[bad] = mate_view(pose, road_scene(rng, outliers))  # wrong matches
    truth = np.ones(k, bool)
    truth[bad] = False
    return ego_noisy, mate_noisy, truth


@pytest.mark.parametrize("seed", range(5))
def test_rigid3_with_30_percent_outliers_on_a_slope(seed):
    rng = np.random.default_rng(10 + seed)
    # A gentle slope so the true pose has some pitch, which the planar fit would miss.
    pose = random_pose(rng, planar=True, tilt_deg=rng.uniform(-3, 3))
    ego, mate, truth = corrupt(rng, pose, road_scene(rng, 20), outliers=6, depth=0.02)
    scores = rng.uniform(0.65, 1.0, 20)
    est = ransac_pose(mate, ego, scores, minimal_solver="rigid3")
    assert est.success
    assert (est.inliers & ~truth).sum() <= 1  # at most one outlier slips under the threshold
    assert (est.inliers & truth).sum() >= truth.sum() - 2
    assert translation_error(est.pose, pose) < 1.0
    assert rotation_error_deg(est.pose, pose) < 2.0
    again = ransac_pose(mate, ego, scores, minimal_solver="rigid3")
    np.testing.assert_array_equal(again.pose, est.pose)  # deterministic


def test_planar_fit_weighs_ray_aligned_noise_and_beats_the_rigid_fit():
    """Under the world's noise (5 % of range along the ray) the covariance-weighted planar
    fit is markedly more accurate than an isotropic 6-DoF refit of the same inliers."""
    errors = {"yaw2": [], "rigid3": []}
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        pose = random_pose(rng, planar=True)
        ego, mate, truth = corrupt(rng, pose, road_scene(rng, 12), outliers=3, depth=0.05)
        for solver in errors:
            est = ransac_pose(mate, ego, minimal_solver=solver)
            assert est.success and (est.inliers & ~truth).sum() <= 1
            errors[solver].append(
                (translation_error(est.pose, pose), rotation_error_deg(est.pose, pose))
            )
    planar, rigid = np.median(errors["yaw2"], axis=0), np.median(errors["rigid3"], axis=0)
    assert planar[0] < 1.0 and planar[1] < 1.0
    assert planar[0] < 0.7 * rigid[0] and planar[1] < 0.7 * rigid[1]


def planar_objective(mate, ego, w, yaw, tx, ty, yaw_of_covariance):
    """sum_k w_k e_k^T S_k^-1 e_k on the ground plane, S_k built from full 3 x 3 covariances
    (the xy block of C_ego + R C_mate R^T, R at yaw_of_covariance): the textbook form."""

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])

    cov = (
        PointNoise.of(ego).covariance()
        + rz(yaw_of_covariance) @ PointNoise.of(mate).covariance() @ rz(yaw_of_covariance).T
    )
    e = (mate @ rz(yaw).T)[:, :2] + [tx, ty] - ego[:, :2]
    return float(sum(wk * ek @ np.linalg.solve(sk[:2, :2], ek) for wk, ek, sk in zip(w, e, cov)))


def planar_refit(mate, ego, w, r, t):
    """The RANSAC's planar refit (nope.geometry_kernels.refit_planar) of mate onto ego from
    the model (r, t), with the default noise model."""
    from nope.geometry_kernels import refit_planar

    (alpha_s, beta_s, ray_s), (alpha_d, beta_d, ray_d) = (
        PointNoise.of(mate).arrays(),
        PointNoise.of(ego).arrays(),
    )
    alpha = alpha_s + alpha_d
    fixed = np.stack([
        alpha + beta_d * ray_d[:, 0] ** 2, beta_d * ray_d[:, 0] * ray_d[:, 1],
        alpha + beta_d * ray_d[:, 1] ** 2,
    ], 1)  # fmt: skip
    return refit_planar(w, r, np.asarray(t, np.float64), mate, ego, ray_s, beta_s, fixed)


def test_planar_refit_is_exact_without_noise_and_stationary_with_it():
    """The Gauss-Newton refit lands on the true pose from 25 degrees and 6 m away when the
    points are exact; with noise its result is a stationary point of the ML objective
    under its own covariances (finite differences of the textbook objective above)."""
    rng = np.random.default_rng(7)
    pose = random_pose(rng, planar=True)
    ego = road_scene(rng, 10)
    mate = mate_view(pose, ego)
    w = rng.uniform(0.2, 1.0, 10)
    w[[1, 4]] = 0.0  # weight 0: not used
    true_yaw = np.arctan2(*quaternion_to_matrix(pose[3:7])[[1, 0], 0])
    start_r = quaternion_to_matrix(quaternion_from_yaw(true_yaw + np.radians(25)))
    r, t = planar_refit(mate, ego, w, start_r, pose[:3] + [6.0, -4.0, 1.0])
    np.testing.assert_allclose(r, quaternion_to_matrix(pose[3:7]), atol=1e-6)
    np.testing.assert_allclose(t[:2], pose[:2], atol=1e-5)
    assert t[2] == pytest.approx(np.average(ego[:, 2] - mate[:, 2], weights=w))

    ego_noisy = ray_noise(rng, ego, 0.05)
    r, t = planar_refit(mate, ego_noisy, w, quaternion_to_matrix(pose[3:7]), pose[:3])
    yaw = np.arctan2(r[1, 0], r[0, 0])
    best = planar_objective(mate, ego_noisy, w, yaw, t[0], t[1], yaw)
    for axis in range(3):
        for h in (-1e-4, 1e-4):
            moved = np.array([yaw, t[0], t[1]])
            moved[axis] += h
            assert planar_objective(mate, ego_noisy, w, *moved, yaw) >= best - 1e-9
    assert translation_error(t, pose[:3]) > 1e-3  # the noise really moved it


@pytest.mark.parametrize("solver", ["yaw2", "rigid3"])
def test_ransac_with_many_matches_is_deterministic_and_uses_the_scores(solver):
    rng = np.random.default_rng(4)
    pose = random_pose(rng, planar=True)
    ego = road_scene(rng, 60)  # hypotheses come from a pool of 20; rigid3 samples C(20, 3) sets
    mate = mate_view(pose, ego)
    mate[:20] = rng.normal(size=(20, 3)) * 20  # a third are wrong matches, equal scores
    a = ransac_pose(mate, ego, minimal_solver=solver, seed=7)
    b = ransac_pose(mate, ego, minimal_solver=solver, seed=7)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert a.success and translation_error(a.pose, pose) < 1e-6 and a.inliers[20:].all()
    # 45 wrong matches out of 60, but scored lower than the right ones: still solved.
    mate[:45] = rng.normal(size=(45, 3)) * 20
    scores = np.r_[np.full(45, 0.66), np.full(15, 0.95)]
    est = ransac_pose(mate, ego, scores, minimal_solver=solver)
    assert est.success and est.inliers[45:].all()
    assert translation_error(est.pose, pose) < 0.2  # a few wrong matches land within threshold


def test_ransac_fails_cleanly_on_too_few_or_inconsistent_matches():
    rng = np.random.default_rng(5)
    for k in (0, 1, 2):
        pts = road_scene(rng, k)
        est = ransac_pose(pts, pts)
        assert not est.success and est.inliers.shape == (k,)
        assert np.all(np.isfinite(est.pose))
    # Three matches whose pairwise distances disagree cannot come from one rigid motion.
    ego = np.array([[10.0, 0, 0], [20, 0, 0], [10, 10, 0]])
    mate = np.array([[10.0, 0, 0], [40, 0, 0], [10, 30, 0]])
    assert not ransac_pose(mate, ego).success


def test_ransac_poses_gives_distinct_runners_up_best_first():
    # Two groups of matches, each consistent with its own pose: both poses come back, the
    # one with more (equally scored) support first, and the first is ransac_pose's answer.
    rng = np.random.default_rng(12)
    first, second = random_pose(rng, planar=True), random_pose(rng, planar=True)
    ego = road_scene(rng, 14)
    mate = np.r_[mate_view(first, ego[:8]), mate_view(second, ego[8:])]
    found = ransac_poses(mate, ego, count=3)
    assert 2 <= len(found) <= 3
    assert translation_error(found[0].pose, first) < 1e-6 and found[0].num_inliers == 8
    assert any(translation_error(f.pose, second) < 1e-6 for f in found[1:])
    for a in range(len(found)):  # pairwise distinct
        for b in range(a):
            apart = translation_error(found[a].pose, found[b].pose) >= 0.5
            assert apart or rotation_error_deg(found[a].pose[3:], found[b].pose[3:]) >= 1.0
    np.testing.assert_array_equal(ransac_pose(mate, ego).pose, found[0].pose)
    assert ransac_poses(mate[:1], ego[:1], count=3) == []


def test_collinear_inliers_fall_back_to_the_yaw_fit():
    rng = np.random.default_rng(6)
    pose = random_pose(rng, planar=True)
    ego = np.c_[np.linspace(5, 40, 6), np.zeros(6), np.zeros(6)]  # a row of parked cars
    est = ransac_pose(mate_view(pose, ego), ego)
    assert est.success and rotation_error_deg(est.pose, pose) < 1e-4


def test_pose_errors_known_values():
    identity = np.array([0.0, 0, 0, 1, 0, 0, 0])
    yawed = np.r_[3.0, 4.0, 0.0, quaternion_from_yaw(np.pi / 2)]
    assert np.isclose(translation_error(yawed, identity), 5.0)
    assert np.isclose(rotation_error_deg(yawed, identity), 90.0)
    flipped = np.r_[yawed[:3], -yawed[3:]]
    assert np.isclose(rotation_error_deg(flipped, identity), 90.0)  # sign invariant
    assert np.isclose(chordal_error(identity[3:], -identity[3:]), 0.0)
    assert np.isclose(chordal_error(np.array([1.0, 0, 0, 0]), np.array([0.0, 1, 0, 0])), 8.0)
    rng = np.random.default_rng(7)
    a, b = random_pose(rng)[3:], random_pose(rng)[3:]
    frob = ((quaternion_to_matrix(a) - quaternion_to_matrix(b)) ** 2).sum()
    assert np.isclose(chordal_error(a, b), frob)  # the squared chordal distance of R
    batch = np.stack([yawed, identity])
    np.testing.assert_allclose(rotation_error_deg(batch, identity), [90.0, 0.0], atol=1e-6)


def test_transform_matches_the_pose_convention():
    rng = np.random.default_rng(8)
    pose = random_pose(rng)
    ego = rng.normal(size=(4, 3))
    np.testing.assert_allclose(transform_points(pose, mate_view(pose, ego)), ego, atol=1e-9)
    np.testing.assert_allclose(inverse_transform_points(pose, ego), mate_view(pose, ego), atol=1e-9)


def test_combine_prefers_geometry_with_three_inliers():
    learned = np.array([1.0, 2.0, 3.0, 2.0, 0.0, 0.0, 0.0])  # unnormalized on purpose
    geo = RansacResult(np.r_[5.0, 0, 0, 1, 0, 0, 0], np.ones(3, bool), True, 3)
    pose, source = combine(geo, learned)
    assert source == "geometric" and pose[0] == 5.0
    weak = RansacResult(np.r_[5.0, 0, 0, 1, 0, 0, 0], np.r_[True, True, False], False, 2)
    pose, source = combine(weak, learned)
    assert source == "learned"
    np.testing.assert_allclose(pose, [1, 2, 3, 1, 0, 0, 0])
    assert combine(None, learned)[1] == "learned"
    assert combine(geo, learned, min_inliers=4)[1] == "learned"


def test_point_covariance_is_long_along_the_ray_and_thin_across():
    from nope.geometry import point_covariance

    points = np.array([[30.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    conf = {"depth_rel_sigma": 0.05, "bearing_sigma_deg": 0.3, "noise_floor_m": 0.0}
    cov = point_covariance(points, conf)
    np.testing.assert_allclose(cov[0, 0, 0], (0.05 * 30) ** 2)  # along the ray: 5 % of range
    np.testing.assert_allclose(cov[0, 1, 1], (np.radians(0.3) * 30) ** 2)  # across it
    np.testing.assert_allclose(cov[1, 1, 1], (0.05 * 10) ** 2)
    np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2))


def test_mahalanobis_matches_an_explicit_inverse():
    from nope.geometry import PointNoise, mahalanobis2, pairwise_mahalanobis2, point_covariance

    rng = np.random.default_rng(8)
    src, dst = road_scene(rng, 7), road_scene(rng, 7)
    cov_src, cov_dst = point_covariance(src), point_covariance(dst)
    # planar models for yaw2 and full 3D ones for rigid3
    poses = [random_pose(rng, planar=True) for _ in range(3)] + [random_pose(rng) for _ in range(2)]
    r = np.stack([quaternion_to_matrix(p[3:]) for p in poses])
    t = np.stack([p[:3] for p in poses])
    got = mahalanobis2(r, t, src, dst, PointNoise.of(src), PointNoise.of(dst))
    assert got.shape == (5, 7)
    for h in range(5):
        for k in range(7):
            d = r[h] @ src[k] + t[h] - dst[k]
            s = cov_dst[k] + r[h] @ cov_src[k] @ r[h].T
            assert got[h, k] == pytest.approx(d @ np.linalg.inv(s) @ d, rel=1e-8, abs=1e-9)
    # One model (its own code path) agrees with the batched one, and pairwise with both.
    noise_src, noise_dst = PointNoise.of(src), PointNoise.of(dst)
    for h in (0, 3):
        single = mahalanobis2(r[h], t[h], src, dst, noise_src, noise_dst)
        np.testing.assert_allclose(single, got[h], rtol=1e-8, atol=1e-9)
        pairs = pairwise_mahalanobis2(r[h], t[h], src, dst, noise_src, noise_dst)
        assert pairs.shape == (7, 7)
        np.testing.assert_allclose(np.diag(pairs), got[h], rtol=1e-8, atol=1e-9)
        moved = PointNoise.of(src[::-1])  # a different src set: pairs (i, j) are (dst i, src j)
        np.testing.assert_allclose(
            pairwise_mahalanobis2(r[h], t[h], src[::-1], dst, moved, noise_dst)[2],
            mahalanobis2(r[h], t[h], src[::-1], np.repeat(dst[2:3], 7, 0), moved,
                         PointNoise.of(np.repeat(dst[2:3], 7, 0))),
            rtol=1e-8, atol=1e-9,
        )  # fmt: skip
    # Pairwise for several models at once: each model's [N x M] exactly as it gives alone
    # (the geometric matcher scores its alternative poses together and relies on that).
    together = pairwise_mahalanobis2(r, t, src, dst, noise_src, noise_dst)
    assert together.shape == (5, 7, 7)
    for h in range(5):
        alone = pairwise_mahalanobis2(r[h], t[h], src, dst, noise_src, noise_dst)
        np.testing.assert_array_equal(together[h], alone)
    # One model gives [K]; matches it explains exactly score 0, never a rounding error below.
    exact = src @ r[0].T + t[0]
    zero = mahalanobis2(r[0], t[0], src, exact, PointNoise.of(src), PointNoise.of(exact))
    assert zero.shape == (7,)
    assert (zero >= 0).all() and (zero < 1e-9).all()


def test_same_pose_agrees_with_the_error_functions():
    from nope.geometry_kernels import same_pose

    rng = np.random.default_rng(0)
    for _ in range(500):
        yaw = rng.uniform(-3, 3)
        a = np.r_[rng.normal(0, 1, 3), quaternion_from_yaw(yaw)]
        turn = np.radians(rng.uniform(-2.0, 2.0))  # around the 1 degree bound
        b = np.r_[a[:3] + rng.normal(0, 0.3, 3), quaternion_from_yaw(yaw + turn)]
        b[3:] *= rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0)  # sign and scale: same rotation
        expected = translation_error(a, b) < 0.5 and rotation_error_deg(a[3:], b[3:]) < 1.0
        r_a, r_b = quaternion_to_matrix(a[3:]), quaternion_to_matrix(b[3:])
        assert same_pose(r_a, a[:3], r_b, b[:3]) == expected


def test_point_noise_of_selected_points_is_the_selection_of_the_noise():
    # geomatch hands RANSAC the per-node noise, indexed by its candidates, instead of
    # recomputing it from the candidates' positions: the two must agree bit for bit
    points = np.random.default_rng(3).uniform(-60, 60, (12, 3))
    index = np.array([4, 0, 4, 11, 7])
    taken, direct = PointNoise.of(points).take(index), PointNoise.of(points[index])
    for field in ("alpha", "beta", "ray"):
        np.testing.assert_array_equal(getattr(taken, field), getattr(direct, field))
