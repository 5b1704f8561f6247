"""Summary statistics of a dataset split (what `v2x stats` prints)."""

from __future__ import annotations

import numpy as np

from nope.dataset import Dataset, true_correspondences


def summarize(dataset: Dataset) -> dict:
    """Pairs, overlap and hard-negative shares, objects per view, true correspondences per
    overlapping pair, and the share of objects in overlapping pairs that the other vehicle
    does not see."""
    nodes, matches, non_covisible, real = [], [], 0, 0
    overlap = hard = false_positives = 0
    for shard in dataset.shards():
        a = shard.arrays
        nodes.append(np.diff(a["view_offsets"]))
        overlap += int(a["pair_overlap"].sum())
        hard += int(a["pair_hard_negative"].sum())
        false_positives += int((a["object_ids"] < 0).sum())
        for (ego, mate), is_overlap in zip(a["pair_views"], a["pair_overlap"]):
            ego_ids = a["object_ids"][shard.view_slice(int(ego))]
            mate_ids = a["object_ids"][shard.view_slice(int(mate))]
            k = len(true_correspondences(ego_ids, mate_ids))
            if is_overlap:  # only overlapping pairs say something about covisibility
                matches.append(k)
                count = int((ego_ids >= 0).sum() + (mate_ids >= 0).sum())
                real += count
                non_covisible += count - 2 * k
    pairs = len(dataset)
    nodes = np.concatenate(nodes) if nodes else np.zeros(0)
    negatives = pairs - overlap

    def spread(x: list | np.ndarray) -> dict:
        x = np.asarray(x, dtype=np.float64)
        if not len(x):
            return {"mean": 0.0, "p5": 0.0, "p95": 0.0}
        return {
            "mean": float(x.mean()),
            "p5": float(np.percentile(x, 5)),
            "p95": float(np.percentile(x, 95)),
        }

    return {
        "split": dataset.split,
        "pairs": pairs,
        "views": int(len(nodes)),
        "overlap_fraction": overlap / pairs if pairs else 0.0,
        "objects_per_view": spread(nodes),
        "correspondences_per_overlapping_pair": spread(matches),
        "non_covisible_fraction": non_covisible / real if real else 0.0,
        "false_positive_fraction": false_positives / max(int(nodes.sum()), 1),
        "hard_negative_fraction": hard / negatives if negatives else 0.0,
        "towns": len(dataset.shard_entries),
    }
