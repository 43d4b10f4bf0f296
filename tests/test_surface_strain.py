"""Surface strain (vessel4d.metrics) and the locked surface triangles (vessel4d.graph.surface).

Closed forms: uniaxial and equibiaxial stretch, simple shear and rigid motion of
triangles in arbitrary planes; a brute-force reference that recovers the strain tensor
from the three side stretches alone; the triangles of a sampled tube (no triangle across
the lumen).
"""

from __future__ import annotations

import numpy as np
import pytest

from vessel4d.graph.delaunay import candidate_edges, delaunay_simplices, prune_edges
from vessel4d.graph.surface import min_interior_angles, restrict_faces, surface_faces
from vessel4d.metrics import (
    deformation_gradients,
    green_lagrange_strain,
    max_median_or_nan,
    principal_strains,
    roi_face_mask,
    roi_strain,
    surface_strain,
)


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def planar_triangles(rng, n=20):
    """n random non-degenerate triangles in the plane z = 0 (vertices 3f .. 3f + 2)."""
    tris = []
    while len(tris) < n:
        p = rng.uniform(-2, 2, size=(3, 2))
        (ux, uy), (vx, vy) = p[1] - p[0], p[2] - p[0]
        if abs(ux * vy - uy * vx) > 0.5:
            tris.append(p)
    pts = np.concatenate(tris)
    return np.column_stack([pts, np.zeros(len(pts))]), np.arange(3 * n).reshape(n, 3)


def in_plane_map(rest, a2, rotation, shift):
    """Apply the in-plane linear map a2 (2 x 2) then a rigid motion to z = 0 points."""
    moved = rest.copy()
    moved[:, :2] = rest[:, :2] @ np.asarray(a2).T
    return moved @ rotation.T + shift


