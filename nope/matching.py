"""From match probabilities to correspondences Y and the overlap decision (paper eqs. 7-8).

The paper thresholds S + D with an indicator epsilon(., tau) and solves
max_Y sum_ij S^_ij Y_ij under one-to-one constraints with the Hungarian algorithm. Our
scores are probabilities (sigmoid of the logits, or the dustbin head's assignment
probabilities), so tau is a probability: the default 0.65 sits inside the paper's best range
0.6-0.7, and corresponds to the logit log(0.65 / 0.35) = 0.62.

Maximizing sum S^_ij Y_ij over binary S^ only asks for a maximum-cardinality matching among
the above-threshold pairs, and usually has many optima. We break the ties deterministically
and usefully: each admissible pair weighs 1 + p_ij / (K + 1), with K = min(N, M). The
tie-break terms of any matching sum to less than 1, so the Hungarian solution is still a
maximum-cardinality matching (the paper's optimum), and among those it has the largest total
probability. Pairs below tau weigh 0 and are dropped even if the solver assigns them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

default_conf: dict[str, Any] = {
    "threshold": 0.65,  # tau on the match probability; pairs below it never match
    "min_matches": 1,  # overlap iff at least this many matches (the paper's rule: sum Y >= 1)
}


def hungarian_matches(
    probs: np.ndarray, threshold: float = default_conf["threshold"]
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matches among pairs with probability >= threshold.

    probs [N x M] -> (matches [K x 2] int64 (ego index, mate index) sorted by ego index,
    scores [K] float32 their probabilities). Empty inputs give K = 0.
    """
    probs = np.asarray(probs, dtype=np.float64)
    admissible = probs >= threshold
    if probs.size == 0 or not admissible.any():
        return np.zeros((0, 2), np.int64), np.zeros(0, np.float32)
    # Solve only on the rows and columns that have an admissible pair: smaller and faster.
    rows, cols = np.flatnonzero(admissible.any(1)), np.flatnonzero(admissible.any(0))
    sub_p, sub_a = probs[np.ix_(rows, cols)], admissible[np.ix_(rows, cols)]
    weight = np.where(sub_a, 1.0 + sub_p / (min(sub_p.shape) + 1), 0.0)
    r, c = linear_sum_assignment(weight, maximize=True)
    keep = sub_a[r, c]
    matches = np.stack([rows[r[keep]], cols[c[keep]]], axis=1).astype(np.int64)
    return matches, sub_p[r[keep], c[keep]].astype(np.float32)


def match_batch(
    probs: np.ndarray,
    ego_mask: np.ndarray | None = None,
    mate_mask: np.ndarray | None = None,
    threshold: float = default_conf["threshold"],
    min_matches: int = default_conf["min_matches"],
) -> dict[str, Any]:
    """Thresholded Hungarian matching for a padded batch.

    probs [B x N x M] (padded entries are ignored via the masks [B x N], [B x M]).
    Returns:
        matches0 [B x N] int64   mate index matched to each ego node, -1 if none
        matches1 [B x M] int64   ego index matched to each mate node, -1 if none
        matching_scores0 [B x N], matching_scores1 [B x M] float32 (0 if unmatched)
        num_matches [B] int64, overlap [B] bool (num_matches >= min_matches)
        matches: list of B [K x 2] arrays, scores: list of B [K] arrays
    """
    probs = np.asarray(probs)
    b, n, m = probs.shape
    ego_mask = np.ones((b, n), bool) if ego_mask is None else np.asarray(ego_mask, bool)
    mate_mask = np.ones((b, m), bool) if mate_mask is None else np.asarray(mate_mask, bool)
    matches, scores = [], []
    for k in range(b):
        valid = ego_mask[k][:, None] & mate_mask[k][None, :]
        pairs, s = hungarian_matches(np.where(valid, probs[k], 0.0), threshold)
        if threshold <= 0:  # every pair is admissible at tau <= 0: keep padding out anyway
            keep = valid[pairs[:, 0], pairs[:, 1]]
            pairs, s = pairs[keep], s[keep]
        matches.append(pairs)
        scores.append(s)
    out = pack_matches(matches, scores, n, m)
    out["overlap"] = out["num_matches"] >= min_matches
    return out


def pack_matches(matches: list[np.ndarray], scores: list[np.ndarray], n: int, m: int) -> dict:
    """Per-pair match lists as the batch arrays of `match_batch` (all but `overlap`)."""
    b = len(matches)
    out: dict[str, Any] = {
        "matches0": np.full((b, n), -1, np.int64),
        "matches1": np.full((b, m), -1, np.int64),
        "matching_scores0": np.zeros((b, n), np.float32),
        "matching_scores1": np.zeros((b, m), np.float32),
        "matches": list(matches),
        "scores": list(scores),
    }
    for k, (pairs, s) in enumerate(zip(matches, scores)):
        out["matches0"][k, pairs[:, 0]] = pairs[:, 1]
        out["matches1"][k, pairs[:, 1]] = pairs[:, 0]
        out["matching_scores0"][k, pairs[:, 0]] = s
        out["matching_scores1"][k, pairs[:, 1]] = s
    out["num_matches"] = np.array([len(p) for p in matches], np.int64)
    return out
