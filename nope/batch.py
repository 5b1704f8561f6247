"""Collate observation graphs into dense, padded, masked batches for the NOPE model.

Every pair becomes rows of fixed-size tensors padded to the largest graph in the batch:

    ego_positions     [B x N x 3] float  metres, ego frame (0 on padding)
    ego_features      [B x N x D] float  unit-norm visual features (0 on padding)
    ego_class_ids     [B x N]     long   (-1 on padding)
    ego_confidences   [B x N]     float  (0 on padding)
    ego_mask          [B x N]     bool   True on real nodes
    ego_adjacency     [B x N x N] float  A_ij = ||v_i - v_j|| on Delaunay edges, else 0
    ego_edge_mask     [B x N x N] bool   Delaunay neighbours plus the node itself
    ego_num_nodes     [B]         long
    ego_noise         [B x 2]     float  declared (depth_rel_sigma, bearing_sigma_deg); NaN if none
    ego_up            [B x 3]     float  declared up direction (nope.gravity); NaN if none
    (and the same `mate_*` keys with M in place of N)

and, from `collate` only (ground truth):

    gt_assignment     [B x N x M] float  Y*_ij = 1 when ego node i and mate node j are one object
    relative_pose     [B x 7]     float  the mate's pose in the ego frame (t, q as w, x, y, z)
    overlap           [B]         bool
    hard_negative     [B]         bool

Node order is kept as the graph stores it. The low-level network's learned index embedding
U[i] (paper eq. 8) gives node i a meaning only if "the i-th node" is chosen the same way in
every graph, so the order must be deterministic and content based. The dataset writer sorts
nodes; `canonical_order` gives the reference rule (range from the sensor, then bearing) for
callers building graphs themselves, and `canonicalize` applies it to a pair.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from nope.dataset import PairRecord
from nope.graph import ObservationGraph
from nope.sensor_noise import SensorNoise


def declared_noise(data: dict[str, Tensor], side: str, k: int) -> SensorNoise | None:
    """Pair k's declared noise on `side` ("ego" or "mate"), as its graph carried it."""
    depth, bearing = data[f"{side}_noise"][k].tolist()
    return None if math.isnan(depth) else SensorNoise(depth, bearing)


def declared_up(data: dict[str, Tensor], side: str, k: int) -> np.ndarray | None:
    """Pair k's declared up vector on `side` ("ego" or "mate"), as its graph carried it."""
    up = data[f"{side}_up"][k].numpy()
    return None if np.isnan(up[0]) else up


def canonical_order(graph: ObservationGraph) -> np.ndarray:
    """Node indices [N] sorted by range from the sensor, then bearing, then original index.

    Range and bearing are the natural sensor-centric keys: both are measured in the
    observer's own frame, so the order does not depend on any global frame. Ranges are
    rounded to millimetres so that float noise does not make near-ties arbitrary.
    """
    p = graph.positions.astype(np.float64)
    rng = np.round(np.linalg.norm(p, axis=1), 3)
    bearing = np.round(np.arctan2(p[:, 1], p[:, 0]), 6)
    # np.lexsort sorts by the last key first.
    return np.lexsort((np.arange(len(p)), bearing, rng)).astype(np.int64)


def canonicalize(pair: PairRecord) -> PairRecord:
    """The same pair with both graphs (and their object ids) in `canonical_order`."""
    ego_order, mate_order = canonical_order(pair.ego), canonical_order(pair.mate)
    return PairRecord(
        ego=pair.ego.subgraph(ego_order),
        mate=pair.mate.subgraph(mate_order),
        ego_object_ids=np.asarray(pair.ego_object_ids)[ego_order],
        mate_object_ids=np.asarray(pair.mate_object_ids)[mate_order],
        relative_pose=pair.relative_pose,
        overlap=pair.overlap,
        hard_negative=pair.hard_negative,
    )


def _truncate(graph: ObservationGraph, max_nodes: int | None) -> tuple[ObservationGraph, bool]:
    """Keep the first `max_nodes` nodes in graph order (the nearest, in canonical order)."""
    if max_nodes is None or graph.num_nodes <= max_nodes:
        return graph, False
    return graph.subgraph(np.arange(max_nodes)), True


