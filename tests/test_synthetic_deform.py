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
def test_single_node_pull_moves_center_material_point_by_n(phantom, n_mm):
    pull = de.make_deformation("bench-cervical", n_mm, phantom)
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


@pytest.mark.parametrize("condition", ["bench-cervical", "bench-terminus"])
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
    pull = de.LatticePull(phantom.landmarks["pull_center"], phantom.landmarks["pull_direction"],
                          4.0, lattice_size_mm=(32.0, 32.0, 32.0))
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


@pytest.mark.parametrize("condition", ["bench-cervical", "bench-terminus"])
def test_single_node_displacement_is_along_the_pull_direction(phantom, condition):
    pull = de.make_deformation(condition, 2.0, phantom)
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
    # Defaults: 4 mm and 1.5 mm at the pull centre (the regional pull's 3 mm is its scale).
    assert de.make_deformation("pull", None, phantom).magnitude_mm == 3.0
    for condition, peak in (("bench-cervical", 4.0), ("bench-terminus", 1.5)):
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
    # The regional pull's speed is not timed here (its 16 gathers take a few seconds for
    # 1e6 points; the workflow evaluates ~2e4 per frame); its values are checked against
    # a brute-force sum below.
    pull = de.make_deformation("bench-cervical", 2.0, phantom)
    pts = np.random.default_rng(0).uniform(-8, 8, (1_000_000, 3)) + phantom.landmarks["R2"]
    start = time.perf_counter()
    u = pull.displacement(pts, 0.5)
    assert time.perf_counter() - start < 3.0
    assert u.shape == pts.shape


@pytest.mark.parametrize("condition", ["pull", "bench-cervical"])
def test_five_mm_pull_does_not_fold_the_phantom(phantom, condition):
    """The deformation gradient keeps a positive determinant everywhere on the mesh."""
    pull = de.make_deformation(condition, 5.0, phantom)
    x = phantom.vertices
    eps = 1e-4
    jac = np.empty((len(x), 3, 3))
    for k in range(3):
        step = eps * np.eye(3)[k]
        jac[:, :, k] = (pull.displacement(x + step, 1.0) - pull.displacement(x - step, 1.0)) / (2 * eps)
    det = np.linalg.det(np.eye(3) + jac)
    assert det.min() > 0.2


# ----------------------------------------------------------------------------- regional pull


def _dense_field(lattice: de.PlanarLattice, points: np.ndarray) -> np.ndarray:
    """Brute force: sum over every node of the tensor-product basis (no 4 x 4 window)."""
    nx, ny = lattice.control_mm.shape[:2]
    gx = lattice.origin_mm[0] + lattice.spacing_mm * np.arange(nx)
    gy = lattice.origin_mm[1] + lattice.spacing_mm * np.arange(ny)
    bx = de.cubic_bspline((points[:, 0:1] - gx) / lattice.spacing_mm)
    by = de.cubic_bspline((points[:, 1:2] - gy) / lattice.spacing_mm)
    return np.einsum("ma,mb,abk->mk", bx, by, lattice.control_mm)


def test_planar_lattice_matches_the_dense_sum_and_scales_linearly(phantom):
    lattice = de.regional_pull()
    rng = np.random.default_rng(3)
    nx, ny = lattice.control_mm.shape[:2]
    span = lattice.spacing_mm * np.array([nx - 1, ny - 1])
    # Points over the whole grid, beyond its outer reach, and exactly on knots.
    pts = np.c_[lattice.origin_mm + rng.uniform(-3, 1.2, (4000, 2)) * span, rng.normal(0, 5, 4000)]
    knots = np.c_[lattice.origin_mm + lattice.spacing_mm * rng.integers(-3, nx + 3, (200, 2)),
                  np.zeros(200)]
    pts = np.vstack([pts, knots])
    np.testing.assert_allclose(lattice.field(pts), _dense_field(lattice, pts), atol=1e-12)
    far = lattice.origin_mm + span + 2 * lattice.spacing_mm + 1e-9
    assert not lattice.field(np.array([[*far, 0.0], [lattice.origin_mm[0] - 2 * lattice.spacing_mm,
                                                     0.0, 0.0]])).any()
    # Constant along z; linear in magnitude and ramp fraction.
    v = phantom.vertices[::11]
    np.testing.assert_allclose(lattice.field(v), lattice.field(v + [0, 0, 40.0]), atol=1e-15)
    three = de.make_deformation("pull", 3.0, phantom)
    assert isinstance(three, de.PlanarLattice) and isinstance(three, de.Deformation)
    np.testing.assert_allclose(three.displacement(v, 0.5), 1.5 * lattice.field(v), atol=1e-12)
    # A uniform control grid is a translation wherever the full 4 x 4 window is inside.
    uniform = de.PlanarLattice([0.0, 0.0], 2.0, np.broadcast_to([1.0, -2.0, 0.5], (9, 9, 3)), 2.0)
    inner = np.c_[rng.uniform(4.0, 12.0, (500, 2)), rng.normal(size=500)]
    np.testing.assert_allclose(uniform.displacement(inner, 1.0),
                               np.broadcast_to([2.0, -4.0, 1.0], (500, 3)), atol=1e-12)


