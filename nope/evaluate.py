"""Evaluation of NOPE (or any matcher) on pairs, with the metrics of the paper and more.

Correspondences count over all pairs: a match claimed on a non-overlapping pair is a false
positive. Pose errors are measured on truly overlapping pairs that were given a pose;
`pose_rate` says how many were, and `pose_recall_2m_5deg` counts a pair without a pose as
a miss, so no metric can be improved by declining to answer.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from nope import geomatch, geometry, matching
from nope.batch import collate
from nope.dataset import PairRecord
from nope.metrics import MatchCounts
from nope.model import NOPE
from nope.predict import predict

# the metrics tables lead with, in this order
HEADLINE_METRICS = (
    "precision",
    "recall",
    "f1",
    "overlap_accuracy",
    "nda",
    "pose_rate",
    "pe_median_m",
    "re_median_deg",
    "pose_recall_2m_5deg",
)
SWEEP_THRESHOLDS = tuple(np.round(np.arange(0.05, 1.0, 0.05), 2).tolist())


@dataclass
class Decisions:
    """What a method decided for one pair."""

    matches: np.ndarray  # [K x 2] (ego node, mate node)
    overlap: bool
    pose: np.ndarray | None = None  # [7] the reported pose, None when none was given
    extra_poses: dict[str, np.ndarray | None] = field(default_factory=dict)  # by source


def pose_metrics(poses: Sequence[np.ndarray | None], truths: Sequence[np.ndarray]) -> dict:
    """Error statistics of poses for truly overlapping pairs (None: no pose given)."""
    given = [(p, t) for p, t in zip(poses, truths) if p is not None and np.all(np.isfinite(p))]
    out = {"pose_rate": len(given) / len(truths) if truths else 0.0}
    if not given:
        nan = float("nan")
        return {
            **out,
            "pe_median_m": nan,
            "pe_mean_m": nan,
            "re_median_deg": nan,
            "re_mean_deg": nan,
            "re_chordal_mean": nan,
            "pose_recall_2m_5deg": 0.0,
        }
    p, t = np.array([g[0] for g in given]), np.array([g[1] for g in given])
    pe = geometry.translation_error(p, t)
    re = geometry.rotation_error_deg(p[:, 3:], t[:, 3:])
    chordal = geometry.chordal_error(p[:, 3:], t[:, 3:])
    good = int(((pe <= 2.0) & (re <= 5.0)).sum())
    return {
        **out,
        "pe_median_m": float(np.median(pe)),
        "pe_mean_m": float(np.mean(pe)),
        "re_median_deg": float(np.median(re)),
        "re_mean_deg": float(np.mean(re)),
        "re_chordal_mean": float(np.mean(chordal)),
        "pose_recall_2m_5deg": good / len(truths),
    }


def score(pairs: Sequence[PairRecord], decisions: Sequence[Decisions]) -> dict:
    """All correspondence, overlap and pose metrics of `decisions` on `pairs`."""
    truth = np.array([p.overlap for p in pairs], bool)
    said = np.array([d.overlap for d in decisions], bool)
    overlapping = [k for k in range(len(pairs)) if truth[k]]
    truths = [np.asarray(pairs[k].relative_pose) for k in overlapping]
    result = {
        "pairs": len(pairs),
        **decision_row(pairs, [d.matches for d in decisions], said),
        "overlap_recall": float(said[truth].mean()) if truth.any() else float("nan"),
        **pose_metrics([decisions[k].pose for k in overlapping], truths),
    }
    sources = sorted({s for d in decisions for s in d.extra_poses})
    for source in sources:
        poses = [decisions[k].extra_poses.get(source) for k in overlapping]
        result[source] = pose_metrics(poses, truths)
    return result


def nope_decisions(
    model: NOPE, pairs: Sequence[PairRecord], batch_size: int = 64, ransac_conf: dict | None = None
) -> tuple[list[Decisions], float]:
    """Run NOPE in eval mode (nope.predict); returns decisions and the model's seconds
    (batched). Compile the model first for speed (NOPE.compile).

    Learned and geometric poses are both kept (extra_poses) so their gain is visible."""
    model.eval()
    decisions: list[Decisions] = []
    seconds = 0.0
    with torch.inference_mode():
        for start in range(0, len(pairs), batch_size):
            chunk = pairs[start : start + batch_size]
            data = collate(chunk, model.conf.max_nodes)
            began = time.perf_counter()
            predictions = predict(model, data, learned_pose="always", ransac_conf=ransac_conf)
            seconds += time.perf_counter() - began
            for pair in predictions:
                overlap = pair.overlap
                geometric = pair.pose_geometric if pair.geometric_success else None
                decisions.append(
                    Decisions(
                        matches=pair.matches,
                        overlap=overlap,
                        pose=pair.pose if overlap else None,
                        extra_poses={
                            "learned": pair.pose_learned if overlap else None,
                            "geometric": geometric if overlap else None,
                        },
                    )
                )
    return decisions, seconds


def match_probabilities(
    model: NOPE, pairs: Sequence[PairRecord], batch_size: int = 64
) -> list[np.ndarray]:
    """Each pair's match probabilities [N_k x M_k] from the high-level network (eval mode)."""
    model.eval()
    probs: list[np.ndarray] = []
    with torch.inference_mode():
        for start in range(0, len(pairs), batch_size):
            chunk = pairs[start : start + batch_size]
            data = collate(chunk, model.conf.max_nodes)
            batch = model.high_level(data)[2]["match_probs"].numpy()
            probs += [batch[k, : p.ego.num_nodes, : p.mate.num_nodes] for k, p in enumerate(chunk)]
    return probs


