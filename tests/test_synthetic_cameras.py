"""Camera rigs of the synthetic phantom against hand-derived pinhole geometry."""

from __future__ import annotations

import numpy as np
import pytest

from vessel4d.synthetic.cameras import (
    PAPER_CAMERA_CENTERS_MM,
    RIG_PRESETS,
    Rig,
    look_at,
    paper_rig,
    pixel_rays,
    project,
    ring_rig,
)


def _single_camera_rig(R, t, *, f=1000.0, cx=319.5, cy=239.5, size=(640, 480)) -> Rig:
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    return Rig(names=("cam",), K=K[None], R_cam_world=R[None], t_cam_world=t[None], image_size=[size])


@pytest.mark.parametrize(
    "center, target, up",
    [
        ((100.0, -50.0, 80.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        ((-30.0, 200.0, -120.0), (5.0, -3.0, 2.0), (0.0, 0.0, 1.0)),
        ((10.0, 20.0, 300.0), (10.0, 20.0, 0.0), (0.0, 0.0, 1.0)),  # view parallel to up
        ((0.0, 0.0, -250.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # from straight below
    ],
)
def test_look_at_rotation_target_and_up(center, target, up):
    R, t = look_at(center, target, up=up)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    # The centre maps to the camera origin, the target onto the +z axis.
    np.testing.assert_allclose(R @ np.asarray(center) + t, 0.0, atol=1e-9)
    rig = _single_camera_rig(R, t)
    uv, depth = project(rig, 0, np.asarray(target)[None])
    np.testing.assert_allclose(uv[0], [319.5, 239.5], atol=1e-9)
    assert depth[0] == pytest.approx(np.linalg.norm(np.subtract(target, center)))
    # A point displaced along `up` (or along world y in the parallel fallback)
    # appears higher in the image (smaller v) and not sideways.
    z = np.subtract(target, center) / np.linalg.norm(np.subtract(target, center))
    upv = np.asarray(up, dtype=float)
    if np.linalg.norm(np.cross(upv, z)) < 1e-9:
        upv = np.array([0.0, 1.0, 0.0])
    uv_up, _ = project(rig, 0, (np.asarray(target) + 5.0 * upv)[None])
    assert uv_up[0, 1] < uv[0, 1] - 1.0
    assert abs(uv_up[0, 0] - uv[0, 0]) < 1e-6


def test_look_at_rejects_degenerate_input():
    with pytest.raises(ValueError):
        look_at((1.0, 2.0, 3.0), (1.0, 2.0, 3.0))
    with pytest.raises(ValueError):
        look_at((1.0, 2.0, 3.0), up=(0.0, 0.0, 0.0))


def test_project_matches_hand_derived_pinhole():
    # Camera at the origin looking down world +z with the identity rotation.
    rig = _single_camera_rig(np.eye(3), np.zeros(3), f=800.0, cx=300.0, cy=200.0)
    pts = np.array([[0.0, 0.0, 250.0], [10.0, 0.0, 200.0], [0.0, -4.0, 100.0], [3.0, 6.0, 150.0]])
    uv, depth = project(rig, 0, pts)
    expected = np.array(
        [
            [300.0, 200.0],
            [300.0 + 800.0 * 10.0 / 200.0, 200.0],
            [300.0, 200.0 - 800.0 * 4.0 / 100.0],  # -y (world up here) -> smaller v
            [300.0 + 800.0 * 3.0 / 150.0, 200.0 + 800.0 * 6.0 / 150.0],
        ]
    )
    np.testing.assert_allclose(uv, expected, atol=1e-12)
    np.testing.assert_allclose(depth, pts[:, 2])
    # A translated camera: p_cam = R p + t.
    t = np.array([1.0, -2.0, 50.0])
    rig2 = _single_camera_rig(np.eye(3), t, f=800.0, cx=300.0, cy=200.0)
    uv2, depth2 = project(rig2, 0, pts)
    pc = pts + t
    np.testing.assert_allclose(uv2, 800.0 * pc[:, :2] / pc[:, 2:] + [300.0, 200.0], atol=1e-12)
    np.testing.assert_allclose(depth2, pc[:, 2])


def test_paper_rig_layout():
    rig = paper_rig()
    assert rig.names == tuple(f"cam{i}" for i in range(1, 10))
    assert len(rig) == 9
    np.testing.assert_allclose(rig.centers(), [PAPER_CAMERA_CENTERS_MM[i] for i in range(1, 10)], atol=1e-9)
    dist = np.linalg.norm(rig.centers(), axis=1)
    # The paper quotes 230-271 mm (whole millimetres); cam7 is 229.54 mm.
    assert np.round(dist).min() == 230.0 and np.round(dist).max() == 271.0
    assert dist.mean() == pytest.approx(247.0, abs=2.0)
    # Cameras 1, 3, 8, 9 look up at the board from below.
    assert np.flatnonzero(rig.centers()[:, 2] < 0).tolist() == [0, 2, 7, 8]
    np.testing.assert_array_equal(rig.image_size, np.full((9, 2), 1360))
    np.testing.assert_allclose(rig.K[:, 0, 0], 3200.0)
    for c in range(9):
        uv, depth = project(rig, c, np.zeros((1, 3)))
        np.testing.assert_allclose(uv[0], [679.5, 679.5], atol=1e-9)
        assert depth[0] == pytest.approx(dist[c])
        np.testing.assert_allclose(rig.R_cam_world[c] @ rig.R_cam_world[c].T, np.eye(3), atol=1e-12)


def test_rig_arrays_are_read_only_and_checked():
    rig = paper_rig(scale=0.2)
    with pytest.raises(ValueError):
        rig.K[0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        Rig(names=("a", "b"), K=rig.K[:1], R_cam_world=rig.R_cam_world[:2],
            t_cam_world=rig.t_cam_world[:2], image_size=rig.image_size[:2])


@pytest.mark.parametrize("scale", [0.2, 0.5, 0.37])
def test_scaled_rig_is_resampled_full_resolution(scale):
    full, small = paper_rig(), paper_rig(scale=scale)
    assert int(small.image_size[0, 0]) == round(1360 * scale)
    np.testing.assert_allclose(small.K[:, 0, 0], 3200.0 * scale)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-30.0, 30.0, size=(200, 3))
    for c in range(9):
        uv_f, d_f = project(full, c, pts)
        uv_s, d_s = project(small, c, pts)
        np.testing.assert_allclose(uv_s + 0.5, scale * (uv_f + 0.5), atol=1e-9)
        np.testing.assert_allclose(d_s, d_f)
    if scale == 0.2:
        assert tuple(small.image_size[0]) == (272, 272)
        np.testing.assert_allclose(small.K[0], [[640.0, 0, 135.5], [0, 640.0, 135.5], [0, 0, 1]])


def test_ring_rig_two_rings():
    rig = ring_rig()
    assert len(rig) == 9 and rig.names[-1] == "cam9"
    c = rig.centers()
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 247.0)
    z = c[:, 2]
    assert (z < 0).sum() == 5 and (z > 0).sum() == 4
    np.testing.assert_allclose(np.abs(z), 247.0 * np.sin(np.deg2rad(35.0)))
    az = np.rad2deg(np.arctan2(c[:, 1], c[:, 0])) % 360.0
    np.testing.assert_allclose(az[:5], [0, 72, 144, 216, 288], atol=1e-9)
    np.testing.assert_allclose(az[5:], [45, 135, 225, 315], atol=1e-9)
    for cam in range(9):
        uv, _ = project(rig, cam, np.zeros((1, 3)))
        np.testing.assert_allclose(uv[0], [679.5, 679.5], atol=1e-9)
    assert set(RIG_PRESETS) == {"paper", "ring"}
    assert len(RIG_PRESETS["ring"](n_lower=3, n_upper=2)) == 5


def test_pixel_rays_reproject_to_pixel_centres():
    rig = paper_rig(scale=0.1)  # 136 x 136
    w, h = rig.image_size[4]
    origins, dirs = pixel_rays(rig, 4)
    assert origins.shape == dirs.shape == (h * w, 3)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(origins, np.broadcast_to(rig.centers()[4], origins.shape))
    uv, depth = project(rig, 4, origins + 100.0 * dirs)
    vv, uu = np.mgrid[0:h, 0:w]
    np.testing.assert_allclose(uv, np.stack([uu.ravel(), vv.ravel()], axis=1), atol=1e-6)
    assert np.all(depth > 0)


def test_pixel_rays_supersample_ordering():
    rig = paper_rig(scale=0.05)  # 68 x 68
    s = 3
    w, h = rig.image_size[2]
    origins, dirs = pixel_rays(rig, 2, supersample=s)
    assert dirs.shape == (h * w * s * s, 3)
    uv, _ = project(rig, 2, origins + 50.0 * dirs)
    uv = uv.reshape(h, w, s, s, 2)
    offs = (np.arange(s) + 0.5) / s - 0.5
    for v, u in [(0, 0), (5, 17), (h - 1, w - 1)]:
        for i in range(s):
            for j in range(s):
                np.testing.assert_allclose(uv[v, u, i, j], [u + offs[j], v + offs[i]], atol=1e-6)
    # The sample mean of every pixel is its centre, and all samples stay inside it.
    vv, uu = np.mgrid[0:h, 0:w]
    np.testing.assert_allclose(uv.mean(axis=(2, 3)), np.stack([uu, vv], axis=-1), atol=1e-6)
    centre = np.stack([uu, vv], axis=-1)[:, :, None, None, :]
    assert np.abs(uv - centre).max() < 0.5