def test_planar_lattice_errors_name_the_source_and_field():
    good = de.regional_pull().to_dict()
    assert de.PlanarLattice.from_dict(good, 2.0).magnitude_mm == 2.0
    bad = dict(good, shape=[2, 2])
    with pytest.raises(ValueError, match="lattice.py: not a planar lattice.*'shape' says"):
        de.PlanarLattice.from_dict(bad, where="lattice.py")
    with pytest.raises(ValueError, match="KeyError.*spacing_mm"):
        de.PlanarLattice.from_dict({k: v for k, v in good.items() if k != "spacing_mm"})
    with pytest.raises(ValueError, match="finite"):
        de.PlanarLattice([0, 0], 1.0, np.full((2, 2, 3), np.nan))
    with pytest.raises(ValueError, match="spacing_mm"):
        de.PlanarLattice([0, 0], 0.0, np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match="shape"):
        de.PlanarLattice([0, 0], 1.0, np.zeros((2, 2)))


def test_shipped_lattice_module_is_what_the_fitter_writes():
    from vessel4d.synthetic import pull_fit, regional_pull_lattice

    text = pull_fit.LATTICE_MODULE.read_text()
    command = text.split("Written by ``", 1)[1].split("``", 1)[0]
    assert command.startswith("python -m vessel4d.synthetic.pull_fit")
    assert pull_fit.lattice_module_text(de.regional_pull(), command=command) == text
    assert regional_pull_lattice.LATTICE == de.regional_pull().to_dict()


def _regional_response(phantom, magnitude_mm: float, n_frames: int = 6):
    from vessel4d.io.regions import Roi
    from vessel4d.validation.trial import gt_roi_max_medians

    rois = [Roi(r["name"], r["label"], tuple(r["center_mm"]), r["radius_mm"])
            for r in ph.roi_definitions(phantom)]
    frames = de.deform_points(de.make_deformation("pull", magnitude_mm, phantom),
                              phantom.vertices, n_frames)
    return gt_roi_max_medians(frames, phantom.edges, rois)


def test_regional_pull_reproduces_the_papers_ground_truth_response(phantom):
    """Issue 17: each ROI within 15 % of Table S2's GT displacement per mm, stress at
    5 mm within a factor 1.5, measured by the validation's own GT metric on the mesh."""
    from vessel4d.validation import paper

    disp_1, stress_1 = _regional_response(phantom, 1.0)
    disp_5, stress_5 = _regional_response(phantom, 5.0)
    target_d = paper.gt_displacement_per_mm()
    target_s = paper.gt_stress_at(5.0)
    np.testing.assert_allclose(disp_1, target_d, rtol=0.15)
    np.testing.assert_allclose(disp_5 / 5.0, target_d, rtol=0.15)
    ratio = stress_5 / target_s
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    # Every ROI moves, so no (0, 0) agreement pairs (the old pull left R5 still); the
    # regional order of the paper holds: R1 > R2 > R5 > R4 > R3.
    assert disp_1.min() > 0.2
    assert list(np.argsort(-disp_1)) == [0, 1, 4, 3, 2]
    # Small strain everywhere on the vessel, not only in the ROIs (the paper's pull
    # carries the M1/M2 region along): at 5 mm the median edge changes its length by
    # < 6 %, 99 % of the edges by < 16 %, none by 20 %.
    frames = de.deform_points(de.make_deformation("pull", 5.0, phantom), phantom.vertices, 2)
    i, j = phantom.edges.T
    strain = np.abs(np.linalg.norm(frames[1, i] - frames[1, j], axis=1)
                    / np.linalg.norm(frames[0, i] - frames[0, j], axis=1) - 1.0)
    assert np.median(strain) < 0.06 and np.percentile(strain, 99) < 0.16 and strain.max() < 0.2
    # The rig's tubing holds the vessel ends: they move < 0.25 mm per mm of pull.
    from vessel4d.synthetic.pull_fit import vessel_ends
    ends = np.linalg.norm(de.regional_pull().field(vessel_ends(phantom)), axis=1)
    assert ends.max() < 0.25, ends
