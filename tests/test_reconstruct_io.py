"""Initialisation (visual hull), D-NeRF export, diagnostics and trajectories export."""

from __future__ import annotations

import json
import math
import time

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from vessel4d.errors import InputError
from vessel4d.io import read_artifact, sha256_path, write_artifact
from vessel4d.reconstruct import diagnostics, init, interop, preview
from vessel4d.synthetic import cameras, phantom, render

# ----------------------------------------------------------------------------- fixtures

RED, BLUE = (0.9, 0.2, 0.1), (0.1, 0.3, 0.9)
SPLIT_X_MM = 5.0


@pytest.fixture(scope="session")
def synthetic_frame0():
    """The rest phantom seen by the paper rig at scale 0.2 (272 px): masks and images."""
    ph = phantom.build_phantom()
    rig = cameras.paper_rig(scale=0.2)
    centroid_x = ph.vertices[ph.faces].mean(axis=1)[:, 0]

    def shade(face, bary):
        return np.where(centroid_x[face][:, None] > SPLIT_X_MM, [RED], [BLUE])

    results = [render.render_mesh(rig, c, ph.vertices, ph.faces, shade_fn=shade, supersample=3,
                                  ambient=1.0) for c in range(len(rig))]
    masks = np.stack([r.coverage >= 0.5 for r in results])
    images = np.stack([np.where(m[:, :, None], r.image, 0) for r, m in zip(results, masks)])
    gt, _, _ = phantom.sample_surface(ph.vertices, ph.faces, 100_000, seed=1)
    return dict(rig=rig, masks=masks, images=images, gt=gt, phantom=ph)


def _cams(rig):
    return rig.K, rig.R_cam_world, rig.t_cam_world, rig.image_size


# ----------------------------------------------------------------------------- visual hull


def test_visual_hull_contains_surface_and_is_tight(synthetic_frame0):
    d = synthetic_frame0
    start = time.perf_counter()
    hull = init.carve_visual_hull(d["masks"], *_cams(d["rig"]), voxel_mm=0.5)
    points, colors = init.visual_hull_points(d["masks"], *_cams(d["rig"]), images=d["images"],
                                             voxel_mm=0.5, n_points=20_000)
    elapsed = time.perf_counter() - start
    contained = hull.contains(d["gt"]).mean()
    dist, _ = cKDTree(d["gt"]).query(points.astype(np.float64))
    # Measured: containment 1.000, median 0.70 mm, p90 1.2 mm, ~1 s for both calls.
    assert contained >= 0.99
    assert np.median(dist) < 1.0
    assert np.percentile(dist, 90) < 2.0
    assert elapsed < 10.0
    assert points.shape == (20_000, 3) and points.dtype == np.float32
    assert colors.shape == (20_000, 3) and colors.dtype == np.float32
    # Points come from the hull's surface voxels (jitter stays in the voxel).
    assert hull.contains(points).mean() > 0.999
    # Hull volume is bounded below by the true volume and not wildly larger.
    true_volume = abs(float(np.sum(np.einsum(
        "ij,ij->i", d["phantom"].vertices[d["phantom"].faces[:, 0]],
        np.cross(d["phantom"].vertices[d["phantom"].faces[:, 1]],
                 d["phantom"].vertices[d["phantom"].faces[:, 2]])))) / 6.0)
    assert true_volume < hull.volume_mm3 < 4.0 * true_volume


def test_visual_hull_colours_follow_the_images(synthetic_frame0):
    d = synthetic_frame0
    points, colors = init.visual_hull_points(d["masks"], *_cams(d["rig"]), images=d["images"],
                                             n_points=5000, seed=3)
    red_side = points[:, 0] > SPLIT_X_MM + 4
    blue_side = points[:, 0] < SPLIT_X_MM - 4
    assert red_side.sum() > 200 and blue_side.sum() > 200
    np.testing.assert_allclose(np.median(colors[red_side], axis=0), RED, atol=0.02)
    np.testing.assert_allclose(np.median(colors[blue_side], axis=0), BLUE, atol=0.02)
    grey_pts, grey = init.visual_hull_points(d["masks"], *_cams(d["rig"]), n_points=100)
    assert np.all(grey == 0.5)


