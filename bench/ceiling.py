"""What the world permits: oracle ceilings for pose and for the overlap decision.

    python -m bench.ceiling --data DIR [--checkpoint CKPT] [--max-pairs N] --out DIR

On the test split:
1. How many true correspondences the overlapping pairs have. A pair with one shared object
   carries no geometric evidence and one with two only a distance check, so these counts
   bound what any matcher can verify.
2. Oracle pose: the geometric estimator (nope.geometry.ransac_pose) on the TRUE matches,
   by number of matches. This is the floor of the pose error that the sensor noise leaves.
3. Overlap-decision estimate: suppose every pair with at least 3 true matches were decided
   right; the rest (non-overlapping pairs and those with 1 or 2 shared objects) are decided
   by the best threshold on the pair's strongest match probability from the model. Not a
   proof of a bound, but it shows how little evidence the hard pairs carry.
4. The negative evidence of the geometric matcher: where it finds exactly 3 or 4
   consistent matches, the AUC of the co-visible share (nope.geomatch, step 4) and of the
   strongest match probability for telling true overlaps from chance alignments.
Writes ceiling.json and ceiling.png (match counts and oracle pose error per count).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from bench.plots import figure, print_machine, save, write_json
from nope.checkpoint import load_model
from nope.dataset import Dataset
from nope.evaluate import match_probabilities
from nope.geometry import ransac_pose, rotation_error_deg, translation_error


def oracle_pose_errors(pairs) -> dict[int, list[tuple[float, float]]]:
    """(PE m, RE deg) of the estimator on the true matches, keyed by min(#matches, 6)."""
    errors: dict[int, list[tuple[float, float]]] = {}
    for pair in pairs:
        true = pair.correspondences()
        if not pair.overlap or len(true) < 2:
            continue
        est = ransac_pose(pair.mate.positions[true[:, 1]], pair.ego.positions[true[:, 0]])
        pe = float(translation_error(est.pose, pair.relative_pose))
        re = float(rotation_error_deg(est.pose[3:], pair.relative_pose[3:]))
        errors.setdefault(min(len(true), 6), []).append((pe, re))
    return errors


def auc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve of `scores` for boolean `labels` (ties count half)."""
    pos, neg = int(labels.sum()), int((~labels).sum())
    if not pos or not neg:
        return None
    greater = (scores[labels][:, None] > scores[~labels][None, :]).sum()
    ties = (scores[labels][:, None] == scores[~labels][None, :]).sum()
    return float((greater + 0.5 * ties) / (pos * neg))


def covisibility_evidence(pairs, probs, conf: dict) -> dict[str, dict]:
    """Where the geometric matcher finds exactly 3 or 4 consistent matches, how well the
    co-visible share and the strongest match probability tell true overlaps from chance."""
    from nope.geomatch import graph_matches

    found = [graph_matches(p.ego, p.mate, P, conf, decided=False) for p, P in zip(pairs, probs)]
    count = np.array([f.num_inliers for f in found])
    share = np.array([f.covisible_share for f in found])
    strongest = np.array([P.max() if P.size else 0.0 for P in probs])
    truth = np.array([p.overlap for p in pairs], bool)
    out = {}
    for k in (3, 4):
        at = count == k
        out[str(k)] = {
            "pairs": int(at.sum()),
            "overlapping": int((at & truth).sum()),
            "auc_covisible_share": auc(share[at], truth[at]),
            "auc_strongest_probability": auc(strongest[at], truth[at]),
        }
    return out


def best_threshold_accuracy(values: np.ndarray, labels: np.ndarray) -> float:
    """Accuracy of the best rule `value > t` (t may reject everything)."""
    order = np.argsort(values)
    v, y = values[order], labels[order]
    # Predicting positive above position i: negatives below and positives above are right.
    below_neg = np.r_[0, np.cumsum(~y)]
    above_pos = y.sum() - np.r_[0, np.cumsum(y)]
    right = below_neg + above_pos
    valid = np.r_[True, v[1:] != v[:-1], True]  # cut only between distinct values
    return float(right[valid].max() / len(y)) if len(y) else 1.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="dataset directory (its test split)")
    parser.add_argument("--checkpoint", help="model for the match probabilities (default: shipped)")
    parser.add_argument("--max-pairs", type=int)
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="200 pairs")
    args = parser.parse_args(argv)
    info = print_machine()
    dataset = Dataset(args.data, "test")
    count = min(200 if args.quick else args.max_pairs or len(dataset), len(dataset))
    pairs = [dataset[k] for k in range(count)]
    overlap = np.array([p.overlap for p in pairs], bool)
    shared = np.array([len(p.correspondences()) for p in pairs])

    counts = {str(k): float(np.mean(shared[overlap] == k)) for k in range(1, 6)}
    counts["6+"] = float(np.mean(shared[overlap] >= 6))
    errors = oracle_pose_errors(pairs)
    oracle = {
        (str(k) if k < 6 else "6+"): {
            "pairs": len(v),
            "pe_median_m": float(np.median([e[0] for e in v])),
            "re_median_deg": float(np.median([e[1] for e in v])),
        }
        for k, v in sorted(errors.items())
    }
    three_plus = [e for k, v in errors.items() if k >= 3 for e in v]
    model, _ = load_model(args.checkpoint)
    probs = match_probabilities(model.compile(), pairs)
    strongest = np.array([p.max() if p.size else 0.0 for p in probs])
    evidence = covisibility_evidence(pairs, probs, model.conf.geomatch)
    hard = shared < 3  # non-overlapping, or 1 or 2 shared objects
    hard_accuracy = best_threshold_accuracy(strongest[hard], overlap[hard])
    result = {
        "machine": info,
        "pairs": count,
        "overlapping": int(overlap.sum()),
        "share_of_overlapping_pairs_by_true_matches": counts,
        "oracle_pose_by_true_matches": oracle,
        "oracle_pose_3plus": {
            "pe_median_m": float(np.median([e[0] for e in three_plus])) if three_plus else None,
            "re_median_deg": float(np.median([e[1] for e in three_plus])) if three_plus else None,
        },
        "hard_pairs": int(hard.sum()),
        "hard_pairs_overlapping": int((hard & overlap).sum()),
        "hard_pairs_best_accuracy": hard_accuracy,
        "hard_pairs_always_no_accuracy": float(np.mean(~overlap[hard])) if hard.any() else 1.0,
        "overlap_accuracy_estimate": float((hard_accuracy * hard.sum() + (~hard).sum()) / count),
        "covisibility_evidence_by_consistent_matches": evidence,
    }
    print(f"{count} test pairs, {overlap.sum()} overlapping")
    print(
        "overlapping pairs by true matches: "
        + ", ".join(f"{k}: {v:.3f}" for k, v in counts.items())
    )
    for k, row in oracle.items():
        print(
            f"  oracle pose with {k:>2s} true matches ({row['pairs']:4d} pairs): "
            f"PE median {row['pe_median_m']:.2f} m, RE median {row['re_median_deg']:.2f} deg"
        )
    print(
        f"hard pairs (< 3 true matches): {hard.sum()}, of which {(hard & overlap).sum()} "
        f"overlap; best threshold on the strongest match probability: {hard_accuracy:.3f} "
        f"(always 'no': {result['hard_pairs_always_no_accuracy']:.3f}); overlap accuracy "
        f"estimate with every other pair right: {result['overlap_accuracy_estimate']:.3f}"
    )
    for k, row in evidence.items():
        print(
            f"pairs where the matcher finds {k} consistent matches: {row['pairs']} "
            f"({row['overlapping']} overlap); AUC of the co-visible share "
            f"{_fmt(row['auc_covisible_share'])}, of the strongest probability "
            f"{_fmt(row['auc_strongest_probability'])}"
        )
    out = Path(args.out)
    write_json(out / "ceiling.json", result)
    fig, (left, right) = figure(1, 2)
    left.bar(list(counts), list(counts.values()), color="tab:blue")
    left.set_xlabel("true correspondences in an overlapping pair")
    left.set_ylabel("share of overlapping pairs")
    keys = list(oracle)
    right.plot(keys, [oracle[k]["pe_median_m"] for k in keys], "o-", label="PE median (m)")
    right.plot(keys, [oracle[k]["re_median_deg"] for k in keys], "s-", label="RE median (deg)")
    right.axhline(1.0, color="grey", lw=0.8, ls="--")
    right.set_xlabel("true correspondences")
    right.set_title("pose from the true matches")
    right.legend()
    save(fig, out / "ceiling.png")
    print(f"wrote {out / 'ceiling.json'} and {out / 'ceiling.png'}")
    return 0


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


if __name__ == "__main__":
    sys.exit(main())