def decision_row(
    pairs: Sequence[PairRecord], matches: Sequence[np.ndarray], overlaps: Sequence[bool]
) -> dict:
    """Correspondence and overlap metrics of one setting (a row of a sweep)."""
    counts = MatchCounts()
    for pair, found in zip(pairs, matches):
        counts.add(found, pair.correspondences())
    truth = np.array([p.overlap for p in pairs], bool)
    said = np.array(overlaps, bool)
    return {
        **counts.as_dict(),
        "overlap_accuracy": float((truth == said).mean()) if len(pairs) else 0.0,
        "nda": float((~said[~truth]).mean()) if (~truth).any() else float("nan"),
    }


def threshold_sweep(
    model: NOPE,
    pairs: Sequence[PairRecord],
    thresholds: Sequence[float] = SWEEP_THRESHOLDS,
    batch_size: int = 64,
) -> list[dict]:
    """F1 and overlap accuracy of the paper's matcher (thresholded Hungarian) against tau
    (the paper's Fig. 5)."""
    probs = match_probabilities(model, pairs, batch_size)
    rows = []
    for threshold in thresholds:
        matches = [matching.hungarian_matches(p, threshold)[0] for p in probs]
        overlaps = [len(found) >= model.conf.min_matches for found in matches]
        rows.append({"threshold": float(threshold), **decision_row(pairs, matches, overlaps)})
    return rows


# The geometric matcher's settings tried at export: the search settings (each needs a run of
# the matcher) times the overlap rule's (each only re-decides the found matches).
# On the held-out towns the shipped model's best rows sat at the lowest min_score of an
# earlier grid (0.02 to 0.2) and between its shares, so this one reaches lower and finer;
# 5 alternative poses cost about 4x the matcher's time (nope.geomatch).
GEOMATCH_SEARCH = {
    "min_score": (0.005, 0.01, 0.02, 0.05),
    "candidates_per_node": (2, 3),
    "alternatives": (1, 5),
}
GEOMATCH_RULE = {"min_inliers": (2, 3, 4), "min_covisible_share": (0.3, 0.35, 0.4, 0.45, 0.5)}


def _grid(axes: dict[str, Sequence]) -> list[dict]:
    return [dict(zip(axes, values)) for values in itertools.product(*axes.values())]


def _undecided(
    pairs: Sequence[PairRecord], probs: Sequence[np.ndarray], setting: dict
) -> list[geomatch.GeometricMatches]:
    return [
        geomatch.graph_matches(pair.ego, pair.mate, p, setting, decided=False)
        for pair, p in zip(pairs, probs)
    ]


def geomatch_sweep(
    model: NOPE,
    pairs: Sequence[PairRecord],
    search: dict[str, Sequence] = GEOMATCH_SEARCH,
    rule: dict[str, Sequence] = GEOMATCH_RULE,
    probs: Sequence[np.ndarray] | None = None,
) -> list[dict]:
    """Correspondence and overlap metrics of the geometric matcher for each setting (probs:
    the pairs' `match_probabilities`, computed when not given)."""
    probs = match_probabilities(model, pairs) if probs is None else probs
    rows = []
    for setting in _grid(search):
        found = _undecided(pairs, probs, setting)
        for decision in _grid(rule):
            decided = [geomatch.decide(f, decision) for f in found]
            matches, overlaps = [d.matches for d in decided], [d.overlap for d in decided]
            rows.append({**setting, **decision, **decision_row(pairs, matches, overlaps)})
    return rows


def tune_verifier(
    model: NOPE,
    pairs: Sequence[PairRecord],
    setting: dict,
    probs: Sequence[np.ndarray] | None = None,
) -> dict:
    """Fit the geometric matcher's verifier (nope.geomatch.fit_verifier) for `setting` (its
    search settings and min_inliers) on `pairs`, with the cut at F1 / 2 of those pairs
    (iterated to a fixed point). Returns {"verifier", "accept_probability"} plus the
    pairs' metrics under them; the verifier is None (the share rule stays) when the pairs
    hold no right pose or no wrong one to learn from."""
    probs = match_probabilities(model, pairs) if probs is None else probs
    found = _undecided(pairs, probs, setting)
    truths = [p.correspondences() for p in pairs]
    try:
        weights = geomatch.fit_verifier(found, truths, setting["min_inliers"])
    except ValueError:  # nothing to learn from: a tiny or degenerate held-out set
        weights = None
    cut, row = geomatch.default_conf["accept_probability"], {}
    for _ in range(10):
        rule = {**setting, "verifier": weights, "accept_probability": cut}
        decided = [geomatch.decide(f, rule) for f in found]
        row = decision_row(pairs, [d.matches for d in decided], [d.overlap for d in decided])
        if weights is None or abs(row["f1"] / 2 - cut) < 1e-3:
            break
        cut = row["f1"] / 2
    return {"verifier": weights, "accept_probability": round(cut, 4), **row}
