"""Correspondence metrics over many pairs: precision, recall and F1 of the matches.

Counting runs over all pairs: a match claimed on a non-overlapping pair is a false
positive, and a true correspondence that is not claimed is a false negative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MatchCounts:
    tp: int = 0
    fp: int = 0
    fn: int = 0

    def add(self, predicted: np.ndarray, true: np.ndarray) -> None:
        """predicted, true: [K x 2] (ego node, mate node) index pairs of one pair."""
        predicted_set = {tuple(p) for p in np.asarray(predicted).reshape(-1, 2).tolist()}
        true_set = {tuple(p) for p in np.asarray(true).reshape(-1, 2).tolist()}
        hits = len(predicted_set & true_set)
        self.tp += hits
        self.fp += len(predicted_set) - hits
        self.fn += len(true_set) - hits

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    def as_dict(self) -> dict[str, float]:
        return {"precision": self.precision, "recall": self.recall, "f1": self.f1}
