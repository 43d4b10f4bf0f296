"""Known motion of the synthetic phantom: ramps, lattice pull, bulk translation."""

from __future__ import annotations

import time

import numpy as np
import pytest

from vessel4d.synthetic import deform as de
from vessel4d.synthetic import phantom as ph


@pytest.fixture(scope="module")
def phantom() -> ph.Phantom:
    return ph.build_phantom()


def _box_points(pull: de.LatticePull, n: int, *, inside: bool, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    half = np.asarray(pull.lattice_size_mm) / 2
    if inside:
        return pull.center_mm + rng.uniform(-half, half, (n, 3))
    pts = rng.uniform(-3 * half, 3 * half, (4 * n, 3))
    pts = pts[np.any(np.abs(pts) >= half, axis=1)][:n]
    # Include points exactly on the box faces.
    face = rng.uniform(-half, half, (n // 10, 3))
    face[:, 0] = half[0]
    return pull.center_mm + np.vstack([pts, face])


@pytest.mark.parametrize("n_mm", [1.0, 2.0, 3.0, 4.0, 5.0])
def test_pull_moves_center_material_point_by_n(phantom, n_mm):
    pull = de.make_deformation("pull", n_mm, phantom)
    assert isinstance(pull, de.LatticePull) and isinstance(pull, de.Deformation)
    center = phantom.landmarks["pull_center"][None]
    frames = de.deform_points(pull, center, 9)
    assert frames.shape == (9, 1, 3)
    assert np.array_equal(frames[0], center)
    u = frames - center
    assert np.linalg.norm(u[-1, 0]) == pytest.approx(n_mm, abs=1e-9)
    assert np.linalg.norm(u[4, 0]) == pytest.approx(n_mm / 2, abs=1e-9)
    np.testing.assert_allclose(u[-1, 0] / n_mm, phantom.landmarks["pull_direction"], atol=1e-12)
    # The material point at the centre is the peak of the field.
    verts_u = pull.displacement(phantom.vertices, 1.0)
    assert np.linalg.norm(verts_u, axis=1).max() <= n_mm + 1e-12


def test_linear_ramp_over_frames(phantom):
    pull = de.make_deformation("pull", 3.0, phantom)
    verts = phantom.vertices
    for n_frames in (2, 5, 12):
        frames = de.deform_points(pull, verts, n_frames)
        assert frames.shape == (n_frames, len(verts), 3)
        assert np.array_equal(frames[0], verts)
        full = pull.displacement(verts, 1.0)
        for t in range(n_frames):
            np.testing.assert_allclose(frames[t] - verts, t / (n_frames - 1) * full, atol=1e-12)
    frames = de.deform_points(pull, verts, 7)
    np.testing.assert_allclose(frames[3] - verts, 0.5 * (frames[-1] - verts), atol=1e-12)
    with pytest.raises(ValueError):
        de.deform_points(pull, verts, 1)
    with pytest.raises(ValueError):
        pull.displacement(verts, 1.5)


@pytest.mark.parametrize("condition", ["pull", "bench-cervical", "bench-terminus"])
def test_zero_outside_lattice_box(phantom, condition):
    pull = de.make_deformation(condition, None, phantom)
    outside = _box_points(pull, 20_000, inside=False)
    assert np.array_equal(pull.displacement(outside, 1.0), np.zeros_like(outside))
    inside = _box_points(pull, 20_000, inside=True, seed=1)
    assert np.all(np.linalg.norm(pull.displacement(inside, 1.0), axis=1) > 0)
    # Mesh vertices outside the box do not move at all.
    half = np.asarray(pull.lattice_size_mm) / 2
    out_verts = np.any(np.abs(phantom.vertices - pull.center_mm) >= half, axis=1)
    assert out_verts.any()
    assert not pull.displacement(phantom.vertices[out_verts], 1.0).any()


def test_field_is_smooth_and_falls_to_zero_at_the_boundary(phantom):
    pull = de.make_deformation("pull", 4.0, phantom)
    h = pull.lattice_size_mm[0] / 4
    rng = np.random.default_rng(5)
    x = _box_points(pull, 5000, inside=True, seed=2)
    eps = 1e-4
    # First differences: |du/dX| <= peak / h (the B-spline bound), everywhere.
    for k in range(3):
        step = eps * np.eye(3)[k]
        grad = (pull.displacement(x + step, 1.0) - pull.displacement(x - step, 1.0)) / (2 * eps)
        assert np.abs(grad).max() <= 4.0 / h * (1 + 1e-6)
        # Second differences stay bounded (C2: no kinks at the knots either).
        second = (pull.displacement(x + step, 1.0) - 2 * pull.displacement(x, 1.0)
                  + pull.displacement(x - step, 1.0)) / eps**2
        # B''(0) = -2, so |d2u/dX2| <= peak * 2 / B(0) / h^2 = 3 peak / h^2.
        assert np.abs(second).max() <= 3 * 4.0 / h**2 * (1 + 1e-3)
    # Across the box faces: value, slope and curvature go to zero together.
    half = pull.lattice_size_mm[0] / 2
    for offset in (1e-3, 1e-2):
        p = pull.center_mm + np.array([[half - offset, 0.0, 0.0], [0.0, -half + offset, 0.0]])
        u = np.linalg.norm(pull.displacement(p, 1.0), axis=1)
        assert np.all(u <= 4.0 / (2 / 3) * (offset / h) ** 3 / 6 * (1 + 1e-6))
    # 1D check of the basis itself: C2 at the knots s = 0, 1, 2.
    b = de.cubic_bspline
    for s in (0.0, 1.0, 2.0):
        d = 1e-4
        left = (b(np.array(s)) - 2 * b(np.array(s - d)) + b(np.array(s - 2 * d))) / d**2
        right = (b(np.array(s + 2 * d)) - 2 * b(np.array(s + d)) + b(np.array(s))) / d**2
        assert float(left) == pytest.approx(float(right), abs=1e-3)
    # Partition-of-unity sanity: the B-spline basis sums to one over integer shifts.
    s = rng.uniform(-0.5, 0.5, 1000)
    total = sum(b(s - k) for k in range(-3, 4))
    np.testing.assert_allclose(total, 1.0, atol=1e-12)


def test_displacement_is_along_the_pull_direction(phantom):
    pull = de.make_deformation("pull", 2.0, phantom)
    u = pull.displacement(phantom.vertices, 1.0)
    moving = np.linalg.norm(u, axis=1) > 0
    cross = np.cross(u[moving], phantom.landmarks["pull_direction"])
    assert np.abs(cross).max() < 1e-12
    assert np.all(u[moving] @ phantom.landmarks["pull_direction"] > 0)


def test_bulk_translation_is_rigid(phantom):
    bulk = de.make_deformation("bulk", None, phantom)
    assert isinstance(bulk, de.BulkTranslation)
    np.testing.assert_array_equal(bulk.vector_mm, [14.0, 0.0, 0.0])
    frames = de.deform_points(bulk, phantom.vertices, 5)
    i, j = phantom.edges[:, 0], phantom.edges[:, 1]
    rest = np.linalg.norm(phantom.vertices[i] - phantom.vertices[j], axis=1)
    for t in range(5):
        length = np.linalg.norm(frames[t, i] - frames[t, j], axis=1)
        np.testing.assert_allclose(length, rest, rtol=0, atol=1e-9)
        np.testing.assert_allclose(frames[t] - phantom.vertices, np.broadcast_to(
            [14.0 * t / 4, 0, 0], phantom.vertices.shape), atol=1e-12)
    assert np.array_equal(de.make_deformation("bulk", 3.0, phantom).displacement(
        np.zeros((2, 3)), 1.0), [[3.0, 0, 0], [3.0, 0, 0]])


def test_control_normalization_moves_material_point_less(phantom):
    center = phantom.landmarks["pull_center"]
    direction = phantom.landmarks["pull_direction"]
    material = de.LatticePull(center, direction, 3.0)
    control = de.LatticePull(center, direction, 3.0, normalization="control")
    np.testing.assert_allclose(np.linalg.norm(control.control_displacement_mm), 3.0)
    moved = np.linalg.norm(control.displacement(center[None], 1.0))
    assert moved < 3.0
    assert moved == pytest.approx(3.0 * (2 / 3) ** 3, rel=1e-12)
    # The two normalizations differ by the constant centre weight only.
    pts = phantom.vertices[::7]
    np.testing.assert_allclose(control.displacement(pts, 1.0) / (2 / 3) ** 3,
                               material.displacement(pts, 1.0), atol=1e-12)


def test_bench_cervical_broader_and_larger_than_terminus(phantom):
    def stats(condition):
        u = de.make_deformation(condition, None, phantom).displacement(phantom.vertices, 1.0)
        m = np.linalg.norm(u, axis=1)
        return int(np.sum(m > 0.5)), float(m.max()), int(np.sum(m > 0))

    cervical, terminus = stats("bench-cervical"), stats("bench-terminus")
    assert cervical[0] > 2 * terminus[0]
    assert cervical[1] > terminus[1]
    assert cervical[2] > 2 * terminus[2]
    assert terminus[0] > 0
    # Defaults: 3 mm (pull), 4 mm and 1.5 mm at the pull centre.
    for condition, peak in (("pull", 3.0), ("bench-cervical", 4.0), ("bench-terminus", 1.5)):
        d = de.make_deformation(condition, None, phantom)
        u = d.displacement(phantom.landmarks["pull_center"][None], 1.0)
        assert np.linalg.norm(u) == pytest.approx(peak, abs=1e-9)
    assert de.make_deformation("bench-cervical", None, phantom).lattice_size_mm == (40.0,) * 3
    assert de.make_deformation("bench-terminus", None, phantom).lattice_size_mm == (14.0,) * 3


def test_lattice_node_at_center_and_validation(phantom):
    pull = de.LatticePull([1.0, 2.0, 3.0], [0.0, 0.0, 2.0], 1.0, n_control=(7, 5, 9))
    np.testing.assert_array_equal(pull.direction, [0.0, 0.0, 1.0])
    assert np.linalg.norm(pull.displacement(np.array([[1.0, 2.0, 3.0]]), 1.0)) == pytest.approx(1.0)
    # With 7 nodes along x the centre basis ends at 2 h = size / 3, inside the box.
    assert not pull.displacement(np.array([[1.0 + 16 / 3 + 1e-9, 2.0, 3.0]]), 1.0).any()
    assert pull.displacement(np.array([[1.0 + 16 / 3 - 1e-3, 2.0, 3.0]]), 1.0).any()
    for bad in ((4, 5, 5), (3, 3, 3)):
        with pytest.raises(ValueError):
            de.LatticePull([0, 0, 0], [1, 0, 0], 1.0, n_control=bad)
    with pytest.raises(ValueError):
        de.LatticePull([0, 0, 0], [0, 0, 0], 1.0)
    with pytest.raises(ValueError):
        de.LatticePull([0, 0, 0], [1, 0, 0], 1.0, normalization="blender")
    with pytest.raises(ValueError):
        de.make_deformation("twist", 1.0, phantom)
    with pytest.raises(ValueError):
        pull.displacement(np.zeros((4, 2)), 0.5)


def test_vectorised_speed(phantom):
    pull = de.make_deformation("pull", 2.0, phantom)
    pts = np.random.default_rng(0).uniform(-8, 8, (1_000_000, 3)) + pull.center_mm
    start = time.perf_counter()
    u = pull.displacement(pts, 0.5)
    assert time.perf_counter() - start < 3.0
    assert u.shape == pts.shape


def test_five_mm_pull_does_not_fold_the_phantom(phantom):
    """The deformation gradient keeps a positive determinant everywhere on the mesh."""
    pull = de.make_deformation("pull", 5.0, phantom)
    x = phantom.vertices
    eps = 1e-4
    jac = np.empty((len(x), 3, 3))
    for k in range(3):
        step = eps * np.eye(3)[k]
        jac[:, :, k] = (pull.displacement(x + step, 1.0) - pull.displacement(x - step, 1.0)) / (2 * eps)
    det = np.linalg.det(np.eye(3) + jac)
    assert det.min() > 0.2
