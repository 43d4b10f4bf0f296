"""Tests of vessel4d.graph Delaunay edge construction and cluster tracking.

Delaunay candidates are checked against a brute-force set built directly from
scipy.spatial.Delaunay simplices; pruning statistics against np.mean / np.std
(ddof 0); centroids against per-cluster Python loops.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import Delaunay

from vessel4d.graph import (
    EdgePruning,
    delaunay_candidates,
    delaunay_edges,
    prune_edges,
    track_clusters,
)


# ----------------------------------------------------------------------- helpers


def brute_candidates(points) -> set[tuple[int, int]]:
    pairs = set()
    for simplex in Delaunay(points).simplices:
        for a, b in itertools.combinations(simplex.tolist(), 2):
            pairs.add((min(a, b), max(a, b)))
    return pairs


def tube_points(seed=0, n_rings=6, per_ring=9):
    rng = np.random.default_rng(seed)
    pts = []
    for r in range(n_rings):
        for k in range(per_ring):
            th = 2 * np.pi * k / per_ring + rng.uniform(-0.1, 0.1)
            rad = 2.0 + rng.uniform(-0.05, 0.05)
            pts.append((rad * np.cos(th), rad * np.sin(th), 0.8 * r + rng.uniform(-0.1, 0.1)))
    return np.asarray(pts)


def bipyramid(h: float) -> np.ndarray:
    """Equilateral triangle (circumradius 1) in z = 0 plus apexes at z = +-h."""
    tri = [(np.cos(a), np.sin(a), 0.0) for a in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)]
    return np.array(tri + [(0.0, 0.0, h), (0.0, 0.0, -h)])


def assert_canonical(edges):
    edges = np.asarray(edges)
    assert edges.ndim == 2 and edges.shape[1] == 2
    assert edges.dtype.kind == "i"
    assert np.all(edges[:, 0] < edges[:, 1])
    rows = [tuple(r) for r in edges.tolist()]
    assert rows == sorted(rows)
    assert len(set(rows)) == len(rows)


# --------------------------------------------------------------------- Delaunay


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_candidates_equal_brute_force(seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(40, 3))
    cand = delaunay_candidates(points)
    assert_canonical(cand)
    assert {tuple(r) for r in cand.tolist()} == brute_candidates(points)


def test_candidates_on_tube():
    points = tube_points()
    cand = delaunay_candidates(points)
    assert_canonical(cand)
    assert {tuple(r) for r in cand.tolist()} == brute_candidates(points)


@pytest.mark.parametrize("gamma", [0.0, 0.25, 1.0, -0.5])
def test_prune_threshold_is_mean_plus_gamma_std(gamma):
    points = tube_points(seed=3)
    cand = sorted(brute_candidates(points))
    lengths = np.array([np.linalg.norm(points[i] - points[j]) for i, j in cand])
    mean, std = lengths.mean(), np.std(lengths, ddof=0)
    threshold = mean + gamma * std
    result = prune_edges(points, np.array(cand), gamma=gamma)
    assert isinstance(result, EdgePruning)
    assert result.n_candidates == len(cand)
    assert result.mean_mm == pytest.approx(mean, rel=1e-12)
    assert result.std_mm == pytest.approx(std, rel=1e-12)
    assert result.threshold_mm == pytest.approx(threshold, rel=1e-12)
    expected = [e for e, d in zip(cand, lengths) if d <= threshold]
    assert [tuple(r) for r in result.edges.tolist()] == expected
    got = delaunay_edges(points, gamma=gamma)
    assert_canonical(got)
    assert [tuple(r) for r in got.tolist()] == expected


def test_delaunay_edges_default_gamma_is_quarter():
    points = tube_points(seed=4)
    np.testing.assert_array_equal(delaunay_edges(points), delaunay_edges(points, gamma=0.25))


def test_prune_uses_unique_candidates_statistics():
    # Statistics are over the UNIQUE pairs: an edge shared by several tetrahedra
    # counts once. Brute force with an explicit set.
    rng = np.random.default_rng(9)
    points = rng.uniform(0, 3, size=(25, 3))
    cand = brute_candidates(points)
    lengths = np.array([np.linalg.norm(points[i] - points[j]) for i, j in sorted(cand)])
    thr = lengths.mean() + 0.25 * lengths.std()
    expected = sorted(e for e, d in zip(sorted(cand), lengths) if d <= thr)
    assert [tuple(r) for r in delaunay_edges(points).tolist()] == expected


def test_hand_case_tall_bipyramid():
    # h = 2 > 1: the Delaunay tetrahedralisation is the two tetrahedra sharing the
    # equatorial triangle -> 9 edges (no apex-apex edge). Lengths: 3 x sqrt(3)
    # (triangle) and 6 x sqrt(5) (apex to equator).
    points = bipyramid(2.0)
    cand = delaunay_candidates(points)
    expected_cand = [(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4)]
    assert [tuple(r) for r in cand.tolist()] == expected_cand
    a, b = np.sqrt(3.0), np.sqrt(5.0)
    mean = (3 * a + 6 * b) / 9
    std = np.sqrt(2.0) / 3 * (b - a)  # two-valued population, p = 1/3
    res = prune_edges(points, cand, gamma=0.25)
    assert res.mean_mm == pytest.approx(mean, rel=1e-12)
    assert res.std_mm == pytest.approx(std, rel=1e-12)
    assert res.threshold_mm == pytest.approx(mean + 0.25 * std, rel=1e-12)
    # threshold = a + (2/3 + 0.25 sqrt(2)/3)(b - a) < b: only the triangle survives
    assert [tuple(r) for r in delaunay_edges(points).tolist()] == [(0, 1), (0, 2), (1, 2)]
    # gamma = 1: threshold = a + (2/3 + sqrt(2)/3)(b - a) > b: everything survives
    assert [tuple(r) for r in delaunay_edges(points, gamma=1.0).tolist()] == expected_cand
    # gamma = 0.85 discriminates unique from per-tetrahedron statistics: over the
    # unique pairs threshold = a + 1.067 (b - a) > b (all kept), whereas counting the
    # shared triangle edges twice would give a + 0.925 (b - a) < b (triangle only).
    res85 = prune_edges(points, cand, gamma=0.85)
    assert res85.threshold_mm == pytest.approx(mean + 0.85 * std, rel=1e-12)
    assert [tuple(r) for r in delaunay_edges(points, gamma=0.85).tolist()] == expected_cand


def test_hand_case_flat_bipyramid():
    # h = 0.5 < 1: three tetrahedra around the apex-apex axis -> all 10 pairs.
    points = bipyramid(0.5)
    cand = delaunay_candidates(points)
    assert [tuple(r) for r in cand.tolist()] == list(itertools.combinations(range(5), 2))
    lengths = np.array([np.sqrt(3.0)] * 3 + [np.sqrt(1.25)] * 6 + [1.0])
    thr = lengths.mean() + 0.25 * lengths.std()
    # sqrt(3) > thr > sqrt(1.25): the triangle edges go
    assert np.sqrt(1.25) < thr < np.sqrt(3.0)
    expected = [(0, 3), (0, 4), (1, 3), (1, 4), (2, 3), (2, 4), (3, 4)]
    assert [tuple(r) for r in delaunay_edges(points).tolist()] == expected


def test_coplanar_points_raise():
    rng = np.random.default_rng(0)
    flat = np.column_stack([rng.uniform(size=(10, 2)), np.zeros(10)])
    with pytest.raises(ValueError):
        delaunay_candidates(flat)
    with pytest.raises(ValueError):
        delaunay_edges(flat)
    # a tilted plane too
    tilted = flat @ np.array([[1, 0, 0], [0, 0.6, 0.8], [0, -0.8, 0.6]])
    with pytest.raises(ValueError):
        delaunay_edges(tilted + 3.0)


def test_collinear_points_raise():
    line = np.outer(np.arange(6.0), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        delaunay_edges(line)


@pytest.mark.parametrize("n", [0, 1, 4])
def test_too_few_points_raise(n):
    rng = np.random.default_rng(n)
    with pytest.raises(ValueError):
        delaunay_edges(rng.normal(size=(n, 3)))


def test_non_finite_and_bad_shape_raise():
    pts = np.random.default_rng(0).normal(size=(8, 3))
    pts[2, 1] = np.nan
    with pytest.raises(ValueError):
        delaunay_edges(pts)
    with pytest.raises(ValueError):
        delaunay_edges(np.zeros((8, 2)))


# ---------------------------------------------------------------- track_clusters


def brute_centroids(positions, labels, valid=None):
    T, N, _ = positions.shape
    K = max(labels) + 1
    out = np.full((T, K, 3), np.nan)
    for t in range(T):
        for k in range(K):
            members = [n for n in range(N) if labels[n] == k and (valid is None or valid[t, n])]
            if members:
                out[t, k] = [sum(positions[t, n, c] for n in members) / len(members)
                             for c in range(3)]
    return out


def test_centroids_equal_brute_force():
    rng = np.random.default_rng(0)
    T, N = 4, 30
    positions = rng.normal(size=(T, N, 3))
    labels = rng.integers(-1, 5, size=N)
    labels[:5] = [0, 1, 2, 3, 4]  # every cluster has a member
    vertices, present = track_clusters(positions, labels)
    assert vertices.shape == (T, 5, 3) and vertices.dtype == np.float64
    assert present.shape == (T, 5) and present.dtype == bool and present.all()
    np.testing.assert_allclose(vertices, brute_centroids(positions, labels.tolist()),
                               rtol=0, atol=1e-12)


def test_centroids_with_valid_mask_equal_brute_force():
    rng = np.random.default_rng(1)
    T, N = 5, 40
    positions = rng.normal(size=(T, N, 3))
    labels = rng.integers(0, 6, size=N)
    labels[:6] = np.arange(6)
    valid = rng.uniform(size=(T, N)) > 0.3
    valid[:, :6] = True  # each cluster keeps one member, so all present
    vertices, present = track_clusters(positions, labels, valid=valid)
    assert present.all()
    np.testing.assert_allclose(vertices, brute_centroids(positions, labels.tolist(), valid),
                               rtol=0, atol=1e-12)


def test_missing_cluster_keeps_previous_position():
    rng = np.random.default_rng(2)
    T, N = 6, 12
    positions = rng.normal(size=(T, N, 3))
    labels = np.repeat(np.arange(3), 4)  # cluster 1 = primitives 4..7
    valid = np.ones((T, N), dtype=bool)
    valid[2:4, 4:8] = False  # cluster 1 fully missing in frames 2-3
    valid[1, 4] = False  # partially missing in frame 1
    positions[2:4, 4:8] = np.nan  # NaN at invalid entries must not leak
    positions[1, 4] = np.nan
    vertices, present = track_clusters(positions, labels, valid=valid)
    assert np.isfinite(vertices).all()
    expected_present = np.ones((T, 3), dtype=bool)
    expected_present[2:4, 1] = False
    np.testing.assert_array_equal(present, expected_present)
    frame1 = positions[1, 5:8].mean(axis=0)
    np.testing.assert_allclose(vertices[1, 1], frame1, atol=1e-12)
    np.testing.assert_allclose(vertices[2, 1], frame1, atol=1e-12)
    np.testing.assert_allclose(vertices[3, 1], frame1, atol=1e-12)
    np.testing.assert_allclose(vertices[4, 1], positions[4, 4:8].mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(vertices[:, [0, 2]],
                               brute_centroids(positions, labels.tolist(), valid)[:, [0, 2]],
                               atol=1e-12)


def test_cluster_missing_at_t0_backfills_from_first_present_frame():
    rng = np.random.default_rng(3)
    T, N = 5, 9
    positions = rng.normal(size=(T, N, 3))
    labels = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    valid = np.ones((T, N), dtype=bool)
    valid[0:2, 6:9] = False  # cluster 2 missing in frames 0 and 1
    positions[0:2, 6:9] = np.inf
    vertices, present = track_clusters(positions, labels, valid=valid)
    assert np.isfinite(vertices).all()
    np.testing.assert_array_equal(present[:, 2], [False, False, True, True, True])
    first = positions[2, 6:9].mean(axis=0)
    np.testing.assert_allclose(vertices[0, 2], first, atol=1e-12)
    np.testing.assert_allclose(vertices[1, 2], first, atol=1e-12)
    np.testing.assert_allclose(vertices[2, 2], first, atol=1e-12)
    np.testing.assert_allclose(vertices[3, 2], positions[3, 6:9].mean(axis=0), atol=1e-12)


def test_nan_at_invalid_single_member_does_not_leak():
    positions = np.array([[[0.0, 0, 0], [2.0, 0, 0], [np.nan, np.nan, np.nan], [5.0, 5, 5]],
                          [[1.0, 1, 1], [np.nan, 1, 1], [3.0, 3, 3], [6.0, 6, 6]]])
    labels = np.array([0, 0, 0, 1])
    valid = np.array([[True, True, False, True], [True, False, True, True]])
    vertices, present = track_clusters(positions, labels, valid=valid)
    np.testing.assert_allclose(vertices[0, 0], [1.0, 0, 0])
    np.testing.assert_allclose(vertices[1, 0], [2.0, 2.0, 2.0])
    np.testing.assert_allclose(vertices[:, 1], [[5.0, 5, 5], [6.0, 6, 6]])
    assert present.all()


def test_noise_primitives_ignored():
    positions = np.array([[[0.0, 0, 0], [100.0, 100, 100], [2.0, 0, 0]]])
    vertices, present = track_clusters(positions, np.array([0, -1, 0]))
    np.testing.assert_allclose(vertices, [[[1.0, 0, 0]]])


def test_track_clusters_errors():
    positions = np.zeros((2, 4, 3))
    with pytest.raises(ValueError):
        track_clusters(positions, np.array([0, 0, 1]))  # wrong length
    with pytest.raises(ValueError):
        track_clusters(positions[0], np.array([0, 0, 1, 1]))  # not (T, N, 3)
    with pytest.raises(ValueError):
        track_clusters(positions, np.array([0, 1, 1, 1]),
                       valid=np.array([[False, True, True, True]] * 2))  # never valid
    with pytest.raises(ValueError):
        track_clusters(positions, np.array([0, 0, 1, 1]), valid=np.ones((3, 4), bool))
