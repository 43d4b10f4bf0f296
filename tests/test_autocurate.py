"""Automatic curation suggestions: hand-derived cases and a two-tube scene with known truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from vessel4d import graph
from vessel4d.graph import autocurate
from vessel4d.validation.curation import curation_scores, label_edges, signed_distance


def test_edge_samples_are_piece_centres():
    rest = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 0, 0.05]])
    samples, edge_of = autocurate.edge_samples(rest, np.array([[0, 1], [0, 2]]), spacing_mm=0.25)
    np.testing.assert_allclose(samples[edge_of == 0][:, 0], [0.125, 0.375, 0.625, 0.875])
    # A short edge still gets its mid point.
    np.testing.assert_allclose(samples[edge_of == 1], [[0, 0, 0.025]])
    samples, _ = autocurate.edge_samples(rest[:2], np.array([[0, 1]]), spacing_mm=0.25,
                                         end_margin_mm=0.25)
    np.testing.assert_allclose(samples[:, 0], [0.375, 0.625])


def test_edge_gaps_against_brute_force():
    rng = np.random.default_rng(0)
    support = rng.uniform(-5, 5, (400, 3))
    rest = rng.uniform(-5, 5, (30, 3))
    edges = np.array([[i, (i + 1) % 30] for i in range(30)])
    gaps = autocurate.edge_gaps(rest, edges, support, spacing_mm=0.05)
    for e, (i, j) in enumerate(edges):
        n = int(np.ceil(np.linalg.norm(rest[j] - rest[i]) / 0.05))
        s = (np.arange(n) + 0.5) / n
        points = rest[i] + s[:, None] * (rest[j] - rest[i])
        assert gaps[e] == pytest.approx(cdist(points, support).min(axis=1).max(), rel=1e-12)


def test_edge_gap_of_a_segment_beside_a_line_of_support():
    support = np.column_stack([np.linspace(-1, 3, 4001), np.zeros(4001), np.zeros(4001)])
    rest = np.array([[0.0, 0.3, 0.0], [2.0, 0.3, 0.0], [0.0, -1.0, 0], [0.0, 1.0, 0]])
    gaps = autocurate.edge_gaps(rest, np.array([[0, 1], [2, 3]]), support, spacing_mm=0.01)
    assert gaps[0] == pytest.approx(0.3, abs=1e-6)
    # Crossing the line: the worst samples are the ends, 1 mm away less half a step.
    assert gaps[1] == pytest.approx(0.995, abs=1e-6)


def _camera_above(f=100.0, size=100, height=200.0):
    K = np.array([[f, 0, size / 2 - 0.5], [0, f, size / 2 - 0.5], [0, 0, 1]])
    R = np.diag([1.0, -1.0, -1.0])            # looking down -z, image y = -world y
    t = np.array([0.0, 0.0, height])
    return K, R, t


def test_silhouette_distance_of_a_half_plane_mask():
    K, R, t = _camera_above()
    mask = np.zeros((100, 100), dtype=bool)
    mask[:, :50] = True                        # columns 0..49 inside
    # World x maps to image u = f x / z + cx; choose points at u = 55.5 and u = 40.
    u = np.array([55.5, 40.0, 49.0])
    x = (u - K[0, 2]) * 200.0 / 100.0
    points = np.column_stack([x, np.zeros(3), np.zeros(3)])
    d = autocurate.silhouette_distance(mask[None], K[None], R[None], t[None], points)[0]
    # Outside pixel c is c - 49 from the last inside column, inside pixel c is -(50 - c).
    np.testing.assert_allclose(d, [6.5, -10.0, -1.0])


def test_silhouette_excess_is_measured_from_the_endpoints():
    K, R, t = _camera_above()
    mask = np.zeros((100, 100), dtype=bool)
    mask[:, :50] = True
    x_of = lambda u: (u - K[0, 2]) * 2.0    # noqa: E731  (image u -> world x at z = 0)
    y_of = lambda v: -(v - K[1, 2]) * 2.0   # noqa: E731
    rest = np.array([[x_of(40), y_of(20), 0], [x_of(40), y_of(80), 0],   # inside
                     [x_of(56), y_of(20), 0], [x_of(56), y_of(80), 0],   # 7 px outside
                     [x_of(45), y_of(50), 0], [x_of(60), y_of(50), 0]])  # in, 11 px out
    edges = np.array([[0, 1], [2, 3], [4, 5]])
    excess = autocurate.edge_silhouette_excess(rest, edges, mask[None], K[None], R[None],
                                               t[None], spacing_mm=0.5)
    # Wholly inside: negative; wholly outside: nothing beyond its endpoints; crossing the
    # boundary: its outer end is 11 px out, and so is the furthest sample less the end.
    assert excess[0, 0] < 0
    assert excess[0, 1] == pytest.approx(0.0, abs=1e-9)
    assert excess[0, 2] == pytest.approx(0.0, abs=0.6)


def test_spanning_needs_two_views_outside_and_a_gap():
    rest = np.array([[0.0, 0, 0], [4.0, 0, 0], [0, 4.0, 0], [4.0, 4.0, 0]])
    edges = np.array([[0, 1], [2, 3], [0, 2], [1, 3]])
    support = rest.copy()                    # every edge's mid point is 2 mm from support
    outside = np.array([[5.0, 5.0, 5.0, 0.0],     # view 1
                        [0.5, 0.1, 5.0, 5.0]])    # view 2
    result = autocurate.suggest_curation(rest, edges, support, outside_px=outside,
                                         min_component_vertices=1)
    # Edge 0: 5 px and 0.5 px -> spanning; edge 1: second view only 0.1 px; edge 2: both
    # views; edge 3: only one view outside.
    np.testing.assert_array_equal(result.spanning, [True, False, True, False])
    near = autocurate.suggest_curation(rest, edges, support, outside_px=outside,
                                       max_gap_mm=2.5, min_component_vertices=1)
    assert not near.spanning.any()
    with pytest.raises(ValueError, match="outside_px"):
        autocurate.suggest_curation(rest, edges, support, outside_px=outside[:1])


def _two_tubes(gap_mm=1.0, radius=1.0, length=16.0, rng=None):
    """Two parallel tubes along x in the z = 0 plane, ``gap_mm`` apart wall to wall."""
    rng = rng or np.random.default_rng(1)
    offset = radius + gap_mm / 2
    n = 12000
    x = rng.uniform(-length / 2, length / 2, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    side = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    surface = np.column_stack([x, side * offset + radius * np.cos(phi), radius * np.sin(phi)])
    return surface, offset


def _mask_of_tubes(offset, radius, K, R, t, size=100):
    """True silhouette: pixels whose ray passes within ``radius`` of either tube axis."""
    v, u = np.mgrid[0:size, 0:size].astype(float)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    rays_world = rays @ R                      # R^T d, rows
    origin = -R.T @ t
    mask = np.zeros((size, size), dtype=bool)
    for y0 in (offset, -offset):
        # Distance from the ray to the axis line (x free, y = y0, z = 0).
        axis_dir = np.array([1.0, 0, 0])
        w = origin - np.array([0.0, y0, 0.0])
        n = np.cross(rays_world, axis_dir)
        dist = np.abs(n @ w) / np.linalg.norm(n, axis=-1)
        mask |= dist <= radius
    return mask


def test_suggestions_find_the_edges_between_two_tubes_and_keep_the_lumen_chords():
    # Mid-gap points are 0.8 mm from either wall, beyond max_gap_mm = 0.5.
    surface, offset = _two_tubes(gap_mm=1.6)
    rng = np.random.default_rng(2)
    rest = surface[rng.choice(len(surface), 400, replace=False)]
    pruning = graph.prune_edges(rest, graph.delaunay_candidates(rest), gamma=1.0)
    edges = pruning.edges
    # Truth from the geometry: a point between the tubes (|y| < offset - radius) is outside.
    s = np.linspace(0, 1, 41)
    points = rest[edges[:, 0], None] + s[None, :, None] * (rest[edges[:, 1]]
                                                          - rest[edges[:, 0]])[:, None]
    crosses = (np.abs(points[..., 1]) < offset - 1.0 - 0.2).any(axis=1)
    assert crosses.sum() >= 10 and (~crosses).sum() >= 500
    # 0.13 mm per pixel at the tubes: the gap is ~12 px wide in the images.
    cameras = [_camera_above(f=1500.0, size=300), _camera_above(f=1500.0, size=300,
                                                                height=210.0)]
    K, R, t = (np.array(a) for a in zip(*cameras))
    masks = np.array([_mask_of_tubes(offset, 1.0, *c, size=300) for c in cameras])
    outside = autocurate.edge_silhouette_excess(rest, edges, masks, K, R, t)
    result = autocurate.suggest_curation(rest, edges, surface, outside_px=outside)
    assert result.spanning[crosses].all()
    assert not result.spanning[~crosses].any()
    # Without views there is no spanning test at all (the lumen chords look the same).
    blind = autocurate.suggest_curation(rest, edges, surface)
    assert not blind.spanning.any()
    # The file-level effect: applying the curation removes exactly those edges.
    applied = graph.apply_curation(rest, edges, result.curation)
    kept = {tuple(e) for e in np.sort(applied.kept_vertices[applied.edges], axis=1).tolist()}
    assert kept == {tuple(e) for e in edges[~crosses].tolist()}


def test_component_labels_order_by_size():
    edges = np.array([[0, 1], [2, 3], [3, 4], [4, 2]])
    np.testing.assert_array_equal(autocurate.component_labels(6, edges), [1, 1, 0, 0, 0, 2])


def _chain(start, n, step=(1.0, 0, 0)):
    return np.asarray(start, float) + np.arange(n)[:, None] * np.asarray(step, float)


def test_extraneous_vertices_small_or_far_components():
    main = _chain([0, 0, 0], 30)
    small = _chain([0, 1.5, 0], 3)             # close but tiny
    far = _chain([0, 20, 0], 15)               # large but 20 mm away
    near = _chain([0, -1.0, 0], 12)            # large and 1 mm away: kept
    rest = np.vstack([main, small, far, near])
    edges, start = [], 0
    for part in (main, small, far, near):
        edges += [[start + k, start + k + 1] for k in range(len(part) - 1)]
        start += len(part)
    flagged = autocurate.extraneous_vertices(rest, np.array(edges), min_component_vertices=10,
                                             max_component_distance_mm=3.0)
    expected = np.r_[np.zeros(30), np.ones(3), np.ones(15), np.zeros(12)].astype(bool)
    np.testing.assert_array_equal(flagged, expected)


def test_length_crop_keeps_the_centred_slab():
    rest = np.column_stack([np.linspace(-10, 10, 41), 0.1 * np.sin(np.arange(41)),
                            np.zeros(41)])
    edges = np.array([[k, k + 1] for k in range(40)])
    # The default axis is the principal one (x here, signed positive).
    auto = autocurate.length_crop_planes(rest, 10.0, center_mm=[0, 0, 0])
    np.testing.assert_allclose(auto[:, 1, 0], [1, -1], atol=1e-3)
    np.testing.assert_allclose(auto[:, 0, 0], [-5, 5], atol=1e-2)
    planes = autocurate.length_crop_planes(rest, 10.0, center_mm=[0, 0, 0], axis=[2, 0, 0])
    np.testing.assert_allclose(planes, [[[-5, 0, 0], [1, 0, 0]], [[5, 0, 0], [-1, 0, 0]]])
    result = graph.apply_curation(rest, edges, graph.Curation(crop_planes=planes))
    np.testing.assert_array_equal(result.kept_vertices,
                                  np.flatnonzero(np.abs(rest[:, 0]) <= 5.0 + 1e-9))
    with pytest.raises(ValueError, match="length_mm"):
        autocurate.length_crop_planes(rest, 0.0)


def _sphere(n=20000, radius=1.0, center=(0, 0, 0)):
    rng = np.random.default_rng(3)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return np.asarray(center) + radius * normals, normals


def test_signed_distance_to_a_sampled_sphere():
    points, normals = _sphere()
    query = np.array([[2.0, 0, 0], [0, 0.5, 0], [0, 0, -1.3]])
    np.testing.assert_allclose(signed_distance(query, points, normals), [1.0, -0.5, 0.3],
                               atol=0.02)


def test_label_edges_and_scores_on_two_spheres():
    a, na = _sphere(center=(0, 0, 0))
    b, nb = _sphere(center=(3, 0, 0))
    surface, normals = np.vstack([a, b]), np.vstack([na, nb])
    rest = np.array([[-1.0, 0, 0], [1.0, 0, 0],        # chord through sphere a: lumen
                     [0, 1.0, 0], [0, 0.995, 0.1],     # short edge on the wall: surface
                     [2.0, 0, 0]])                     # on sphere b, facing a
    edges = np.array([[0, 1], [2, 3], [1, 4]])         # [1, 4] crosses the 1 mm gap
    labels = label_edges(rest, edges, surface, normals)
    np.testing.assert_array_equal(labels, ["lumen", "surface", "outside"])
    table = curation_scores(labels, np.array([False, True, True])).set_index("label")
    assert table.loc["outside", "fraction_removed"] == 1.0
    assert table.loc["true", "edges"] == 2 and table.loc["true", "fraction_kept"] == 0.5
    assert table.loc["lumen", "fraction_kept"] == 1.0