def test_visual_hull_min_views_tolerates_one_bad_mask(synthetic_frame0):
    d = synthetic_frame0
    masks = d["masks"].copy()
    bad = masks[4]
    cols = np.flatnonzero(bad.any(axis=0))
    bad[:, : cols[len(cols) // 2]] = False  # a segmentation that lost half the vessel
    strict = init.carve_visual_hull(masks, *_cams(d["rig"]))
    robust = init.carve_visual_hull(masks, *_cams(d["rig"]), min_views=len(masks) - 1)
    assert strict.contains(d["gt"]).mean() < 0.8
    assert robust.contains(d["gt"]).mean() >= 0.99


def _ball_disks(rig, centre, radius_mm):
    """(V, H, W) bool: each camera's image of a ball (its outline drawn as a filled disk)."""
    disks = []
    for c in range(len(rig)):
        w, h = (int(v) for v in rig.image_size[c])
        pc = rig.R_cam_world[c] @ np.asarray(centre, float) + rig.t_cam_world[c]
        uv = (rig.K[c] @ pc)[:2] / pc[2]
        disk = np.zeros((h, w), np.uint8)
        cv2.circle(disk, (int(round(uv[0])), int(round(uv[1]))),
                   int(math.ceil(rig.K[c, 0, 0] * radius_mm / pc[2])), 1, thickness=-1)
        disks.append(disk.astype(bool))
    return np.stack(disks)


def test_visual_hull_unknown_pixels_carve_nothing(synthetic_frame0):
    d = synthetic_frame0
    full = init.carve_visual_hull(d["masks"], *_cams(d["rig"]))
    # A strut in front of the vessel in three views: its band hides the vessel there.
    masks, unknown = d["masks"].copy(), np.zeros_like(d["masks"])
    for v in (1, 4, 7):
        rows = np.flatnonzero(masks[v].any(axis=1))
        band = slice(rows[len(rows) // 3], rows[len(rows) // 3] + 12)
        unknown[v, band] = True
        masks[v, band] = False
    strict = init.carve_visual_hull(masks, *_cams(d["rig"]))
    hull = init.carve_visual_hull(masks, *_cams(d["rig"]), unknown=unknown)
    lost, kept = strict.contains(d["gt"]).mean(), hull.contains(d["gt"]).mean()
    print(f"hidden band: containment {lost:.3f} -> {kept:.3f}, volume "
          f"{hull.volume_mm3 / full.volume_mm3 - 1:+.2%} against the intact hull")
    assert lost < 0.95 and kept >= 0.999
    # Measured +4.7 %: where a band carves nothing, six views still do.
    assert full.volume_mm3 <= hull.volume_mm3 < 1.08 * full.volume_mm3
    # An occluder seen everywhere (a ball away from the vessel, unknown in every view)
    # stays out: it is vessel in no view; as vessel in a bare majority it would be in.
    centre, radius = np.array([0.0, -8.0, 0.0]), 2.0
    ball = init.carve_visual_hull(d["masks"], *_cams(d["rig"]),
                                  unknown=_ball_disks(d["rig"], centre, radius) & ~d["masks"])
    inner = centre + np.random.default_rng(0).uniform(-0.5, 0.5, (200, 3))
    assert not ball.contains(inner).any()
    assert abs(ball.volume_mm3 - full.volume_mm3) < 0.02 * full.volume_mm3
    disks = _ball_disks(d["rig"], centre, radius)
    half = len(disks) // 2 + 1
    control = init.carve_visual_hull(np.concatenate([d["masks"][:half] | disks[:half],
                                                     d["masks"][half:]]),
                                     *_cams(d["rig"]), unknown=np.concatenate(
                                         [np.zeros_like(disks[:half]), disks[half:]]))
    assert control.contains(inner).all()
    with pytest.raises(InputError, match="unknown has shape"):
        init.carve_visual_hull(d["masks"], *_cams(d["rig"]), unknown=unknown[:3])


def test_visual_hull_input_errors(synthetic_frame0):
    d = synthetic_frame0
    with pytest.raises(InputError, match="min_views"):
        init.visual_hull_points(d["masks"], *_cams(d["rig"]), min_views=10)
    empty = d["masks"].copy()
    empty[2] = False
    with pytest.raises(InputError, match=r"views \[2\] are empty"):
        init.visual_hull_points(empty, *_cams(d["rig"]))
    with pytest.raises(InputError, match="image_size"):
        init.visual_hull_points(d["masks"][:, :100], *_cams(d["rig"]))
    with pytest.raises(InputError, match="K has shape"):
        init.visual_hull_points(d["masks"], d["rig"].K[:3], *_cams(d["rig"])[1:])


def test_frustum_bounds_and_random_points(synthetic_frame0):
    d = synthetic_frame0
    bounds = init.view_frustum_bounds(*_cams(d["rig"]))
    verts = d["phantom"].vertices
    assert np.all(bounds[0] < verts.min(axis=0)) and np.all(bounds[1] > verts.max(axis=0))
    # Every corner of the box's inner 80 % is seen by all nine views.
    inner = bounds.mean(axis=0) + 0.4 * (bounds[1] - bounds[0]) * np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    rig = d["rig"]
    for c in range(len(rig)):
        uv, depth = cameras.project(rig, c, inner)
        assert np.all(depth > 0)
    pts, cols = init.random_volume_points(bounds, 1000, seed=7)
    assert pts.shape == (1000, 3) and pts.dtype == np.float32
    lo, hi = bounds.astype(np.float32)
    assert np.all(pts >= lo) and np.all(pts <= hi)
    np.testing.assert_array_equal(cols, 0.5)
    np.testing.assert_array_equal(pts, init.random_volume_points(bounds, 1000, seed=7)[0])
    with pytest.raises(InputError, match="bounds_mm"):
        init.random_volume_points([[0, 0, 0], [1, -1, 1]], 10)


def _write_views(path, images, masks, K, R, t, time_s=None):
    n_views, n_frames, h, w = masks.shape
    write_artifact(path, "views", {
        "images": images, "masks": masks,
        "view_names": [f"cam{v + 1}" for v in range(n_views)],
        "time_s": np.arange(n_frames, dtype=np.float64) * 0.05 if time_s is None else time_s,
        "K": K, "R_cam_world": R, "t_cam_world": t,
        "image_size": np.tile([w, h], (n_views, 1)).astype(np.int32),
        "crop_box": np.tile([0, 0, w, h], (n_views, 1)).astype(np.int32),
    }, attrs={"undistorted": True})
    return path


def test_hull_points_from_views_matches_arrays(synthetic_frame0, tmp_path):
    d = synthetic_frame0
    rig = d["rig"]
    path = _write_views(tmp_path / "views.h5", d["images"][:, None], d["masks"][:, None],
                        rig.K, rig.R_cam_world, rig.t_cam_world)
    from_file = init.hull_points_from_views(path, n_points=500)
    direct = init.visual_hull_points(d["masks"], *_cams(rig), images=d["images"], n_points=500)
    np.testing.assert_array_equal(from_file[0], direct[0])
    np.testing.assert_array_equal(from_file[1], direct[1])
    with pytest.raises(InputError, match="frame 3"):
        init.hull_points_from_views(path, frame=3)


# ----------------------------------------------------------------------------- D-NeRF export

W = 64
BLOB_SIGMA_PX = 1.6
WORLD_POINTS = np.array([[1.0, -2.0, 0.5], [-6.0, 4.0, -1.0], [5.0, 5.0, 2.0]])


def _export_cameras():
    """Three views whose principal points are off-centre, focal lengths differ, and
    whose optical axes miss the world origin (t_x != 0)."""
    centres = [(-14.7, 196.3, -123.7), (208.5, -45.3, 136.4), (20.5, -215.7, 121.1)]
    targets = [(6.0, -4.0, 1.0), (-5.0, 3.0, 0.0), (0.0, 0.0, 0.0)]
    Ks = [np.array([[310.0, 0, 27.2], [0, 312.5, 36.9], [0, 0, 1]]),
          np.array([[305.0, 0, 35.8], [0, 305.0, 29.1], [0, 0, 1]]),
          np.array([[300.0, 0, (W - 1) / 2], [0, 300.0, (W - 1) / 2], [0, 0, 1]])]
    poses = [cameras.look_at(c, tg) for c, tg in zip(centres, targets)]
    return np.stack(Ks), np.stack([p[0] for p in poses]), np.stack([p[1] for p in poses])


def _blob_views(K, R, t, n_frames=3):
    """Views showing Gaussian blobs at the projections of WORLD_POINTS (moving in time)."""
    n = len(K)
    images = np.zeros((n, n_frames, W, W, 3), dtype=np.uint8)
    masks = np.zeros((n, n_frames, W, W), dtype=bool)
    yy, xx = np.mgrid[0:W, 0:W].astype(np.float64)
    for v in range(n):
        for k in range(n_frames):
            uv = _cv_project(K[v], R[v], t[v], WORLD_POINTS[:1] + [0.0, 0.5 * k, 0.0])[0]
            blob = np.exp(-((xx - uv[0]) ** 2 + (yy - uv[1]) ** 2) / (2 * BLOB_SIGMA_PX ** 2))
            masks[v, k] = blob > 0.01
            images[v, k] = np.where(masks[v, k][:, :, None], [200, 120, 40], 0)
    return images, masks


def _cv_project(K, R, t, points):
    rvec = cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0]
    uv, _ = cv2.projectPoints(np.asarray(points, dtype=np.float64), rvec,
                              np.asarray(t, dtype=np.float64), K, None)
    return uv.reshape(-1, 2)


def _reference_reader_project(frame, angle_x, points_units, size):
    """Projection exactly as hustvl/4DGaussians' D-NeRF reader + rasterizer do it."""
    matrix = np.linalg.inv(np.array(frame["transform_matrix"]))
    R = -np.transpose(matrix[:3, :3])
    R[:, 0] = -R[:, 0]
    T = -matrix[:3, 3]
    pc = points_units @ R + T  # getWorld2View2: p_cam = R^T p + T
    focal = size / (2.0 * math.tan(angle_x / 2.0))
    ndc = pc[:, :2] / pc[:, 2:3] * focal / (size / 2.0)
    return ((ndc + 1.0) * size - 1.0) * 0.5  # ndc2Pix


def _fixed_3dgs_reader_project(frame, angle_x, points_units, size):
    """Projection of the fixed 3DGS Blender reader (c2w[:3, 1:3] *= -1)."""
    c2w = np.array(frame["transform_matrix"])
    c2w[:3, 1:3] *= -1
    w2c = np.linalg.inv(c2w)
    pc = points_units @ w2c[:3, :3].T + w2c[:3, 3]
    focal = size / (2.0 * math.tan(angle_x / 2.0))
    return focal * pc[:, :2] / pc[:, 2:3] + (size - 1) / 2.0


@pytest.fixture(scope="module")
def blob_views(tmp_path_factory):
    K, R, t = _export_cameras()
    images, masks = _blob_views(K, R, t)
    path = _write_views(tmp_path_factory.mktemp("dnerf") / "views.h5", images, masks, K, R, t)
    return dict(path=path, K=K, R=R, t=t, images=images, masks=masks)


def _load(out, name):
    return json.loads((out / name).read_text())


def _frames_by_stem(out):
    frames = {}
    for name in ("transforms_train.json", "transforms_test.json"):
        data = _load(out, name)
        for fr in data["frames"]:
            frames[fr["file_path"]] = (fr, data["camera_angle_x"])
    return frames


def test_dnerf_export_reprojects_through_the_reference_reader(blob_views, tmp_path):
    b = blob_views
    scale = 50.0
    out = interop.export_dnerf(b["path"], tmp_path / "ds", test_views=("cam3",),
                               scale_mm_per_unit=scale, progress=False)
    frames = _frames_by_stem(out)
    assert sorted(frames) == sorted(
        [f"train/cam{v}_{k:05d}" for v in (1, 2) for k in range(3)]
        + [f"test/cam3_{k:05d}" for k in range(3)])
    focal = float(np.min(b["K"][:, [0, 1], [0, 1]]))
    angle = _load(out, "transforms_train.json")["camera_angle_x"]
    assert angle == pytest.approx(2 * math.atan(W / (2 * focal)), rel=1e-12)
    assert _load(out, "transforms_val.json") == _load(out, "transforms_test.json")
    record = yaml.safe_load((out / interop.EXPORT_RECORD).read_text())
    assert record["source"]["sha256"] == sha256_path(b["path"])
    assert record["scale_mm_per_unit"] == scale
    assert record["import_with"] == {"source_format": "ply-4dgs", "mm_per_unit": scale}

    probe = WORLD_POINTS / scale
    for v in range(3):
        split = "test" if v == 2 else "train"
        for k in range(3):
            fr, angle_x = frames[f"{split}/cam{v + 1}_{k:05d}"]
            assert fr["time"] == pytest.approx(k / 2)
            H = np.array(record["views"][v]["homography"])
            uv_view = _cv_project(b["K"][v], b["R"][v], b["t"][v], WORLD_POINTS)
            expected = cv2.perspectiveTransform(uv_view[None], H)[0]
            for reader in (_reference_reader_project, _fixed_3dgs_reader_project):
                np.testing.assert_allclose(reader(fr, angle_x, probe, W), expected, atol=1e-6)
            # After the reader's resize to 800 px (pixel edges scale by 800 / W).
            at800 = _reference_reader_project(fr, angle_x, probe, 800)
            np.testing.assert_allclose(at800, (expected + 0.5) * 800 / W - 0.5, atol=1e-5)
            # The resampled image shows the blob where the exported camera projects it.
            rgba = cv2.cvtColor(cv2.imread(str(out / f"{fr['file_path']}.png"),
                                           cv2.IMREAD_UNCHANGED), cv2.COLOR_BGRA2RGBA)
            alpha = rgba[:, :, 3].astype(np.float64)
            moving = WORLD_POINTS[:1] + [0.0, 0.5 * k, 0.0]
            target = _reference_reader_project(fr, angle_x, moving / scale, W)[0]
            yy, xx = np.mgrid[0:W, 0:W]
            centroid = np.array([(alpha * xx).sum(), (alpha * yy).sum()]) / alpha.sum()
            np.testing.assert_allclose(centroid, target, atol=0.15)
            assert np.all(rgba[alpha > 0, :3] == [200, 120, 40])


def test_dnerf_translate_mode_and_the_reference_translation_bug(blob_views, tmp_path):
    b = blob_views
    out = interop.export_dnerf(b["path"], tmp_path / "ds", test_views=("cam3",),
                               recenter="translate", progress=False)
    frames = _frames_by_stem(out)
    record = yaml.safe_load((out / interop.EXPORT_RECORD).read_text())
    probe = WORLD_POINTS / 50.0
    for v in (0, 1):
        fr, angle_x = frames[f"train/cam{v + 1}_00000"]
        H = np.array(record["views"][v]["homography"])
        expected = cv2.perspectiveTransform(
            _cv_project(b["K"][v], b["R"][v], b["t"][v], WORLD_POINTS)[None], H)[0]
        # The fixed reader is exact; the 4DGaussians reader, which flips the sign of
        # t_x, is off by pixels for these cameras whose axes miss the origin.
        np.testing.assert_allclose(_fixed_3dgs_reader_project(fr, angle_x, probe, W), expected,
                                   atol=1e-6)
        error = np.abs(_reference_reader_project(fr, angle_x, probe, W) - expected).max()
        assert error > 2.0
    # cam3 already has the common focal length and a centred principal point: its
    # resampling is the identity, so the PNG is the view itself.
    rgba = cv2.cvtColor(cv2.imread(str(out / "test/cam3_00001.png"), cv2.IMREAD_UNCHANGED),
                        cv2.COLOR_BGRA2RGBA)
    np.testing.assert_array_equal(rgba[:, :, :3], b["images"][2, 1])
    np.testing.assert_array_equal(rgba[:, :, 3], b["masks"][2, 1].astype(np.uint8) * 255)


def test_dnerf_export_is_deterministic_and_replaces_an_export(blob_views, tmp_path):
    b = blob_views
    pts = np.array([[1.0, 2.0, 3.0], [-50.0, 0.0, 25.0]])
    cols = np.array([[1.0, 0.5, 0.0], [0.0, 0.0, 1.0]])
    first = interop.export_dnerf(b["path"], tmp_path / "a", init_points=(pts, cols),
                                 test_views=lambda name, i: i == 0, progress=False)
    second = interop.export_dnerf(b["path"], tmp_path / "b", init_points=(pts, cols),
                                  test_views=lambda name, i: i == 0, progress=False)
    files = sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(second) for p in second.rglob("*") if p.is_file())
    for rel in files:
        assert (first / rel).read_bytes() == (second / rel).read_bytes(), rel
    from plyfile import PlyData

    ply = PlyData.read(str(first / "fused.ply"))["vertex"]
    np.testing.assert_allclose(np.column_stack([ply["x"], ply["y"], ply["z"]]), pts / 50.0,
                               rtol=1e-6)
    np.testing.assert_array_equal(np.column_stack([ply["red"], ply["green"], ply["blue"]]),
                                  [[255, 128, 0], [0, 0, 255]])
    # Re-exporting into an earlier export replaces it.
    again = interop.export_dnerf(b["path"], first, test_views=(), progress=False)
    assert not (again / "fused.ply").exists()
    assert len(_load(again, "transforms_test.json")["frames"]) == 0


def test_dnerf_export_errors(blob_views, tmp_path):
    b = blob_views
    with pytest.raises(InputError, match="cam9"):
        interop.export_dnerf(b["path"], tmp_path / "x", test_views=("cam9",), progress=False)
    with pytest.raises(InputError, match="every view"):
        interop.export_dnerf(b["path"], tmp_path / "x", test_views=("cam1", "cam2", "cam3"),
                             progress=False)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not an empty folder"):
        interop.export_dnerf(b["path"], busy, progress=False)
    assert (busy / "notes.txt").read_text() == "keep me"
    with pytest.raises(InputError, match="image_format"):
        interop.export_dnerf(b["path"], tmp_path / "x", image_format="jpg", progress=False)
    # A principal point far off centre pushes the blob out of the image: refused, and
    # nothing is left behind.
    K = b["K"].copy()
    K[0, 0, 2] = -40.0
    far = _write_views(tmp_path / "far.h5", b["images"], b["masks"], K, b["R"], b["t"])
    with pytest.raises(InputError, match="cam1.*larger crop"):
        interop.export_dnerf(far, tmp_path / "y", test_views=(), progress=False)
    assert not (tmp_path / "y").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".y.")]
    # Non-square views are refused.
    rect = _write_views(tmp_path / "rect.h5", b["images"][:, :, :, :60], b["masks"][:, :, :, :60],
                        b["K"], b["R"], b["t"])
    with pytest.raises(InputError, match="square"):
        interop.export_dnerf(rect, tmp_path / "z", test_views=(), progress=False)