@pytest.mark.parametrize("lam", [0.8, 1.0, 1.1, 1.5])
def test_uniaxial_stretch_in_any_plane(lam):
    rng = np.random.default_rng(1)
    rest, faces = planar_triangles(rng)
    tilt = random_rotation(rng)
    frames = np.stack([rest @ tilt.T, in_plane_map(rest, np.diag([lam, 1.0]), tilt, 0.0)])
    principal, area = surface_strain(frames, faces)
    e = 0.5 * (lam**2 - 1.0)
    np.testing.assert_allclose(principal[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(area[0], 1.0, rtol=1e-12)
    np.testing.assert_allclose(principal[1, :, 0], max(e, 0.0), atol=1e-12)
    np.testing.assert_allclose(principal[1, :, 1], min(e, 0.0), atol=1e-12)
    np.testing.assert_allclose(area[1], lam, rtol=1e-12)


def test_equibiaxial_stretch():
    rng = np.random.default_rng(2)
    rest, faces = planar_triangles(rng)
    rot = random_rotation(rng)
    lam = 1.2
    frames = np.stack([rest, in_plane_map(rest, lam * np.eye(2), rot, [1.0, -2.0, 3.0])])
    principal, area = surface_strain(frames, faces)
    np.testing.assert_allclose(principal[1], 0.5 * (lam**2 - 1.0), atol=1e-12)
    np.testing.assert_allclose(area[1], lam**2, rtol=1e-12)


def test_rigid_motion_is_zero_strain():
    rng = np.random.default_rng(3)
    rest = rng.normal(size=(30, 3))
    faces = np.array([(0, 1, 2), (3, 4, 5), (2, 7, 9), (10, 20, 29)])
    frames = np.stack([rest] + [rest @ random_rotation(rng).T + rng.normal(size=3) * 5
                                for _ in range(4)])
    principal, area = surface_strain(frames, faces)
    np.testing.assert_allclose(principal, 0.0, atol=1e-12)
    np.testing.assert_allclose(area, 1.0, rtol=1e-12)


@pytest.mark.parametrize("gamma", [0.1, 0.5])
def test_simple_shear_closed_form(gamma):
    rng = np.random.default_rng(4)
    rest, faces = planar_triangles(rng)
    frames = np.stack([rest, in_plane_map(rest, [[1.0, gamma], [0.0, 1.0]],
                                          random_rotation(rng), 0.0)])
    principal, area = surface_strain(frames, faces)
    # E = [[0, g/2], [g/2, g^2/2]]: eigenvalues g^2/4 +- sqrt(g^4/16 + g^2/4).
    root = np.sqrt(gamma**4 / 16 + gamma**2 / 4)
    np.testing.assert_allclose(principal[1, :, 0], gamma**2 / 4 + root, atol=1e-12)
    np.testing.assert_allclose(principal[1, :, 1], gamma**2 / 4 - root, atol=1e-12)
    np.testing.assert_allclose(area[1], 1.0, rtol=1e-12)


def test_strain_matches_side_stretches_brute_force():
    """Along each side n (rest unit vector), n^T E n = (l^2 - L^2) / (2 L^2): three
    equations give E in any in-plane frame; its eigenvalues must match."""
    rng = np.random.default_rng(5)
    rest = rng.normal(size=(12, 3))
    moved = rest + 0.2 * rng.normal(size=rest.shape)
    faces = np.array([(0, 1, 2), (3, 4, 5), (6, 7, 8), (9, 10, 11), (0, 5, 9)])
    principal, area = surface_strain(np.stack([rest, moved]), faces)
    for f, (a, b, c) in enumerate(faces):
        u = rest[b] - rest[a]
        e1 = u / np.linalg.norm(u)
        n = np.cross(u, rest[c] - rest[a])
        e2 = np.cross(n / np.linalg.norm(n), e1)
        rows, rhs = [], []
        for i, j in ((a, b), (a, c), (b, c)):
            d = rest[j] - rest[i]
            x, y = d @ e1, d @ e2
            length0 = np.hypot(x, y)
            x, y = x / length0, y / length0
            rows.append([x * x, 2 * x * y, y * y])
            rhs.append((np.sum((moved[j] - moved[i]) ** 2) - length0**2) / (2 * length0**2))
        exx, exy, eyy = np.linalg.solve(np.array(rows), np.array(rhs))
        expected = np.sort(np.linalg.eigvalsh([[exx, exy], [exy, eyy]]))[::-1]
        np.testing.assert_allclose(principal[1, f], expected, atol=1e-10)
        area_t = np.linalg.norm(np.cross(moved[b] - moved[a], moved[c] - moved[a]))
        np.testing.assert_allclose(area[1, f], area_t / np.linalg.norm(n), rtol=1e-12)


def test_gradient_and_tensor_helpers_agree_with_surface_strain():
    rng = np.random.default_rng(6)
    frames = rng.normal(size=(3, 9, 3))
    faces = np.arange(9).reshape(3, 3)
    f = deformation_gradients(frames, faces)
    assert f.shape == (3, 3, 3, 2)
    e = green_lagrange_strain(f)
    np.testing.assert_allclose(e, np.swapaxes(e, -1, -2))
    np.testing.assert_allclose(principal_strains(e), surface_strain(frames, faces)[0],
                               atol=1e-12)
    np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(e), axis=-1)[..., ::-1],
                               principal_strains(e), atol=1e-12)


def test_degenerate_rest_triangle_raises():
    rest = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    with pytest.raises(ValueError, match="degenerate"):
        surface_strain(np.stack([rest, rest]), np.array([[0, 1, 2]]))


def test_roi_strain_is_median_over_triangles_inside():
    e1 = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, 0.3, 0.2, 9.0]])
    faces = np.array([(0, 1, 2), (1, 2, 3), (0, 2, 3), (3, 4, 5)])
    roi = np.array([0, 1, 2, 3])
    np.testing.assert_array_equal(roi_face_mask(faces, roi), [True, True, True, False])
    np.testing.assert_allclose(roi_strain(e1, faces, roi), [0.0, 0.2])
    empty = roi_strain(e1, faces, np.array([0, 1]))
    assert np.isnan(empty).all()
    assert max_median_or_nan(empty)[1] == -1
    assert max_median_or_nan(roi_strain(e1, faces, roi)) == (0.2, 1)


