"""The observation graph G(V, F, E) of the paper (section III-A).

Nodes are detected objects: a 3D position in metres in the observing vehicle's frame
(x forward, y left, z up), a unit-norm visual feature, a class id and a detection
confidence. Edges come from Delaunay triangulation and carry the absolute Euclidean
distance between their end points, never normalized per graph, so that the ego and a
teammate share one metric scale.

Why the triangulation runs on the ground plane (x, y) and not in 3D: road objects sit
within a few metres of the ground, so their 3D hull is a thin slab. A 3D Delaunay of
near-coplanar points is numerically fragile (Qhull fails or returns slivers joining
far-apart objects) and its tetrahedra carry little information. The 2D triangulation of
the bird's-eye layout is stable, planar (about 3N edges) and matches how objects neighbour
each other on the road. Edge lengths are still measured in 3D.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, QhullError

from nope.sensor_noise import SensorNoise

FEATURE_DIM = 384  # width of DINOv2 ViT-S/14, which the appearance model stands in for


def delaunay_edges(positions: np.ndarray) -> np.ndarray:
    """Undirected Delaunay edges of the ground-plane layout of `positions` [N x 3].

    Returns [E x 2] int64 with i < j, sorted lexicographically, so the result is a pure
    function of the positions (the codec relies on this to rebuild edges exactly).
    Degenerate layouts never raise: 0 or 1 node gives no edge, 2 nodes one edge, and
    collinear or coincident layouts fall back to a path along the layout's main axis.
    Nodes that Qhull leaves out (exact duplicates) are joined to their nearest node.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = len(positions)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    xy = positions[:, :2]
    pairs: set[tuple[int, int]] = set()
    try:
        if n < 3:
            raise QhullError("too few points")
        simplices = Delaunay(xy).simplices
    except (QhullError, ValueError):
        simplices = None
    if simplices is None or len(simplices) == 0:
        pairs.update(_path_edges(xy))
    else:
        for a, b in ((0, 1), (1, 2), (0, 2)):
            i, j = simplices[:, a], simplices[:, b]
            pairs.update(zip(np.minimum(i, j).tolist(), np.maximum(i, j).tolist()))
        used = np.zeros(n, dtype=bool)
        used[simplices.ravel()] = True
        for i in np.flatnonzero(~used).tolist():
            distances = np.linalg.norm(xy - xy[i], axis=1)
            distances[i] = np.inf
            distances[~used] = np.inf  # join to the triangulated part, never chain duplicates
            j = int(np.argmin(distances))
            pairs.add((min(i, j), max(i, j)))
    return np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)


def _path_edges(xy: np.ndarray) -> list[tuple[int, int]]:
    """Chain the points in order along their principal axis (ties broken by index)."""
    centred = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    order = np.lexsort((np.arange(len(xy)), centred @ vt[0]))
    return [(min(a, b), max(a, b)) for a, b in zip(order[:-1].tolist(), order[1:].tolist())]


class ObservationGraph:
    """One vehicle's observation as an object graph; all arrays share the node axis N.

    positions   [N x 3] float32, metres, observer frame (x forward, y left, z up)
    features    [N x D] float32, unit norm
    class_ids   [N] int64
    confidences [N] float32 in [0, 1]
    edges       [E x 2] int64 with i < j; Delaunay of the positions unless given
    noise       the sensor's declared position noise (nope.sensor_noise), or None
    up          [3] the world's up direction in the observer's frame, as its IMU says
                (nope.gravity), or None
    """

    def __init__(
        self,
        positions: np.ndarray,
        features: np.ndarray,
        class_ids: np.ndarray,
        confidences: np.ndarray,
        edges: np.ndarray | None = None,
        noise: SensorNoise | None = None,
        up: np.ndarray | None = None,
    ):
        self.positions = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
        n = len(self.positions)
        self.features = np.ascontiguousarray(features, dtype=np.float32)
        if self.features.ndim != 2:
            raise ValueError(f"features must be [N x D], got shape {self.features.shape}")
        self.class_ids = np.asarray(class_ids, dtype=np.int64).reshape(-1)
        self.confidences = np.asarray(confidences, dtype=np.float32).reshape(-1)
        if not (len(self.features) == len(self.class_ids) == len(self.confidences) == n):
            raise ValueError(
                f"node arrays disagree on N: positions {n}, features {len(self.features)}, "
                f"class_ids {len(self.class_ids)}, confidences {len(self.confidences)}"
            )
        if edges is not None:
            edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
            if len(edges) and (edges.min() < 0 or edges.max() >= n):
                raise ValueError(f"edge index out of range for {n} nodes")
        self._edges = edges
        self.noise = noise
        self.up = None if up is None else np.asarray(up, np.float64).reshape(3)

    @classmethod
    def from_checked(
        cls,
        positions: np.ndarray,
        features: np.ndarray,
        class_ids: np.ndarray,
        confidences: np.ndarray,
        edges: np.ndarray | None = None,
        noise: SensorNoise | None = None,
        up: np.ndarray | None = None,
    ) -> ObservationGraph:
        """The graph of arrays that already are what __init__ makes of its inputs (C-ordered
        float32 [N x 3] and [N x D], int64 [N], float32 [N], edges None or int64 [E x 2] in
        range), without converting or checking them again: for a caller that has checked
        them (codec.decode, where those no-op conversions took 4.5 us, 5 % of a sign packet)."""
        graph = cls.__new__(cls)
        graph.positions, graph.features = positions, features
        graph.class_ids, graph.confidences = class_ids, confidences
        graph._edges, graph.noise, graph.up = edges, noise, up
        return graph

    @property
    def edges(self) -> np.ndarray:
        # A pure function of the positions, so built only when asked for: datasets and
        # packets never store edges, and many observations are never triangulated.
        if self._edges is None:
            self._edges = delaunay_edges(self.positions)
        return self._edges

    def __repr__(self) -> str:
        return f"ObservationGraph(nodes={self.num_nodes}, feature_dim={self.feature_dim})"

    @property
    def num_nodes(self) -> int:
        return len(self.positions)

    @property
    def feature_dim(self) -> int:
        return self.features.shape[1]

    @property
    def edge_lengths(self) -> np.ndarray:
        """A_ij = ||v_i - v_j|| in absolute metres, one per edge: [E] float32."""
        i, j = self.edges[:, 0], self.edges[:, 1]
        return np.linalg.norm(self.positions[i] - self.positions[j], axis=1).astype(np.float32)

    def adjacency(self) -> np.ndarray:
        """Dense symmetric distance matrix [N x N], 0 where there is no edge."""
        a = np.zeros((self.num_nodes, self.num_nodes), dtype=np.float32)
        i, j = self.edges[:, 0], self.edges[:, 1]
        a[i, j] = a[j, i] = self.edge_lengths
        return a

    def subgraph(self, keep: np.ndarray) -> ObservationGraph:
        """The graph on the nodes `keep` (indices), with its edges rebuilt."""
        keep = np.asarray(keep, dtype=np.int64)
        return ObservationGraph(
            self.positions[keep],
            self.features[keep],
            self.class_ids[keep],
            self.confidences[keep],
            noise=self.noise,
            up=self.up,
        )

    @classmethod
    def empty(cls, feature_dim: int = FEATURE_DIM) -> ObservationGraph:
        return cls(np.zeros((0, 3)), np.zeros((0, feature_dim)), np.zeros(0), np.zeros(0))