def _reference_perframe_plys(export, model_dir):
    """What the reference's export_perframe_3DGS.py writes after training on ``export``:
    ``gaussian_pertimestamp/time_<index:05d>.ply``, one per test camera (the order of
    transforms_test.json), each the Gaussians at that camera's normalised time; here a
    deformation that moves 4 Gaussians along +y by 0.01 units per unit of time."""
    from plyfile import PlyData, PlyElement

    folder = model_dir / "gaussian_pertimestamp"
    folder.mkdir(parents=True)
    base = np.array([[0.1, 0.2, 0.3], [-0.4, 0.0, 0.2], [0.0, -0.1, 0.0], [0.3, 0.3, -0.2]])
    props = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "scale_2"]
    for index, frame in enumerate(_load(export, "transforms_test.json")["frames"]):
        vertex = np.zeros(len(base), dtype=[(name, "f4") for name in props])
        xyz = base + [0.0, 0.01 * frame["time"], 0.0]
        for k, axis in enumerate("xyz"):
            vertex[axis] = xyz[:, k]
        vertex["scale_0"] = vertex["scale_1"] = vertex["scale_2"] = -4.0
        PlyData([PlyElement.describe(vertex, "vertex")]).write(
            str(folder / f"time_{index:05d}.ply"))
    return folder, base


