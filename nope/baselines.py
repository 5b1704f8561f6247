"""Learning-free baselines that run on the same graphs as NOPE."""

from __future__ import annotations

import numpy as np

from nope.graph import ObservationGraph


def appearance_similarity(ego: ObservationGraph, mate: ObservationGraph) -> np.ndarray:
    """Cosine similarity of the node features [N x M] (features are unit norm)."""
    if ego.num_nodes == 0 or mate.num_nodes == 0:
        return np.zeros((ego.num_nodes, mate.num_nodes), dtype=np.float32)
    return ego.features @ mate.features.T
