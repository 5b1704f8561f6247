"""Thresholded Hungarian matching and the overlap decision."""

from __future__ import annotations

import numpy as np

from nope.matching import default_conf, hungarian_matches, match_batch


def test_default_threshold_is_in_the_papers_best_range():
    assert 0.6 <= default_conf["threshold"] <= 0.7
    assert default_conf["min_matches"] == 1


def test_no_match_below_threshold_and_one_to_one():
    rng = np.random.default_rng(0)
    for _ in range(50):
        probs = rng.uniform(size=(int(rng.integers(1, 12)), int(rng.integers(1, 12))))
        matches, scores = hungarian_matches(probs, threshold=0.65)
        assert (scores >= 0.65).all()
        np.testing.assert_allclose(scores, probs[matches[:, 0], matches[:, 1]], rtol=1e-6)
        assert len(set(matches[:, 0])) == len(matches)  # each ego node at most once
        assert len(set(matches[:, 1])) == len(matches)  # each mate node at most once
        # Maximum cardinality among admissible pairs (the paper's objective on binary S^).
        admissible = probs >= 0.65
        assert len(matches) <= min(admissible.any(1).sum(), admissible.any(0).sum())


def test_hungarian_maximizes_the_number_of_matches_not_greedy_score():
    # Greedy would take (0, 0) at 0.99 and then nothing; the optimum keeps two matches.
    probs = np.array([[0.99, 0.90], [0.80, 0.10]])
    matches, _ = hungarian_matches(probs, threshold=0.65)
    assert sorted(map(tuple, matches.tolist())) == [(0, 1), (1, 0)]


def test_ties_in_cardinality_break_towards_higher_probability():
    probs = np.array([[0.70, 0.95], [0.10, 0.20]])
    matches, scores = hungarian_matches(probs, threshold=0.65)
    assert matches.tolist() == [[0, 1]] and np.isclose(scores[0], 0.95)


def test_empty_inputs_give_no_matches():
    for shape in ((0, 0), (0, 4), (3, 0)):
        matches, scores = hungarian_matches(np.zeros(shape))
        assert matches.shape == (0, 2) and scores.shape == (0,)
    matches, _ = hungarian_matches(np.full((3, 3), 0.5))  # nothing reaches tau
    assert len(matches) == 0


def test_match_batch_respects_masks_and_decides_overlap():
    probs = np.zeros((3, 3, 4))
    probs[0, 0, 2] = probs[0, 1, 0] = 0.9
    probs[1, 2, 3] = 0.99  # padding only: must be ignored
    probs[2, 0, 0] = 0.66
    ego_mask = np.array([[True, True, False], [True, True, False], [True, False, False]])
    mate_mask = np.array([[True] * 4, [True, True, True, False], [True] * 4])
    out = match_batch(probs, ego_mask, mate_mask, threshold=0.65, min_matches=1)
    assert out["num_matches"].tolist() == [2, 0, 1]
    assert out["overlap"].tolist() == [True, False, True]
    assert out["matches0"][0].tolist() == [2, 0, -1]
    assert out["matches1"][0].tolist() == [1, -1, 0, -1]
    assert out["matches0"][1].tolist() == [-1, -1, -1]
    np.testing.assert_allclose(out["matching_scores0"][0], [0.9, 0.9, 0.0])
    assert out["matches"][2].tolist() == [[0, 0]]
    stricter = match_batch(probs, ego_mask, mate_mask, threshold=0.65, min_matches=2)
    assert stricter["overlap"].tolist() == [True, False, False]
    higher = match_batch(probs, ego_mask, mate_mask, threshold=0.7)
    assert higher["num_matches"].tolist() == [2, 0, 0]


def test_match_batch_without_masks_and_with_zero_threshold_keeps_padding_out():
    out = match_batch(np.full((1, 2, 2), 0.8))
    assert out["num_matches"].tolist() == [2]
    masked = match_batch(np.zeros((1, 2, 2)), np.array([[True, False]]), None, threshold=0.0)
    assert masked["num_matches"].tolist() == [1] and masked["matches0"][0, 1] == -1
