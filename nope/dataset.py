"""Pairs of observations with ground truth, and the on-disk dataset format (docs/dataset-format.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nope.graph import ObservationGraph


@dataclass
class PairRecord:
    """An (ego, teammate) pair of observations taken at the same instant, with ground truth."""

    ego: ObservationGraph
    mate: ObservationGraph
    ego_object_ids: np.ndarray  # [N] int64 world object id per ego node, -1 = false positive
    mate_object_ids: np.ndarray  # [M] int64, same for the teammate's nodes
    relative_pose: np.ndarray  # [7] teammate pose in the ego frame (t, q as w, x, y, z)
    overlap: bool  # at least one true object seen by both (the paper's rule)
    hard_negative: bool = False  # non-overlapping, yet both see look-alike objects

    def correspondences(self) -> np.ndarray:
        """True matches as [K x 2] (ego node, mate node) index pairs."""
        return true_correspondences(self.ego_object_ids, self.mate_object_ids)


def true_correspondences(ego_ids: np.ndarray, mate_ids: np.ndarray) -> np.ndarray:
    """Index pairs (i, j) with ego_ids[i] == mate_ids[j] >= 0: [K x 2] int64."""
    ego_ids, mate_ids = np.asarray(ego_ids), np.asarray(mate_ids)
    same = (ego_ids[:, None] == mate_ids[None, :]) & (ego_ids[:, None] >= 0)
    return np.argwhere(same).astype(np.int64).reshape(-1, 2)
