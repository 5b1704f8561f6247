import numpy as np
import pytest

from nope.graph import ObservationGraph, delaunay_edges


def graph(positions):
    n = len(positions)
    return ObservationGraph(
        np.asarray(positions, float).reshape(-1, 3), np.ones((n, 4)) / 2, np.zeros(n), np.ones(n)
    )


@pytest.mark.parametrize(
    "n, expected", [(0, []), (1, []), (2, [[0, 1]]), (3, [[0, 1], [0, 2], [1, 2]])]
)
def test_small_graphs(n, expected):
    points = np.array([[0, 0, 0], [10, 0, 1], [0, 10, 2]], float)[:n]
    assert delaunay_edges(points).tolist() == expected


def test_collinear_points_form_a_path_along_the_line():
    points = np.array([[3, 3, 0], [0, 0, 0], [1, 1, 0], [2, 2, 0]], float)
    assert delaunay_edges(points).tolist() == [[0, 3], [1, 2], [2, 3]]


def test_nearly_coplanar_points_triangulate_on_the_ground_plane():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-30, 30, (25, 2))
    points = np.concatenate([xy, rng.normal(0, 1e-6, (25, 1))], axis=1)
    edges = delaunay_edges(points)
    flat = delaunay_edges(np.concatenate([xy, np.zeros((25, 1))], axis=1))
    assert edges.tolist() == flat.tolist()  # height never changes the topology
    # planar triangulation: E <= 3N - 6, and every node is connected
    assert len(edges) <= 3 * 25 - 6
    assert set(edges.ravel().tolist()) == set(range(25))


def test_coincident_points_are_joined_not_dropped():
    points = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 10, 5]], float)  # lamp + light
    edges = delaunay_edges(points)
    assert set(edges.ravel().tolist()) == {0, 1, 2, 3}
    assert [2, 3] in edges.tolist()


def test_edge_lengths_are_absolute_3d_metres():
    points = [[0, 0, 0], [3, 4, 0], [-4, 3, 12]]
    g = graph(points)
    lengths = dict(zip(map(tuple, g.edges.tolist()), g.edge_lengths.tolist()))
    assert lengths[(0, 1)] == pytest.approx(5.0)
    assert lengths[(0, 2)] == pytest.approx(13.0)  # height counts, though topology is 2D
    scaled = graph(np.asarray(points) * 2)
    assert np.allclose(scaled.edge_lengths, 2 * g.edge_lengths)  # never normalized per graph


def test_adjacency_is_symmetric_distance_matrix():
    rng = np.random.default_rng(1)
    g = graph(rng.uniform(0, 50, (12, 3)))
    a = g.adjacency()
    assert np.allclose(a, a.T)
    i, j = g.edges.T
    assert np.allclose(a[i, j], np.linalg.norm(g.positions[i] - g.positions[j], axis=1))
    assert (a > 0).sum() == 2 * len(g.edges)


def test_inconsistent_arrays_are_rejected_by_name():
    with pytest.raises(ValueError, match="disagree on N"):
        ObservationGraph(np.zeros((3, 3)), np.zeros((2, 8)), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="edge index out of range"):
        ObservationGraph(
            np.zeros((2, 3)), np.zeros((2, 8)), np.zeros(2), np.zeros(2), edges=[[0, 2]]
        )


def test_empty_graph():
    g = ObservationGraph.empty()
    assert g.num_nodes == 0 and g.feature_dim == 384
    assert g.edges.shape == (0, 2) and g.edge_lengths.shape == (0,)
