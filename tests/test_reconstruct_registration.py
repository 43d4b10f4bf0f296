"""Rigid pre-registration of the frames (vessel4d.reconstruct.registration) and the global
translation of the deformation field."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vessel4d.errors import InputError
from vessel4d.reconstruct import registration
from vessel4d.synthetic import cameras, phantom

torch = pytest.importorskip("torch")

from vessel4d.reconstruct.deformation import DeformationField  # noqa: E402
from vessel4d.reconstruct.hexplane import HexPlaneField  # noqa: E402


@pytest.fixture(scope="module")
def scene():
    ph = phantom.build_phantom()
    rig = cameras.paper_rig(scale=0.15)
    points, _, _ = phantom.sample_surface(ph.vertices, ph.faces, 3000, seed=2)
    return ph, rig, points


def _silhouettes(rig, vertices, faces):
    """Exact-enough silhouettes: every projected triangle filled (one cv2 call per view)."""
    masks = []
    for v in range(len(rig)):
        cam = vertices @ rig.R_cam_world[v].T + rig.t_cam_world[v]
        uv = cam[:, :2] / cam[:, 2:3] @ rig.K[v][:2, :2].T + rig.K[v][:2, 2]
        width, height = rig.image_size[v]
        canvas = np.zeros((height, width), np.uint8)
        # 4 fractional bits: sub-pixel vertex positions, so a 0.1 mm shift changes the mask.
        cv2.fillPoly(canvas, list(np.rint(uv[faces] * 16).astype(np.int32)), 1, shift=4)
        masks.append(canvas.astype(bool))
    return np.stack(masks)


def _frames(rig, ph, displacements):
    return np.stack([_silhouettes(rig, ph.vertices + d, ph.faces) for d in displacements], axis=1)


def _cams(rig):
    return rig.K, rig.R_cam_world, rig.t_cam_world


def test_signed_distance_is_negative_inside_and_euclidean():
    mask = np.zeros((41, 41), bool)
    mask[10:31, 10:31] = True
    sdf = registration.signed_distance_px(mask)
    assert sdf[20, 20] < 0 and sdf[0, 20] > 0
    # Hand-derived: pixel (20, 0) is 10 px left of the first mask column; (20, 20) is
    # 11 px from the nearest background pixel (cv2 measures pixel centre to pixel centre).
    assert sdf[20, 0] == pytest.approx(10.0, abs=1e-3)
    assert sdf[20, 20] == pytest.approx(-11.0, abs=1e-3)
    assert sdf[0, 0] == pytest.approx(np.hypot(10, 10), abs=0.02)


def test_rigid_translation_is_recovered_far_beyond_the_vessel_width(scene):
    ph, rig, points = scene
    # 10.4 mm in 4 steps of 2.6 mm: each step is wider than the ~3 mm vessel.
    truth = np.array([[0, 0, 0], [2.0, -1.0, 1.5], [4.0, -2.0, 3.0], [6.0, -3.0, 4.5],
                      [8.0, -4.0, 6.0]])
    masks = _frames(rig, ph, truth[:, None, :])
    found, residual = registration.silhouette_translations(masks, *_cams(rig), points)
    np.testing.assert_array_equal(found[0], 0.0)
    np.testing.assert_allclose(found, truth, atol=0.05)
    assert residual[0] == 0.0 and residual.max() < 0.5


def test_a_local_motion_leaves_the_estimate_near_zero(scene):
    ph, rig, points = scene
    # A smooth 5 mm pull of the vertices beyond x0 (about a fifth of the vessel), the
    # rest still: the robust estimate must not follow the pulled segment.
    x = ph.vertices[:, 0]
    x0 = np.quantile(x, 0.8)
    weight = np.clip((x - x0) / 5.0, 0.0, 1.0)
    pulls = [np.outer(weight, [a, 0.0, 0.0]) for a in (0.0, 2.5, 5.0)]
    masks = _frames(rig, ph, pulls)
    found, residual = registration.silhouette_translations(masks, *_cams(rig), points)
    assert np.abs(found).max() < 0.15
    # The residual reports that part of the object moved on its own.
    assert residual[2] > residual[1] > 0.1


def test_registration_input_errors(scene):
    ph, rig, points = scene
    masks = _frames(rig, ph, [np.zeros(3), np.zeros(3)])
    K, R, t = _cams(rig)
    with pytest.raises(InputError, match="views, frames"):
        registration.silhouette_translations(masks[:, 0], K, R, t, points)
    with pytest.raises(InputError, match="do not match"):
        registration.silhouette_translations(masks, K[:2], R, t, points)
    with pytest.raises(InputError, match="non-empty"):
        registration.silhouette_translations(masks, K, R, t, points[:0])
    with pytest.raises(InputError, match="truncation_px"):
        registration.silhouette_translations(masks, K, R, t, points, truncation_px=(5.0, 0.0))
    empty = masks.copy()
    empty[3, 0] = False
    with pytest.raises(InputError, match=r"views \[3\]"):
        registration.silhouette_translations(empty, K, R, t, points)


def _field():
    return DeformationField(HexPlaneField([-5.0] * 3, [5.0] * 3, resolution=(4, 4, 4, 3),
                                          multires=(1,), feature_dim=4), net_width=8)


def test_global_translation_is_piecewise_linear_and_saved():
    field = _field()
    knots = np.array([0.0, 0.25, 1.0])
    values = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, 0.5], [4.0, 1.0, 0.5]])
    means = torch.zeros(5, 3)
    scales, quats = torch.zeros(5, 3), torch.tensor([[1.0, 0, 0, 0]]).repeat(5, 1)
    # Unset: the identity at initialisation, as before.
    assert torch.equal(field(means, scales, quats, 0.7)[0], means)
    field.set_global_translation(knots, values)
    for time in (0.0, 0.1, 0.25, 0.6, 1.0):
        expected = [np.interp(time, knots, values[:, k]) for k in range(3)]
        moved = field(means, scales, quats, time)[0].detach()
        np.testing.assert_allclose(moved.numpy(), np.tile(expected, (5, 1)), atol=1e-6)
    per_gaussian = field.global_translation(torch.tensor([0.0, 0.625, 1.0]))
    np.testing.assert_allclose(per_gaussian.numpy(), [[0, 0, 0], [2.5, -0.5, 0.5], [4, 1, 0.5]],
                               atol=1e-6)
    # Static (coarse stage) ignores it; a checkpoint carries it.
    assert torch.equal(field(means, scales, quats, 0.6, static=True)[0], means)
    restored = _field()
    restored.set_global_translation(knots, np.zeros((3, 3)))
    restored.load_state_dict(field.state_dict())
    assert torch.equal(restored.global_translation(0.6), field.global_translation(0.6))
    with pytest.raises(InputError, match="increasing"):
        field.set_global_translation([0.0, 0.0], np.zeros((2, 3)))
    with pytest.raises(InputError, match=r"\(K, 3\)"):
        field.set_global_translation([0.0, 1.0], np.zeros((3, 3)))


@pytest.mark.parametrize("use_loops", [True, False])
def test_view_sampler_matches_scipy_bilinear_per_view(use_loops):
    from scipy.ndimage import map_coordinates

    from vessel4d.reconstruct.registration import _ViewSampler

    rng = np.random.default_rng(3)
    n_views, height, width = 3, 17, 23
    fields = rng.normal(size=(n_views, height, width))
    K = np.array([[[30.0, 0, 11], [0, 32.0, 8], [0, 0, 1]]] * n_views)
    K[1, 0, 0] = 45.0
    R = np.stack([np.eye(3)] * n_views)
    R[2] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    t = np.array([[0.0, 0, 10], [0.5, -0.2, 12], [0.0, 0, 10]])
    # Points that land inside, on and beyond the borders of every view.
    points = rng.uniform(-4, 4, size=(200, 3))
    sampler = _ViewSampler(K, R, t, use_loops=use_loops)
    assert (sampler.loops is not None) == use_loops   # numba is installed with the extra
    got = sampler.sample(fields, points)
    for v in range(n_views):
        cam = points @ R[v].T + t[v]
        uv = cam[:, :2] / cam[:, 2:3] @ K[v, :2, :2].T + K[v, :2, 2]
        expected = map_coordinates(fields[v], [uv[:, 1], uv[:, 0]], order=1, mode="nearest")
        np.testing.assert_allclose(got[v], expected, atol=1e-12)
        outside = (uv[:, 0] < 0) | (uv[:, 0] > width - 1) | (uv[:, 1] < 0) | (uv[:, 1] > height - 1)
        assert outside.any() and (~outside).any()
    # A NaN point samples NaN in every view, as the numpy path does.
    points[5] = np.nan
    got = sampler.sample(fields, points)
    assert np.isnan(got[:, 5]).all() and not np.isnan(np.delete(got, 5, axis=1)).any()
