"""Tests of vessel4d.graph.spatial_coherence_filter (the paper's Eqs. 6-8).

The reference implementation below follows the specification literally with plain
Python loops over frames, vertices and neighbours; it shares no code with the
vectorised implementation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from graphs import ring_grid_edges
from vessel4d.graph import spatial_coherence_filter


# --------------------------------------------------------------- reference model


def _norm(v) -> float:
    return math.sqrt(sum(c * c for c in v))


def _median(values) -> float:
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def reference_scf(vertices, edges, present=None, alpha=0.1, kappa=2.5, iterations=1,
                  robust=True, eps=1e-12):
    """Literal, loop-based implementation of the specification."""
    vertices = np.asarray(vertices, dtype=float)
    T, K, _ = vertices.shape
    edges = [(int(i), int(j)) for i, j in edges]
    neighbours = {k: [] for k in range(K)}
    for i, j in edges:
        neighbours[i].append(j)
        neighbours[j].append(i)
    if present is None:
        present = np.ones((T, K), dtype=bool)
    out = vertices.copy()
    for t in range(1, T):
        u = [[vertices[t, k, c] - vertices[0, k, c] for c in range(3)] for k in range(K)]
        # robust scale from the UNFILTERED displacements, once per frame
        r0 = [_norm([u[i][c] - u[j][c] for c in range(3)]) for i, j in edges]
        med = _median(r0)
        s = _median([abs(r - med) for r in r0]) + eps
        tau = kappa * s
        for _ in range(iterations):
            new_u = [list(row) for row in u]
            for k in range(K):
                if not present[t, k] or not neighbours[k]:
                    continue
                num = [0.0, 0.0, 0.0]
                den = 0.0
                for j in neighbours[k]:
                    r = _norm([u[k][c] - u[j][c] for c in range(3)])
                    if robust:
                        w = 1.0 if r <= tau else tau / (r + eps)
                    else:
                        w = 1.0
                    den += w
                    for c in range(3):
                        num[c] += w * u[j][c]
                for c in range(3):
                    new_u[k][c] = (1 - alpha) * u[k][c] + alpha * num[c] / (den + eps)
            u = new_u  # Jacobi: all vertices updated from the previous iterate
        for k in range(K):
            for c in range(3):
                out[t, k, c] = vertices[0, k, c] + u[k][c]
    return out


# ----------------------------------------------------------------------- helpers


def random_graph_case(seed: int = 0, T: int = 4, K: int = 12):
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-2, 2, size=(K, 3))
    vertices = x0[None] + np.cumsum(rng.normal(scale=0.3, size=(T, K, 3)), axis=0)
    vertices[0] = x0
    # heavy-tailed outliers so that the Huber weights are exercised
    vertices[2, 3] += np.array([3.0, -2.0, 1.0])
    vertices[3, 7] += np.array([-4.0, 0.0, 2.0])
    edges = set()
    for k in range(K - 1):  # vertex K-1 stays isolated
        for j in rng.choice(K - 1, size=3, replace=False):
            if j != k:
                edges.add((min(k, int(j)), max(k, int(j))))
    edges = np.array(sorted(edges), dtype=np.int64)
    assert K - 1 not in set(edges.ravel())
    present = np.ones((T, K), dtype=bool)
    present[1, [0, 5]] = False
    present[2, 3] = False
    present[3, [1, 2, 9]] = False
    return vertices, edges, present


def tube_case(n_rings: int = 8, per_ring: int = 12, radius: float = 2.0, pitch: float = 0.7):
    pts = [(radius * np.cos(th), radius * np.sin(th), pitch * r)
           for r in range(n_rings)
           for th in 2 * np.pi * np.arange(per_ring) / per_ring + 0.2 * r]
    return np.asarray(pts), ring_grid_edges(n_rings, per_ring)


def smooth_field(x0: np.ndarray, t: float) -> np.ndarray:
    """A smooth displacement (mostly a translation, gentle gradient), magnitude ~ t mm."""
    base = np.array([1.0, 0.5, -0.3]) * t
    grad = 0.01 * t * np.stack([x0[:, 2], x0[:, 0], np.zeros(len(x0))], axis=1)
    return base + grad


# ---------------------------------------------------------- (a) vs the reference


@pytest.mark.parametrize("iterations", [1, 3])
@pytest.mark.parametrize("robust", [True, False])
@pytest.mark.parametrize("with_present", [True, False])
def test_matches_reference(iterations, robust, with_present):
    vertices, edges, present = random_graph_case(seed=iterations + 10 * robust)
    p = present if with_present else None
    got = spatial_coherence_filter(vertices, edges, present=p, iterations=iterations,
                                   robust=robust)
    expected = reference_scf(vertices, edges, present=p, iterations=iterations, robust=robust)
    assert got.shape == vertices.shape
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    # it must actually do something (the test would be vacuous otherwise)
    assert np.max(np.abs(got - vertices)) > 1e-3


def test_reference_case_exercises_both_huber_branches():
    vertices, edges, _ = random_graph_case(seed=0)
    for t in range(1, len(vertices)):
        u = vertices[t] - vertices[0]
        r = np.linalg.norm(u[edges[:, 0]] - u[edges[:, 1]], axis=1)
        tau = 2.5 * np.median(np.abs(r - np.median(r)))
        assert np.any(r > tau) and np.any(r <= tau)


def test_scale_computed_once_not_per_iteration():
    # Three iterations differ from three chained single-iteration calls (which would
    # re-estimate the MAD scale from the partly filtered field each time).
    vertices, edges, present = random_graph_case(seed=3)
    once = spatial_coherence_filter(vertices, edges, present=present, iterations=3)
    chained = vertices.copy()
    for _ in range(3):
        chained = spatial_coherence_filter(chained, edges, present=present, iterations=1)
    np.testing.assert_allclose(once, reference_scf(vertices, edges, present, iterations=3),
                               rtol=0, atol=1e-12)
    assert np.max(np.abs(once - chained)) > 1e-4


@pytest.mark.parametrize("alpha,kappa", [(0.5, 1.0), (0.25, 0.5), (1.0, 2.5)])
def test_matches_reference_other_parameters(alpha, kappa):
    vertices, edges, present = random_graph_case(seed=5, T=4, K=10)
    got = spatial_coherence_filter(vertices, edges, present=present, alpha=alpha, kappa=kappa,
                                   iterations=2)
    expected = reference_scf(vertices, edges, present=present, alpha=alpha, kappa=kappa,
                             iterations=2)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_absent_and_isolated_vertices_unchanged_but_act_as_neighbours():
    vertices, edges, present = random_graph_case(seed=2)
    out = spatial_coherence_filter(vertices, edges, present=present, iterations=3)
    K = vertices.shape[1]
    np.testing.assert_array_equal(out[:, K - 1], vertices[:, K - 1])  # isolated
    for t, k in zip(*np.nonzero(~present)):
        np.testing.assert_array_equal(out[t, k], vertices[t, k])
    # an absent vertex still pulls its neighbours: moving it changes a neighbour
    t, k = 2, 3
    nb = int(edges[edges[:, 0] == k, 1][0]) if np.any(edges[:, 0] == k) else int(
        edges[edges[:, 1] == k, 0][0])
    moved = vertices.copy()
    moved[t, k] += np.array([0.05, 0.0, 0.0])
    out2 = spatial_coherence_filter(moved, edges, present=present, iterations=1)
    if present[t, nb]:
        assert not np.allclose(out2[t, nb], out[t, nb], atol=1e-9)


def test_iterations_zero_and_no_edges_are_identity():
    vertices, edges, present = random_graph_case(seed=3)
    np.testing.assert_array_equal(spatial_coherence_filter(vertices, edges, iterations=0),
                                  vertices)
    np.testing.assert_array_equal(
        spatial_coherence_filter(vertices, np.zeros((0, 2), dtype=int)), vertices)


# ------------------------------------------------------ (b) planted outlier


def test_planted_outlier_pulled_towards_neighbours():
    x0, edges = tube_case()
    T, K = 3, len(x0)
    u = np.stack([smooth_field(x0, t) for t in range(T)])
    outlier = 40
    offset = np.array([2.0, -1.5, 1.0])
    u_noisy = u.copy()
    u_noisy[1:, outlier] += offset
    vertices = x0[None] + u_noisy
    alpha = 0.1

    out1 = spatial_coherence_filter(vertices, edges, alpha=alpha, iterations=1)
    err_before = np.linalg.norm(offset)
    for t in (1, 2):
        err_after = np.linalg.norm((out1[t, outlier] - x0[outlier]) - u[t, outlier])
        # one Jacobi step with alpha = 0.1 removes ~alpha of the error
        assert err_after <= (1 - 0.9 * alpha) * err_before
        assert err_after >= (1 - 1.1 * alpha) * err_before
        others = np.arange(K) != outlier
        change = np.linalg.norm(out1[t, others] - vertices[t, others], axis=1)
        magnitude = np.linalg.norm(u[t, others], axis=1)
        assert np.all(change < 0.01 * magnitude)

    out20 = spatial_coherence_filter(vertices, edges, alpha=alpha, iterations=20)
    for t in (1, 2):
        err_after = np.linalg.norm((out20[t, outlier] - x0[outlier]) - u[t, outlier])
        assert err_after < 0.2 * err_before


def test_robust_weights_protect_neighbours_better_than_plain_laplacian():
    x0, edges = tube_case()
    u = np.stack([smooth_field(x0, t) for t in range(2)])
    outlier = 50
    u[1, outlier] += np.array([0.0, 0.0, 5.0])
    vertices = x0[None] + u
    nbrs = np.unique(edges[(edges == outlier).any(axis=1)])
    nbrs = nbrs[nbrs != outlier]
    robust = spatial_coherence_filter(vertices, edges, iterations=1, robust=True)
    plain = spatial_coherence_filter(vertices, edges, iterations=1, robust=False)
    drift_robust = np.linalg.norm(robust[1, nbrs] - vertices[1, nbrs], axis=1)
    drift_plain = np.linalg.norm(plain[1, nbrs] - vertices[1, nbrs], axis=1)
    assert np.all(drift_robust < drift_plain)
    # plain Laplacian: neighbour moves alpha * (5 mm) / degree towards the outlier (approx.)
    degree = np.bincount(edges.ravel(), minlength=len(x0))
    np.testing.assert_allclose(drift_plain, 0.1 * 5.0 / degree[nbrs], rtol=0.05)


# ------------------------------------------------------- (c) frame 0, (d) fixed point


def test_frame_zero_unchanged_exactly():
    vertices, edges, present = random_graph_case(seed=4)
    for robust in (True, False):
        out = spatial_coherence_filter(vertices, edges, present=present, iterations=5,
                                       robust=robust)
        np.testing.assert_array_equal(out[0], vertices[0])


def test_input_not_modified():
    vertices, edges, present = random_graph_case(seed=6)
    before = vertices.copy()
    spatial_coherence_filter(vertices, edges, present=present, iterations=2)
    np.testing.assert_array_equal(vertices, before)


@pytest.mark.parametrize("robust", [True, False])
def test_uniform_displacement_is_fixed_point(robust):
    x0, edges = tube_case()
    shifts = np.array([[0, 0, 0], [0.5, -1.0, 2.0], [3.0, 0.0, -0.25]])
    vertices = np.stack([x0 + s for s in shifts])
    out = spatial_coherence_filter(vertices, edges, iterations=10, robust=robust)
    np.testing.assert_allclose(out, vertices, rtol=0, atol=1e-9)


def test_input_validation():
    vertices, edges, present = random_graph_case(seed=7)
    with pytest.raises(ValueError):
        spatial_coherence_filter(vertices[0], edges)
    with pytest.raises(ValueError):
        spatial_coherence_filter(vertices, np.array([[0, 99]]))
    with pytest.raises(ValueError):
        spatial_coherence_filter(vertices, edges, present=present[:, :-1])
    with pytest.raises(ValueError):
        spatial_coherence_filter(vertices, edges, iterations=-1)


@pytest.mark.parametrize("frames_per_chunk", [1, 2, 3])
def test_result_independent_of_internal_frame_chunking(monkeypatch, frames_per_chunk):
    # Long sequences are processed in blocks of frames; the block size must not
    # change the result. (If the internal knob is renamed, this still checks the
    # reference on a longer sequence.)
    import vessel4d.graph.coherence as coherence

    vertices, edges, present = random_graph_case(seed=8, T=7)
    monkeypatch.setattr(coherence, "_EDGE_FRAMES_PER_CHUNK", frames_per_chunk * len(edges),
                        raising=False)
    got = spatial_coherence_filter(vertices, edges, present=present, iterations=2)
    expected = reference_scf(vertices, edges, present=present, iterations=2)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