# ------------------------------------------------------------------ surface triangles


def tube(n_rings=14, per_ring=16, radius=2.0, pitch=0.8):
    theta = 2 * np.pi * np.arange(per_ring) / per_ring
    pts = [np.column_stack([radius * np.cos(theta + 0.5 * (r % 2) * theta[1]),
                            radius * np.sin(theta + 0.5 * (r % 2) * theta[1]),
                            np.full(per_ring, pitch * r)]) for r in range(n_rings)]
    return np.concatenate(pts)


def test_tube_triangles_lie_on_the_wall_and_cover_it():
    pts = tube()
    simplices = delaunay_simplices(pts)
    edges = prune_edges(pts, candidate_edges(simplices, len(pts)), gamma=0.25).edges
    faces = surface_faces(pts, simplices, edges, min_angle_deg=15.0)
    assert len(faces) > len(pts)  # a closed triangulated tube has about 2 faces per vertex
    centroids = pts[faces].mean(axis=1)
    # No triangle spans the lumen: every centroid is near the wall (chord sag < 0.1 R).
    np.testing.assert_array_less(1.8, np.hypot(centroids[:, 0], centroids[:, 1]))
    # Every side is a kept edge, every vertex on a triangle, rows ascending and sorted.
    codes = set(map(tuple, edges.tolist()))
    for a, b, c in faces.tolist():
        assert {(a, b), (a, c), (b, c)} <= codes and a < b < c
    assert np.array_equal(faces, np.unique(faces, axis=0))
    assert set(faces.ravel()) == set(range(len(pts)))
    assert min_interior_angles(pts, faces).min() >= 15.0


def test_surface_faces_hand_case_and_angle_filter():
    # A square split by a diagonal plus an apex: Delaunay triangles whose sides are edges.
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 3.0],
                    [0.5, 0.02, 0.0]], float)
    simplices = delaunay_simplices(pts)
    all_edges = candidate_edges(simplices, len(pts))
    every = surface_faces(pts, simplices, all_edges, min_angle_deg=0.0)
    triangles = {tuple(sorted(t)) for s in simplices.tolist()
                 for t in (s[:3], s[:2] + s[3:], [s[0]] + s[2:], s[1:])}
    assert set(map(tuple, every.tolist())) == triangles
    thin = min_interior_angles(pts, every) < 10.0
    assert thin.any()
    kept = surface_faces(pts, simplices, all_edges, min_angle_deg=10.0)
    assert set(map(tuple, kept.tolist())) == set(map(tuple, every[~thin].tolist()))
    # Removing one edge removes exactly the triangles it bounds.
    edges = all_edges[~((all_edges[:, 0] == 0) & (all_edges[:, 1] == 4))]
    fewer = surface_faces(pts, simplices, edges, min_angle_deg=0.0)
    assert set(map(tuple, fewer.tolist())) == {t for t in triangles
                                               if not {0, 4} <= set(t)}
    with pytest.raises(ValueError, match="min_angle_deg"):
        surface_faces(pts, simplices, all_edges, min_angle_deg=60.0)


def test_restrict_faces_after_curation():
    faces = np.array([(0, 1, 2), (1, 2, 3), (2, 3, 4), (0, 2, 4)])
    kept = np.array([1, 2, 3, 4])  # vertex 0 removed: new index = old - 1
    edges = np.array([(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)])  # old (2, 4) -> (1, 3) kept
    out = restrict_faces(faces, kept, edges, 5)
    np.testing.assert_array_equal(out, [(0, 1, 2), (1, 2, 3)])
    # Without the side (2, 3) (old (3, 4)) the second goes too.
    out = restrict_faces(faces, kept, edges[:-1], 5)
    np.testing.assert_array_equal(out, [(0, 1, 2)])
