"""Geometric matching: consensus matches, overlap evidence and pose (nope.geomatch)."""

from __future__ import annotations

import numpy as np
import pytest

from nope.geomatch import (
    VERIFIER_FEATURES,
    GeometricMatches,
    check_conf,
    decide,
    fit_verifier,
    geometric_matches,
    verified_probability,
)
from nope.geometry import rotation_error_deg, translation_error
from nope.pose import inverse_transform_points, quaternion_from_yaw


def scene(seed: int, shared: int = 8, ego_only: int = 4, mate_only: int = 4):
    """Two cameras 12 m apart facing the same way; `shared` objects in front of both.

    Returns ego positions [N x 3], mate positions [M x 3], the true pose and the true
    (ego, mate) index pairs. Positions are exact; noise is added by the tests."""
    rng = np.random.default_rng(seed)
    pose = np.r_[12.0, -2.0, 0.0, quaternion_from_yaw(0.3)]
    common = np.c_[rng.uniform(22, 45, shared), rng.uniform(-8, 8, shared), np.zeros(shared)]
    ego_extra = np.c_[
        rng.uniform(4, 10, ego_only), rng.uniform(-3, 3, ego_only), np.zeros(ego_only)
    ]
    mate_extra = np.c_[rng.uniform(50, 70, mate_only), rng.uniform(-60, -40, mate_only)]
    mate_extra = np.c_[mate_extra, np.zeros(mate_only)]
    ego = np.r_[common, ego_extra]
    mate = np.r_[inverse_transform_points(pose, common), mate_extra]
    truth = np.c_[np.arange(shared), np.arange(shared)]
    return ego, mate, pose, truth


def look_alike_probs(n: int, m: int, truth: np.ndarray, seed: int) -> np.ndarray:
    """Match probabilities where every true pair scores 0.5 and each ego node also has a
    look-alike scoring higher (0.7): appearance alone would pick the wrong partner."""
    rng = np.random.default_rng(seed)
    probs = rng.uniform(0.0, 0.04, (n, m))
    for i, j in truth:
        probs[i, j] = 0.5
        wrong = (j + 1 + rng.integers(m - 1)) % m
        probs[i, wrong] = max(probs[i, wrong], 0.7)
    return probs


@pytest.mark.parametrize("seed", range(4))
def test_recovers_the_true_matches_and_pose_despite_higher_scored_look_alikes(seed):
    ego, mate, pose, truth = scene(seed)
    rng = np.random.default_rng(100 + seed)
    ego = ego * (1 + rng.normal(0, 0.01, (len(ego), 1)))  # range noise along the rays
    mate = mate * (1 + rng.normal(0, 0.01, (len(mate), 1)))
    probs = look_alike_probs(len(ego), len(mate), truth, seed)
    out = geometric_matches(ego, mate, probs)
    assert out.overlap
    assert {tuple(p) for p in out.matches.tolist()} == {tuple(p) for p in truth.tolist()}
    np.testing.assert_allclose(out.scores, 0.5)
    assert translation_error(out.pose, pose) < 0.5
    assert rotation_error_deg(out.pose, pose) < 1.0


def test_a_chance_alignment_of_a_few_look_alikes_is_rejected():
    """Three look-alikes that happen to fit one pose, while under that pose each camera
    should also see many more of the other's objects, none of which match."""
    ego, mate, pose, _ = scene(0, shared=14, ego_only=0, mate_only=0)
    probs = np.zeros((len(ego), len(mate)))
    chance = np.array([[0, 0], [1, 1], [2, 2]])
    probs[chance[:, 0], chance[:, 1]] = 0.9
    found = geometric_matches(ego, mate, probs, decided=False)
    assert found.num_inliers == 3
    assert found.covisible_share < 0.4  # 3 of the 14 expected co-visible objects
    assert not decide(found).overlap
    out = geometric_matches(ego, mate, probs)
    assert not out.overlap and out.matches.shape == (0, 2) and out.scores.shape == (0,)
    # The same three matches are accepted once the rule does not ask for co-visibility.
    assert decide(found, {"min_covisible_share": 0.0}).overlap


