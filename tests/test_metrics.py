"""Tests of vessel4d.metrics: edge stretch, Neo-Hookean stress proxy, ROI summaries.

Every expected value is derived independently: closed forms for uniform stretch
and rigid motion, or plain numpy / Python loops written here.
"""

from __future__ import annotations

import numpy as np
import pytest

from graphs import ring_grid_edges
from vessel4d.metrics import (
    edge_stretch,
    max_median,
    neo_hookean_stress,
    roi_displacement,
    roi_stress,
    sphere_roi,
)

MU = 1.15 / (2.0 * (1.0 + 0.5))  # 0.38333... MPa


# ----------------------------------------------------------------------- helpers


def tube_points(n_rings: int = 6, per_ring: int = 10, radius: float = 2.0, pitch: float = 0.8,
                seed: int = 0) -> np.ndarray:
    """Points on a cylinder surface (axis z), slightly jittered along the surface."""
    rng = np.random.default_rng(seed)
    pts = []
    for r in range(n_rings):
        for k in range(per_ring):
            theta = 2 * np.pi * k / per_ring + rng.uniform(-0.05, 0.05) + 0.3 * r
            z = pitch * r + rng.uniform(-0.05, 0.05)
            pts.append((radius * np.cos(theta), radius * np.sin(theta), z))
    return np.asarray(pts)


def tube_edges(n_rings: int = 6, per_ring: int = 10) -> np.ndarray:
    """Ring-grid graph matching :func:`tube_points`."""
    return ring_grid_edges(n_rings, per_ring)


