"""Issue 2: graphs — construction, the paper's path, and every bad graph's message."""

import numpy as np
import pytest

import petlab


def test_path_graph_quantities():
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4]])
    assert g.N == 4
    np.testing.assert_array_equal(g.laplacian, [[1, -1, 0, 0], [-1, 2, -1, 0], [0, -1, 2, -1], [0, 0, -1, 1]])
    assert g.lambda2 == pytest.approx(2 - np.sqrt(2), rel=1e-12)
    assert g.lambda_max == pytest.approx(2 + np.sqrt(2), rel=1e-12)
    assert g.neighbors(2) == [1, 3]
    np.testing.assert_array_equal(g.neighbor_counts, [1, 2, 2, 1])
    np.testing.assert_array_equal(g.degree, np.diag([1, 2, 2, 1]))
    assert g.edge_list() == [[1, 2], [2, 3], [3, 4]]


def test_adjacency_and_edges_agree():
    g1 = petlab.path_graph(5)
    g2 = petlab.Graph(g1.adjacency)
    np.testing.assert_array_equal(g1.laplacian, g2.laplacian)


def test_ring_with_chords_is_connected_and_sparse():
    g = petlab.ring_with_chords(200, mean_degree=4, seed=1)
    assert g.N == 200
    assert 3.5 < g.neighbor_counts.mean() <= 4.01
    assert g.lambda2 > 0


@pytest.mark.parametrize(
    "adj, match",
    [
        ([[0, 1, 0], [1, 0, 1]], "square"),
        ([[0, 1, 0], [0, 0, 1], [0, 1, 0]], r"not symmetric.*a_12 = 1 but a_21 = 0"),
        ([[1, 1], [1, 0]], r"self loops at agent\(s\) \[1\]"),
        ([[0, -1], [-1, 0]], "negative weight"),
        ([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], r"not connected.*\[3, 4\] cannot be reached"),
        ([[0]], "at least 2 agents"),
        ([[0, np.nan], [np.nan, 0]], "non-finite"),
    ],
)
def test_bad_adjacency_is_named(adj, match):
    with pytest.raises(petlab.PetlabValueError, match=match):
        petlab.Graph(adj)


@pytest.mark.parametrize(
    "edges, agents, match",
    [
        ([[1, 5]], 4, r"agent 5, out of range; agents are numbered 1..4"),
        ([[0, 1]], 4, r"agent 0, out of range"),
        ([[1, 1], [1, 2]], 2, "self loop"),
        ([[1, 2], [2, 1]], 2, "same undirected edge twice"),
        ([[1, 2]], 3, "not connected"),
        ([], 3, "non-empty list of pairs"),
    ],
)
def test_bad_edge_list_is_named(edges, agents, match):
    with pytest.raises(ValueError, match=match):
        petlab.Graph.from_edges(edges, agents=agents)


def test_sparse_lambda2_matches_the_dense_eigensolver():
    g = petlab.ring_with_chords(1500, mean_degree=4, seed=3)
    assert g._lambda2_sparse() == pytest.approx(float(g.laplacian_eigenvalues[1]), rel=1e-9)
    p = petlab.path_graph(60)  # small gap: lambda2 = 2 - 2cos(pi/60)
    assert p._lambda2_sparse() == pytest.approx(2 - 2 * np.cos(np.pi / 60), rel=1e-8)