def test_the_residual_is_the_mean_scaled_mahalanobis_distance_of_the_matches():
    from nope.geometry import PointNoise, default_conf, mahalanobis2
    from nope.pose import quaternion_to_matrix

    ego, mate, pose, truth = scene(2)
    probs = np.zeros((len(ego), len(mate)))
    probs[truth[:, 0], truth[:, 1]] = 0.9
    assert geometric_matches(ego, mate, probs, decided=False).residual < 1e-9  # exact
    rng = np.random.default_rng(5)
    noisy = ego * (1 + rng.normal(0, 0.02, (len(ego), 1)))  # 2 % range noise
    found = geometric_matches(noisy, mate, probs, decided=False)
    e, m = noisy[found.matches[:, 0]], mate[found.matches[:, 1]]
    d2 = mahalanobis2(
        quaternion_to_matrix(found.pose[3:]), found.pose[:3], m, e,
        PointNoise.of(m), PointNoise.of(e),
    )  # fmt: skip
    assert found.num_inliers == len(truth)
    assert found.residual == pytest.approx(np.mean(d2) / default_conf["inlier_chi2"])
    assert found.residual > 0


def test_too_few_consistent_matches_mean_no_overlap():
    ego, mate, _, truth = scene(1)
    probs = np.zeros((len(ego), len(mate)))
    probs[truth[:2, 0], truth[:2, 1]] = 0.9  # two matches always fit a planar motion
    assert not geometric_matches(ego, mate, probs).overlap
    relaxed = geometric_matches(ego, mate, probs, {"min_inliers": 2, "min_covisible_share": 0})
    assert relaxed.overlap and len(relaxed.matches) == 2


@pytest.mark.parametrize("n, m", [(0, 0), (0, 5), (5, 0), (1, 1), (1, 6)])
def test_empty_and_single_node_graphs_give_no_overlap(n, m):
    rng = np.random.default_rng(2)
    ego, mate = rng.uniform(5, 30, (n, 3)), rng.uniform(5, 30, (m, 3))
    out = geometric_matches(ego, mate, np.ones((n, m)))
    assert not out.overlap and out.matches.shape == (0, 2)
    assert np.all(np.isfinite(out.pose))


def test_deterministic():
    ego, mate, _, truth = scene(3)
    probs = look_alike_probs(len(ego), len(mate), truth, 3)
    a, b = geometric_matches(ego, mate, probs), geometric_matches(ego, mate, probs)
    np.testing.assert_array_equal(a.matches, b.matches)
    np.testing.assert_array_equal(a.pose, b.pose)