def test_reference_perframe_plys_import_with_the_export_record(blob_views, tmp_path):
    """export-dnerf -> (the reference's per-frame PLYs) -> ply-4dgs import: the frame
    times and the scale come from the record; two test views double the PLYs, which the
    import refuses with and without the record instead of doubling the frames."""
    from vessel4d.io.importers import import_ply_folder

    b = blob_views
    one = interop.export_dnerf(b["path"], tmp_path / "one", test_views=("cam3",),
                               scale_mm_per_unit=40.0, progress=False)
    plys, base = _reference_perframe_plys(one, tmp_path / "model_one")
    out = import_ply_folder(plys, export_record=one)   # the folder holding the record
    np.testing.assert_array_equal(out["time_s"], [0.0, 0.05, 0.1])
    expected = (base[None] + np.array([0.0, 0.5, 1.0])[:, None, None] * [0, 0.01, 0]) * 40.0
    np.testing.assert_allclose(out["positions"], expected, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(out["scales"], np.exp(-4.0) * 40.0, rtol=1e-6)
    with pytest.raises(InputError, match="mm_per_unit 50.0 differs from the 40.0"):
        import_ply_folder(plys, export_record=one / interop.EXPORT_RECORD, mm_per_unit=50.0)
    with pytest.raises(InputError, match="not both"):
        import_ply_folder(plys, export_record=one, fps=20.0)

    two = interop.export_dnerf(b["path"], tmp_path / "two", test_views=("cam2", "cam3"),
                               progress=False)
    doubled, _ = _reference_perframe_plys(two, tmp_path / "model_two")
    assert len(list(doubled.glob("*.ply"))) == 6
    with pytest.raises(InputError, match=r"6 PLY files, but the export .* has 3 frames "
                       r"\(.*one PLY per test camera.*\['cam2', 'cam3'\] x 3 frames"):
        import_ply_folder(doubled, export_record=two)
    # Without the record the repeat of time 0 at index 3 gives it away.
    with pytest.raises(InputError, match=r"time_00003.ply: every primitive is where it is "
                       r"in time_00000.ply.*one PLY per test camera"):
        import_ply_folder(doubled, fps=20.0)
    (doubled / "time_00005.ply").unlink()
    (doubled / "time_00004.ply").unlink()
    (doubled / "time_00003.ply").unlink()
    (doubled / "time_00002.ply").unlink()
    with pytest.raises(InputError, match="2 PLY files, but the export .* has 3 frames; "
                       "expected one PLY per frame"):
        import_ply_folder(doubled, export_record=two)


def test_recentering_puts_the_origin_on_the_axis():
    K, R, t = _export_cameras()
    for v in range(3):
        K_out, R_out, t_out, H = interop.recentering(K[v], R[v], t[v], W, W, focal_px=290.0)
        np.testing.assert_allclose(t_out, [0.0, 0.0, np.linalg.norm(t[v])], atol=1e-9)
        np.testing.assert_allclose(R_out @ R_out.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(K_out, [[290, 0, 31.5], [0, 290, 31.5], [0, 0, 1]])
        # The origin's image moves to the image centre; any ray keeps its direction.
        origin_uv = _cv_project(K[v], R[v], t[v], np.zeros((1, 3)))
        np.testing.assert_allclose(cv2.perspectiveTransform(origin_uv[None], H)[0],
                                   [[31.5, 31.5]], atol=1e-9)
        uv_new = _cv_project(K_out, R_out, t_out, WORLD_POINTS)
        uv_old = _cv_project(K[v], R[v], t[v], WORLD_POINTS)
        np.testing.assert_allclose(cv2.perspectiveTransform(uv_old[None], H)[0], uv_new,
                                   atol=1e-9)


def test_blender_c2w_convention():
    R, t = cameras.look_at((0.0, -100.0, 0.0))
    c2w = interop.blender_c2w(R, t, scale_mm_per_unit=10.0)
    np.testing.assert_allclose(c2w[:3, 3], [0.0, -10.0, 0.0], atol=1e-12)
    # Blender cameras look down their -z axis: towards the origin here (+y).
    np.testing.assert_allclose(-c2w[:3, 2], [0.0, 1.0, 0.0], atol=1e-12)
    # Image "up" (-y_cv = +y_gl) is the world up (+z) that look_at was given.
    np.testing.assert_allclose(c2w[:3, 1], [0.0, 0.0, 1.0], atol=1e-12)


# ----------------------------------------------------------------------------- diagnostics


def test_psnr_matches_skimage():
    from skimage.metrics import peak_signal_noise_ratio

    rng = np.random.default_rng(0)
    target = rng.uniform(size=(24, 32, 3))
    pred = np.clip(target + rng.normal(0, 0.05, size=target.shape), 0, 1)
    assert diagnostics.psnr(pred, target) == pytest.approx(
        peak_signal_noise_ratio(target, pred, data_range=1.0), rel=1e-12)
    mask = np.zeros((24, 32), dtype=bool)
    mask[5:15, 3:20] = True
    pred_m = pred.copy()
    pred_m[~mask] = 0.0  # errors outside the mask do not count
    assert diagnostics.psnr(pred_m, target, mask) == pytest.approx(
        peak_signal_noise_ratio(target[mask], pred[mask], data_range=1.0), rel=1e-12)
    t8 = (target * 255).round().astype(np.uint8)
    p8 = (pred * 255).round().astype(np.uint8)
    assert diagnostics.psnr(p8, t8) == pytest.approx(
        peak_signal_noise_ratio(t8, p8, data_range=255), rel=1e-12)
    # Hand value: a uniform error of 0.1 is 20 dB.
    assert diagnostics.psnr(np.full((4, 4, 3), 0.6), np.full((4, 4, 3), 0.5)) == pytest.approx(20.0)
    assert diagnostics.psnr(target, target) == math.inf
    assert math.isnan(diagnostics.psnr(pred, target, np.zeros((24, 32), bool)))
    with pytest.raises(InputError, match="shape"):
        diagnostics.psnr(pred[:3], target)


def test_psnr_table_and_preview_grid(tmp_path):
    rng = np.random.default_rng(1)
    targets = rng.uniform(size=(2, 3, 16, 16, 3))
    renders = np.clip(targets + rng.normal(0, 0.02, size=targets.shape), 0, 1)
    masks = rng.uniform(size=(2, 3, 16, 16)) > 0.3
    table = diagnostics.psnr_table(renders, targets, masks, view_names=["cam1", "cam2"])
    assert list(table.columns) == ["view", "frame", "psnr_db", "view_name"]
    assert len(table) == 6
    row = table[(table.view == 1) & (table.frame == 2)].iloc[0]
    assert row.view_name == "cam2"
    assert row.psnr_db == pytest.approx(diagnostics.psnr(renders[1, 2], targets[1, 2], masks[1, 2]))
    a = preview.preview_grid(renders, targets, ["cam1", "cam2"], tmp_path / "a.png", frame=1,
                             title="preview")
    b = preview.preview_grid(renders, targets, ["cam1", "cam2"], tmp_path / "b.png", frame=1,
                             title="preview")
    assert a.read_bytes() == b.read_bytes()
    png = cv2.imread(str(a))
    assert png is not None and png.shape[0] > png.shape[1] * 0.5
    with pytest.raises(InputError, match="frame 5"):
        preview.preview_grid(renders, targets, ["cam1", "cam2"], tmp_path / "c.png", frame=5)


def test_trajectories_data_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    T, N = 4, 50
    pos = rng.normal(size=(T, N, 3))
    data = diagnostics.trajectories_data(pos, rng.uniform(size=(N, 3)), rng.uniform(size=N),
                                         rng.uniform(0.1, 1.0, size=(T, N, 3)),
                                         np.arange(T) * 0.05)
    assert data["positions"].dtype == np.float32 and data["time_s"].dtype == np.float64
    path = write_artifact(tmp_path / "traj.h5", "trajectories", data,
                          attrs={"source_format": diagnostics.SOURCE_FORMAT})
    art = read_artifact(path, "trajectories")
    np.testing.assert_array_equal(art["positions"], pos.astype(np.float32))
    assert art.attrs["source_format"] == "vessel4d-4dgs"
    static = diagnostics.trajectories_data(pos, np.zeros((N, 3)), np.ones(N), np.ones((N, 3)),
                                           np.arange(T) * 1.0, valid=np.ones((T, N), bool))
    assert static["scales"].shape == (N, 3) and static["valid"].all()
    bad = dict(positions=pos, colors=np.zeros((N, 3)), opacity=np.ones(N), scales=np.ones((N, 3)),
               time_s=np.arange(T) * 1.0)
    for key, value, message in (("colors", np.full((N, 3), 1.5), "colors must lie"),
                                ("opacity", np.ones(N + 1), "opacity has shape"),
                                ("scales", np.zeros((N, 3)), "scales must be > 0"),
                                ("time_s", np.zeros(T), "strictly increasing"),
                                ("positions", np.full((T, N, 3), np.nan), "NaN")):
        with pytest.raises(InputError, match=message):
            diagnostics.trajectories_data(**{**bad, key: value})