def rotation(axis, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def brute_stretch(vertices, edges):
    T = len(vertices)
    out = np.empty((T, len(edges)))
    for t in range(T):
        for e, (i, j) in enumerate(edges):
            l_t = np.sqrt(sum((vertices[t, i, c] - vertices[t, j, c]) ** 2 for c in range(3)))
            l_0 = np.sqrt(sum((vertices[0, i, c] - vertices[0, j, c]) ** 2 for c in range(3)))
            out[t, e] = l_t / l_0
    return out


# ------------------------------------------------------------ stretch and stress


def test_hand_value_stress_lambda_1_1():
    sigma = neo_hookean_stress(np.array([[1.1]]), youngs_modulus_mpa=1.15, poisson_ratio=0.5)
    expected = 0.38333333333333336 * (1.21 - 0.9090909090909091)
    assert sigma.shape == (1, 1)
    assert sigma[0, 0] == pytest.approx(expected, rel=1e-12)
    assert sigma[0, 0] == pytest.approx(0.115348484848485, rel=1e-9)


def test_stress_defaults_are_paper_values():
    lam = np.array([[0.9, 1.0, 1.2]])
    np.testing.assert_allclose(neo_hookean_stress(lam), MU * (lam**2 - 1 / lam), rtol=1e-12)
    assert neo_hookean_stress(np.ones((2, 3))) == pytest.approx(np.zeros((2, 3)), abs=1e-15)


def test_stress_other_moduli():
    lam = np.array([[1.3, 0.7]])
    E, nu = 2.0, 0.3
    mu = E / (2 * (1 + nu))
    np.testing.assert_allclose(neo_hookean_stress(lam, youngs_modulus_mpa=E, poisson_ratio=nu),
                               mu * (lam**2 - 1 / lam), rtol=1e-12)


@pytest.mark.parametrize("lam", [1.05, 0.95])
def test_uniform_stretch_of_tube(lam):
    x0 = tube_points()
    edges = tube_edges()
    T = 5
    factors = np.linspace(1.0, lam, T)  # frame T-1 reaches lam
    vertices = np.stack([f * x0 for f in factors])
    stretch = edge_stretch(vertices, edges)
    assert stretch.shape == (T, len(edges))
    np.testing.assert_allclose(stretch, np.broadcast_to(factors[:, None], stretch.shape),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(stretch[-1], lam, atol=1e-12)
    stress = neo_hookean_stress(stretch)
    expected = MU * (lam**2 - 1 / lam)
    np.testing.assert_allclose(stress[-1], expected, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(stress, MU * (factors**2 - 1 / factors)[:, None]
                               * np.ones(len(edges)), rtol=1e-9, atol=1e-14)
    if lam < 1:
        assert np.all(stress[-1] < 0)  # compression is signed negative
    else:
        assert np.all(stress[-1] > 0)
    np.testing.assert_allclose(stress[0], 0.0, atol=1e-15)


def test_uniform_stretch_with_delaunay_edges():
    from vessel4d.graph import delaunay_edges

    x0 = tube_points(seed=3)
    edges = delaunay_edges(x0)
    vertices = np.stack([x0, 1.05 * x0 + np.array([1.0, -2.0, 0.5])])  # scaling + shift
    stretch = edge_stretch(vertices, edges)
    np.testing.assert_allclose(stretch[1], 1.05, atol=1e-12)


def test_stretch_matches_brute_force_random():
    rng = np.random.default_rng(1)
    vertices = rng.normal(size=(4, 7, 3))
    edges = np.array([(0, 1), (0, 5), (2, 3), (3, 6), (4, 6), (1, 2)])
    np.testing.assert_allclose(edge_stretch(vertices, edges), brute_stretch(vertices, edges),
                               rtol=1e-12)
    assert np.all(edge_stretch(vertices, edges)[0] == pytest.approx(1.0, abs=1e-15))


def test_stretch_zero_rest_length_raises():
    vertices = np.zeros((2, 2, 3))
    vertices[1, 1] = 1.0
    with pytest.raises(ValueError):
        edge_stretch(vertices, np.array([[0, 1]]))


def test_stress_nonpositive_stretch_raises():
    with pytest.raises(ValueError):
        neo_hookean_stress(np.array([[1.0, 0.0]]))
    with pytest.raises(ValueError):
        neo_hookean_stress(np.array([[-1.0]]))


def test_rigid_motion_gives_zero_stress_and_translation_displacement():
    x0 = tube_points(seed=2)
    edges = tube_edges()
    T = 6
    frames = []
    for t in range(T):
        R = rotation([1.0, 2.0, 0.5], 0.3 * t)
        frames.append(x0 @ R.T + np.array([0.7 * t, -0.2 * t, 1.1 * t]))
    vertices = np.stack(frames)
    stretch = edge_stretch(vertices, edges)
    np.testing.assert_allclose(stretch, 1.0, atol=1e-12)
    stress = neo_hookean_stress(stretch)
    assert np.max(np.abs(stress)) < 1e-9
    roi = np.arange(len(x0))
    assert np.max(roi_stress(stress, edges, roi, name="all")) < 1e-9


def test_pure_translation_roi_displacement():
    x0 = tube_points(seed=4)
    shifts = np.array([[0, 0, 0], [0.3, 0.4, 0.0], [1.0, 2.0, 2.0], [-3.0, 0.0, 4.0]])
    vertices = np.stack([x0 + s for s in shifts])
    roi = sphere_roi(x0, x0[0], 1.5)
    assert roi.size >= 2
    d = roi_displacement(vertices, roi, name="tip")
    np.testing.assert_allclose(d, [0.0, 0.5, 3.0, 5.0], atol=1e-12)


def test_roi_displacement_is_median_brute_force():
    rng = np.random.default_rng(5)
    vertices = rng.normal(size=(5, 9, 3))
    roi = np.array([1, 4, 5, 8])
    expected = []
    for t in range(5):
        mags = sorted(float(np.sqrt(((vertices[t, k] - vertices[0, k]) ** 2).sum())) for k in roi)
        expected.append(0.5 * (mags[1] + mags[2]))
    np.testing.assert_allclose(roi_displacement(vertices, roi), expected, rtol=1e-12)


# ------------------------------------------------------------------- ROI helpers


def test_sphere_roi_inclusive_and_ascending():
    points = np.array([
        [2.0, 0.0, 0.0],   # exactly on the boundary (r = 2)
        [0.0, 0.0, 0.0],   # centre
        [0.0, 2.0 + 1e-9, 0.0],  # just outside
        [0.0, 0.0, -2.0],  # on the boundary
        [1.0, 1.0, 1.0],   # inside (sqrt 3)
        [5.0, 5.0, 5.0],   # far
    ])
    roi = sphere_roi(points, [0.0, 0.0, 0.0], 2.0)
    assert roi.tolist() == [0, 1, 3, 4]
    assert roi.dtype.kind == "i"
    assert sphere_roi(points, (10.0, 10.0, 10.0), 0.1).size == 0


def test_sphere_roi_brute_force_random():
    rng = np.random.default_rng(6)
    points = rng.uniform(-3, 3, size=(200, 3))
    center = np.array([0.5, -0.5, 0.2])
    expected = [k for k in range(200) if np.linalg.norm(points[k] - center) <= 2.0]
    assert sphere_roi(points, center, 2.0).tolist() == expected


def test_roi_stress_uses_only_edges_inside_hand_case():
    # 4 vertices; ROI = {0, 1, 2}; edge (2, 3) crosses the boundary and must be ignored.
    edges = np.array([[0, 1], [1, 2], [0, 2], [2, 3]])
    stress = np.array([
        [0.0, 0.0, 0.0, 0.0],
        [0.1, -0.5, 0.2, 9.0],
        [-0.3, 0.4, 0.1, -9.0],
    ])
    roi = np.array([0, 1, 2])
    s = roi_stress(stress, edges, roi, name="neck")
    # medians of |sigma| over edges 0..2: {0.1, 0.5, 0.2} -> 0.2 ; {0.3, 0.4, 0.1} -> 0.3
    np.testing.assert_allclose(s, [0.0, 0.2, 0.3], atol=1e-15)
    # ROI {2, 3}: only edge (2, 3)
    np.testing.assert_allclose(roi_stress(stress, edges, np.array([2, 3])), [0.0, 9.0, 9.0])


def test_roi_stress_brute_force_random():
    rng = np.random.default_rng(7)
    K, T = 12, 4
    edges = np.array(sorted({tuple(sorted(rng.choice(K, 2, replace=False))) for _ in range(30)}))
    stress = rng.normal(size=(T, len(edges)))
    roi = np.array([0, 2, 3, 5, 7, 8, 11])
    inside = [e for e, (i, j) in enumerate(edges) if i in set(roi) and j in set(roi)]
    assert inside
    expected = [float(np.median([abs(stress[t, e]) for e in inside])) for t in range(T)]
    np.testing.assert_allclose(roi_stress(stress, edges, roi), expected, rtol=1e-12)


def test_roi_errors_name_the_roi():
    edges = np.array([[0, 1], [2, 3]])
    stress = np.ones((2, 2))
    with pytest.raises(ValueError, match="aneurysm_neck"):
        roi_stress(stress, edges, np.array([], dtype=int), name="aneurysm_neck")
    with pytest.raises(ValueError, match="clot_site"):
        roi_stress(stress, edges, np.array([0, 2]), name="clot_site")  # vertices but no edge
    with pytest.raises(ValueError, match="distal_m2"):
        roi_displacement(np.zeros((2, 4, 3)), np.array([], dtype=int), name="distal_m2")


# -------------------------------------------------------------------- max_median


def test_max_median_first_frame_of_ties():
    value, frame = max_median(np.array([0.1, 0.5, 0.3, 0.5, 0.5]))
    assert value == 0.5 and frame == 1
    assert isinstance(frame, int)
    assert max_median(np.array([2.0, 2.0])) == (2.0, 0)
    assert max_median(np.array([-1.0, -3.0, -0.5])) == (-0.5, 2)


def test_max_median_rejects_bad_series():
    with pytest.raises(ValueError):
        max_median(np.array([]))
    with pytest.raises(ValueError):
        max_median(np.array([0.1, np.nan]))
    with pytest.raises(ValueError):
        max_median(np.ones((2, 2)))


def test_pullback_onset_hand_cases():
    from vessel4d.metrics import pullback_onset

    rng = np.random.default_rng(0)
    noise = np.abs(rng.normal(0, 0.01, 30))
    series = noise.copy()
    series[0] = 0.0
    series[12:] += np.linspace(0.2, 3.0, 18)  # the pull starts at frame 12
    assert pullback_onset(series) == 12
    # A single outlier above the band is not an onset; three frames in a row are.
    spiky = noise.copy()
    spiky[9] = 1.0
    assert pullback_onset(spiky) is None
    assert pullback_onset(spiky, min_frames=1) == 9
    # Noise-free static start: the floor of the band still finds the onset.
    clean = np.r_[np.zeros(10), np.linspace(0.01, 1, 10)]
    assert pullback_onset(clean) == 10
    with pytest.raises(ValueError, match="at least"):
        pullback_onset(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        pullback_onset(np.r_[np.zeros(10), np.nan])