def evidence_score(found, penalty: float = 0.2) -> float:
    """The alternatives' selection score, from the outcome's fields (nope.geomatch)."""
    expected = found.num_inliers / found.covisible_share if found.covisible_share else 0.0
    return found.num_inliers - penalty * max(expected - found.num_inliers, 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_alternative_poses_only_ever_improve_the_evidence(seed):
    ego, mate, _, truth = scene(seed, shared=6, ego_only=6, mate_only=6)
    rng = np.random.default_rng(200 + seed)
    probs = rng.uniform(0.0, 0.6, (len(ego), len(mate)))  # many strong look-alikes
    probs[truth[:, 0], truth[:, 1]] = 0.4
    one = geometric_matches(ego, mate, probs, {"alternatives": 1}, decided=False)
    assert one.num_inliers == geometric_matches(ego, mate, probs, decided=False).num_inliers
    several = geometric_matches(ego, mate, probs, {"alternatives": 5}, decided=False)
    # the first alternative is the single pose, so choosing among more can only score higher
    assert evidence_score(several) >= evidence_score(one) - 1e-9


def test_a_runner_up_pose_wins_when_the_best_one_leaves_its_objects_unmatched():
    # Seed 1 of the scene above: look-alikes outscore the six true pairs and the single best
    # RANSAC pose is a wrong one; among 5 alternatives the true pose, which leaves none of
    # the objects it predicts co-visible unmatched, is chosen.
    ego, mate, pose, truth = scene(1, shared=6, ego_only=6, mate_only=6)
    probs = np.random.default_rng(201).uniform(0.0, 0.6, (len(ego), len(mate)))
    probs[truth[:, 0], truth[:, 1]] = 0.4
    single = geometric_matches(ego, mate, probs, {"alternatives": 1, "min_covisible_share": 0})
    assert not {tuple(p) for p in truth.tolist()} & {tuple(p) for p in single.matches.tolist()}
    several = geometric_matches(ego, mate, probs, {"alternatives": 5})
    assert several.overlap
    assert {tuple(p) for p in several.matches.tolist()} == {tuple(p) for p in truth.tolist()}
    assert translation_error(several.pose, pose) < 0.5


def undecided(num: int, expected: int, mean_prob: float, residual: float = 0.3) -> GeometricMatches:
    """An outcome with `num` matches (ego i, mate i) and the given evidence."""
    matches = np.c_[np.arange(num), np.arange(num)].astype(np.int64)
    return GeometricMatches(
        matches, np.full(num, mean_prob, np.float32), np.r_[np.zeros(3), 1.0, np.zeros(3)],
        num, num / max(expected, 1), False, expected, residual,
    )  # fmt: skip


def test_the_verifier_replaces_the_share_rule():
    """With a verifier the overlap follows its probability, not the share; min_inliers
    still applies."""
    found = undecided(4, 20, 0.9)  # share 0.2: the share rule says no
    assert not decide(found, {"min_covisible_share": 0.45}).overlap
    likes_probability = [-5.0, 0.0, 0.0, 10.0]  # P = sigmoid(10 p - 5)
    assert decide(found, {"verifier": likes_probability}).overlap
    assert not decide(undecided(4, 20, 0.3), {"verifier": likes_probability}).overlap
    assert not decide(undecided(2, 2, 0.9), {"verifier": likes_probability}).overlap  # < 3
    strict = {"verifier": likes_probability, "accept_probability": 0.99}
    assert not decide(found, strict).overlap  # sigmoid(4) = 0.982
    # a longer verifier reads the later features too: here it dislikes a loose fit
    dislikes_residual = [*likes_probability, -10.0]
    assert decide(undecided(4, 20, 0.9, residual=0.05), {"verifier": dislikes_residual}).overlap
    assert not decide(undecided(4, 20, 0.9, residual=0.5), {"verifier": dislikes_residual}).overlap


def test_fit_verifier_learns_which_evidence_marks_a_right_pose():
    """Synthetic outcomes where a pose is right when its matches are many for the objects
    it predicts: the fitted weights rank right above wrong and grow with the matches."""
    rng = np.random.default_rng(0)
    found, truths = [], []
    for _ in range(400):
        num, expected = int(rng.integers(3, 10)), int(rng.integers(3, 25))
        right = num / expected + rng.normal(0, 0.1) > 0.5
        found.append(undecided(num, expected, rng.uniform(0.2, 0.9)))
        truth = np.c_[np.arange(num), np.arange(num)] if right else np.zeros((0, 2), int)
        truths.append(truth)
    weights = fit_verifier(found, truths, min_inliers=3)
    assert len(weights) == len(VERIFIER_FEATURES) + 1
    assert weights[1] > 0 > weights[2]  # more matches for, more expected objects against
    probability = [verified_probability(f, weights) for f in found]
    right = np.array([len(t) > 0 for t in truths])
    assert np.mean(probability, where=right) > 0.7 > 0.3 > np.mean(probability, where=~right)
    with pytest.raises(ValueError, match="both right and wrong"):
        fit_verifier(found[:5], [np.zeros((0, 2), int)] * 5, min_inliers=3)


@pytest.mark.parametrize(
    "conf, message",
    [
        ({"verifier": [1.0, 2.0]}, "finite weights"),
        ({"verifier": [0.0] * (len(VERIFIER_FEATURES) + 2)}, "finite weights"),
        ({"verifier": [0.0, 1.0, float("nan"), 1.0]}, "finite weights"),
        ({"accept_probability": 1.0}, "accept_probability"),
        ({"min_inlier": 3}, "unknown geomatch conf keys"),
    ],
)
def test_malformed_geomatch_confs_are_refused(conf, message):
    with pytest.raises(ValueError, match=message):
        check_conf(conf)