def _pad_graphs(graphs: Sequence[ObservationGraph], prefix: str) -> dict[str, Tensor]:
    """Dense padded tensors for one side (ego or mate) of the batch."""
    b = len(graphs)
    n = max((g.num_nodes for g in graphs), default=0)
    dims = {g.feature_dim for g in graphs if g.num_nodes > 0} or {graphs[0].feature_dim}
    if len(dims) != 1:
        raise ValueError(f"{prefix} graphs disagree on the feature width: {sorted(dims)}")
    d = dims.pop()
    positions = np.zeros((b, n, 3), np.float32)
    features = np.zeros((b, n, d), np.float32)
    class_ids = np.full((b, n), -1, np.int64)
    confidences = np.zeros((b, n), np.float32)
    mask = np.zeros((b, n), bool)
    adjacency = np.zeros((b, n, n), np.float32)
    edge_mask = np.zeros((b, n, n), bool)
    noise = np.full((b, 2), np.nan, np.float32)
    up = np.full((b, 3), np.nan, np.float64)
    for k, g in enumerate(graphs):
        if g.noise is not None:
            noise[k] = g.noise.depth_rel_sigma, g.noise.bearing_sigma_deg
        if g.up is not None:
            up[k] = g.up
        m = g.num_nodes
        if m == 0:
            continue  # an empty graph is all padding (its feature width may even differ)
        positions[k, :m] = g.positions
        features[k, :m] = g.features
        class_ids[k, :m] = g.class_ids
        confidences[k, :m] = g.confidences
        mask[k, :m] = True
        i, j = g.edges[:, 0], g.edges[:, 1]
        lengths = g.edge_lengths
        adjacency[k, i, j] = adjacency[k, j, i] = lengths
        edge_mask[k, i, j] = edge_mask[k, j, i] = True
        diag = np.arange(m)
        edge_mask[k, diag, diag] = True  # every node attends to itself (A_ii = 0)
    return {
        f"{prefix}_positions": torch.from_numpy(positions),
        f"{prefix}_features": torch.from_numpy(features),
        f"{prefix}_class_ids": torch.from_numpy(class_ids),
        f"{prefix}_confidences": torch.from_numpy(confidences),
        f"{prefix}_mask": torch.from_numpy(mask),
        f"{prefix}_adjacency": torch.from_numpy(adjacency),
        f"{prefix}_edge_mask": torch.from_numpy(edge_mask),
        f"{prefix}_num_nodes": torch.from_numpy(mask.sum(1).astype(np.int64)),
        f"{prefix}_noise": torch.from_numpy(noise),
        f"{prefix}_up": torch.from_numpy(up),
    }


def collate_graphs(
    ego_graphs: Sequence[ObservationGraph],
    mate_graphs: Sequence[ObservationGraph],
    max_nodes: int | None = None,
) -> dict[str, Tensor]:
    """Batch (ego, mate) graph pairs for inference, without ground truth.

    Graphs larger than `max_nodes` keep their first `max_nodes` nodes (edges rebuilt).
    """
    if len(ego_graphs) != len(mate_graphs):
        raise ValueError(f"{len(ego_graphs)} ego graphs but {len(mate_graphs)} mate graphs")
    if len(ego_graphs) == 0:
        raise ValueError("cannot collate an empty batch")
    egos = [_truncate(g, max_nodes)[0] for g in ego_graphs]
    mates = [_truncate(g, max_nodes)[0] for g in mate_graphs]
    return {**_pad_graphs(egos, "ego"), **_pad_graphs(mates, "mate")}


def collate(pairs: Sequence[PairRecord], max_nodes: int | None = None) -> dict[str, Tensor]:
    """Batch pairs with their ground truth (see the module docstring for the keys).

    When truncation by `max_nodes` drops every shared object of an overlapping pair, its
    overlap label becomes False: the label must describe the graphs the model sees.
    """
    if len(pairs) == 0:
        raise ValueError("cannot collate an empty batch")
    egos, mates, overlap, gts = [], [], [], []
    for p in pairs:
        ego, cut_ego = _truncate(p.ego, max_nodes)
        mate, cut_mate = _truncate(p.mate, max_nodes)
        ego_ids = np.asarray(p.ego_object_ids, np.int64)[: ego.num_nodes]
        mate_ids = np.asarray(p.mate_object_ids, np.int64)[: mate.num_nodes]
        gt = (ego_ids[:, None] == mate_ids[None, :]) & (ego_ids[:, None] >= 0)
        egos.append(ego)
        mates.append(mate)
        gts.append(gt)
        overlap.append(bool(p.overlap) and (bool(gt.any()) or not (cut_ego or cut_mate)))
    data = {**_pad_graphs(egos, "ego"), **_pad_graphs(mates, "mate")}
    n, m = data["ego_mask"].shape[1], data["mate_mask"].shape[1]
    assignment = np.zeros((len(pairs), n, m), np.float32)
    for k, gt in enumerate(gts):
        assignment[k, : gt.shape[0], : gt.shape[1]] = gt
    data["gt_assignment"] = torch.from_numpy(assignment)
    poses = np.stack([np.asarray(p.relative_pose, np.float32).reshape(7) for p in pairs])
    data["relative_pose"] = torch.from_numpy(poses)
    data["overlap"] = torch.tensor(overlap, dtype=torch.bool)
    data["hard_negative"] = torch.tensor([bool(p.hard_negative) for p in pairs])
    return data
