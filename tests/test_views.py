"""Crop / resize / undistort to reconstruction-ready views (views.h5)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from test_segment_helpers import (gt_arrays, iou, recording_images, synthetic_trial,
                                  write_calibration, write_frames)
from vessel4d.errors import InputError
from vessel4d.io import read_artifact, write_artifact
from vessel4d.segment import segment_frames
from vessel4d.synthetic.cameras import paper_rig
from vessel4d.views import (adjust_intrinsics, camera_angle_x, crop_box, hidden_pixels,
                            prepare_views, project_points, resize_mask, resize_region)


@pytest.fixture(scope="session")
def trial(tmp_path_factory):
    root = synthetic_trial(tmp_path_factory.getbasetemp(), "clean")
    gt = gt_arrays(root)
    work = tmp_path_factory.mktemp("views")
    frames = write_frames(work / "frames.h5", recording_images(root, gt["names"]), gt["names"],
                          gt["time_s"])
    masks = segment_frames(frames, work / "masks.h5", progress=False)
    calib = write_calibration(work / "calibration.h5", gt["names"], gt["K"], gt["R"], gt["t"],
                              gt["image_size"])
    return gt, frames, masks, calib


def test_crop_box_centres_and_clips():
    assert crop_box((100.0, 60.0), 50, (272, 272)) == (76, 36, 50, 50)  # centre 100.5 ~ 100
    assert crop_box((100.2, 60.0), 51, (272, 272)) == (75, 35, 51, 51)  # centre 100 exactly
    assert crop_box((5.0, 270.0), 100, (272, 200)) == (0, 100, 100, 100)
    with pytest.raises(InputError, match="size_px"):
        crop_box((0, 0), 300, (272, 272))


def test_adjusted_intrinsics_reproject_exactly():
    rng = np.random.default_rng(3)
    K = np.array([[3200.0, 0.4, 679.5], [0.0, 3190.0, 681.25], [0.0, 0.0, 1.0]])
    R, _ = cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))
    t = np.array([2.0, -3.0, 250.0])
    points = rng.uniform(-30, 30, (200, 3))
    uv_full, _ = project_points(K, R, t, points)
    box = crop_box(project_points(K, R, t, np.zeros((1, 3)))[0][0], 1200, (1360, 1360))
    for out_px in (None, 300, 1200, 517):
        K2 = adjust_intrinsics(K, box, out_px)
        s = 1.0 if out_px is None else out_px / box[2]
        # independent mapping of the full-image projection: shift, then edge scaling
        expected = s * (uv_full - np.array(box[:2]) + 0.5) - 0.5
        got, _ = project_points(K2, R, t, points)
        np.testing.assert_allclose(got, expected, atol=1e-9)
    # field of view of the paper's 1200 px crop of a 3200 px focal length: 0.371 rad,
    # not the 0.418 rad the authors used; invariant under the resize
    full = paper_rig(scale=1.0).K[0]
    box = crop_box((679.5, 679.5), 1200, (1360, 1360))
    angle = camera_angle_x(adjust_intrinsics(full, box), 1200)
    assert angle == pytest.approx(2 * math.atan(1200 / 6400), abs=1e-12)
    assert angle == pytest.approx(0.3707, abs=1e-4)
    assert camera_angle_x(adjust_intrinsics(full, box, 300), 300) == pytest.approx(angle, abs=1e-12)


def test_resize_mask_area_rule_matches_block_mean():
    rng = np.random.default_rng(0)
    mask = rng.random((40, 40)) < 0.5
    block = mask.reshape(10, 4, 10, 4).mean(axis=(1, 3))
    np.testing.assert_array_equal(resize_mask(mask, 10), block >= 0.5)


def test_resize_region_any_rule_matches_block_any():
    rng = np.random.default_rng(1)
    region = rng.random((40, 40)) < 0.05
    block = region.reshape(10, 4, 10, 4).any(axis=(1, 3))
    np.testing.assert_array_equal(resize_region(region, 10), block)
    assert not resize_region(np.zeros((40, 40), bool), 10).any()
    # hidden_pixels: the same block-any at a new size, at the same size unchanged, and
    # never a vessel pixel.
    vessel = rng.random((10, 10)) < 0.3
    np.testing.assert_array_equal(hidden_pixels(region, vessel), block & ~vessel)
    np.testing.assert_array_equal(hidden_pixels(block, vessel), block & ~vessel)


def test_occluded_region_follows_the_crop_and_resize(trial, tmp_path):
    gt, frames, masks, calib = trial
    source = read_artifact(masks, "masks")
    rng = np.random.default_rng(2)
    occluded = rng.random(source["masks"].shape) < 0.02
    occluded[:, :, 100:110, :] = True           # a strut-like band across every view
    data = {name: source[name] for name in ("masks", "coverage", "flicker", "view_names",
                                            "time_s")}
    with_occluders = write_artifact(tmp_path / "masks.h5", "masks", {**data, "occluded": occluded},
                                    attrs={"backend": "threshold"})
    out = prepare_views(frames, with_occluders, calib, tmp_path / "views.h5", size_px=240,
                        resize_px=120, progress=False)
    art = read_artifact(out, "views")
    plain = read_artifact(prepare_views(frames, masks, calib, tmp_path / "plain.h5", size_px=240,
                                        resize_px=120, progress=False), "views")
    assert "occluded" not in plain
    np.testing.assert_array_equal(art["masks"], plain["masks"])
    np.testing.assert_array_equal(art["images"], plain["images"])
    for v in range(len(art["masks"])):
        x0, y0, w, h = art["crop_box"][v]
        crop = occluded[v, :, y0:y0 + h, x0:x0 + w]
        # Independent: 2 x 2 blocks of the crop, any pixel hidden; vessel pixels win.
        expected = crop.reshape(len(crop), 120, 2, 120, 2).any(axis=(2, 4)) & ~art["masks"][v]
        np.testing.assert_array_equal(art["occluded"][v], expected)
    assert art["occluded"].any()


def _inside_fraction(masks, K, R, t, surface, *, dilate_px=0):
    """Fraction of surface points whose nearest pixel is in the (dilated) mask."""
    inside, total = 0, 0
    for v in range(len(masks)):
        size = masks.shape[-1]
        for f in range(masks.shape[1]):
            uv, depth = project_points(K[v], R[v], t[v], surface[f])
            pix = np.rint(uv).astype(int)
            ok = (depth > 0) & (pix >= 0).all(1) & (pix < size).all(1)
            assert ok.mean() > 0.99  # the crop keeps the vessel
            m = masks[v, f].astype(np.uint8)
            if dilate_px:
                m = cv2.dilate(m, np.ones((2 * dilate_px + 1,) * 2, np.uint8))
            inside += m[pix[ok, 1], pix[ok, 0]].sum()
            total += len(uv)
    return inside / total


@pytest.mark.parametrize("resize_px", [None, 120])
def test_views_surface_points_land_in_masks(trial, tmp_path, resize_px):
    gt, frames, masks, calib = trial
    out = prepare_views(frames, masks, calib, tmp_path / "views.h5", size_px=240,
                        resize_px=resize_px, progress=False)
    art = read_artifact(out, "views")
    size = 240 if resize_px is None else resize_px
    assert art["images"].shape == (9, 2, size, size, 3)
    assert (art["image_size"] == size).all()
    args = (art["K"], art["R_cam_world"], art["t_cam_world"], gt["surface"])
    frac = _inside_fraction(art["masks"], *args)
    frac1 = _inside_fraction(art["masks"], *args, dilate_px=1)
    # Peer: the true silhouettes (coverage >= 50 %) with the true full-image cameras.
    # A tube's surface projects densest at its rims, so even they hold only ~90 %
    # of the surface points; within one pixel of the mask is the 99 % criterion.
    truth = _inside_fraction(gt["coverage"] >= 128, gt["K"], gt["R"], gt["t"], gt["surface"])
    print(f"resize_px={resize_px}: GT surface points in masks {100 * frac:.2f} %, within 1 px "
          f"{100 * frac1:.2f} % (true silhouettes, full image: {100 * truth:.2f} %)")
    assert frac1 >= 0.99
    assert abs(frac - truth) < 0.03
    # non-vessel pixels are black, vessel pixels keep the (resized) frame content
    assert not art["images"][~art["masks"]].any()
    assert art["images"][art["masks"]].mean() > 5
    # the crop is centred on the board origin's projection (unless clipped)
    for v in range(9):
        x0, y0, w, h = art["crop_box"][v]
        origin = project_points(gt["K"][v], gt["R"][v], gt["t"][v], np.zeros((1, 3)))[0][0]
        centre = np.array([x0 + (w - 1) / 2, y0 + (h - 1) / 2])
        clipped = x0 in (0, 272 - w) or y0 in (0, 272 - h)
        assert clipped or np.abs(centre - origin).max() <= 0.5
    assert art.attrs["undistorted"] is True or art.attrs["undistorted"] == 1


def test_full_resolution_calibration_is_rescaled_exactly(trial, tmp_path):
    gt, frames, masks, calib = trial
    ref = read_artifact(prepare_views(frames, masks, calib, tmp_path / "a.h5", size_px=240,
                                      progress=False), "views")
    full = paper_rig(scale=1.0)  # the same cameras at 1360 px: 272 px frames are 1/5
    calib_full = write_calibration(tmp_path / "calib_full.h5", gt["names"], full.K, gt["R"],
                                   gt["t"], full.image_size)
    art = read_artifact(prepare_views(frames, masks, calib_full, tmp_path / "b.h5",
                                      size_px=1200, progress=False), "views")
    np.testing.assert_allclose(art["K"], ref["K"], atol=1e-9)
    np.testing.assert_array_equal(art["crop_box"], ref["crop_box"])
    np.testing.assert_array_equal(art["images"], ref["images"])
    bad = full.image_size.copy()
    bad[3] = (1360, 1300)
    calib_bad = write_calibration(tmp_path / "calib_bad.h5", gt["names"], full.K, gt["R"],
                                  gt["t"], bad)
    with pytest.raises(InputError, match="cam4.*uniform"):
        prepare_views(frames, masks, calib_bad, tmp_path / "c.h5", size_px=1200, progress=False)
    assert not (tmp_path / "c.h5").exists()


def test_distortion_is_removed_before_cropping(trial, tmp_path):
    gt, frames, masks, _ = trial
    dist = np.tile([-3.0, 0.0, 0.0, 0.0, 0.0], (9, 1))  # ~1.5 px at the vessel
    K = gt["K"]
    frames_art = read_artifact(frames, "frames")
    masks_art = read_artifact(masks, "masks")
    # Distort the pinhole images: a distorted pixel shows the pinhole image at the
    # undistorted position of its ray.
    grid = np.stack(np.meshgrid(np.arange(272.0), np.arange(272.0)), -1).reshape(-1, 1, 2)
    dimg, dmask = frames_art["images"].copy(), masks_art["masks"].copy()
    for v in range(9):
        src = cv2.undistortPoints(grid, K[v], dist[v], P=K[v]).reshape(272, 272, 2)
        mx, my = src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)
        for t in range(2):
            dimg[v, t] = cv2.remap(frames_art["images"][v, t], mx, my, cv2.INTER_LINEAR)
            dmask[v, t] = cv2.remap(masks_art["masks"][v, t].astype(np.uint8), mx, my,
                                    cv2.INTER_NEAREST).astype(bool)
    dframes = write_frames(tmp_path / "dframes.h5", dimg, gt["names"], gt["time_s"])
    dmasks = write_artifact(tmp_path / "dmasks.h5", "masks", {
        "masks": dmask, "coverage": dmask.mean(axis=(2, 3)), "flicker": np.zeros((9, 2), bool),
        "view_names": gt["names"], "time_s": gt["time_s"]}, attrs={"backend": "threshold"})
    dcalib = write_calibration(tmp_path / "dcalib.h5", gt["names"], K, gt["R"], gt["t"],
                               gt["image_size"], dist=dist)
    ref = read_artifact(prepare_views(frames, masks, write_calibration(
        tmp_path / "c.h5", gt["names"], K, gt["R"], gt["t"], gt["image_size"]),
        tmp_path / "ref.h5", size_px=200, progress=False), "views")
    fixed = read_artifact(prepare_views(dframes, dmasks, dcalib, tmp_path / "fixed.h5",
                                        size_px=200, progress=False), "views")
    raw = read_artifact(prepare_views(dframes, dmasks, dcalib, tmp_path / "raw.h5",
                                      size_px=200, undistort=False, progress=False), "views")
    np.testing.assert_allclose(fixed["K"], ref["K"])
    fixed_iou = min(iou(fixed["masks"][v], ref["masks"][v]) for v in range(9))
    raw_iou = min(iou(raw["masks"][v], ref["masks"][v]) for v in range(9))
    print(f"undistorted vs pinhole mask IoU {fixed_iou:.3f}; left distorted {raw_iou:.3f}")
    assert fixed_iou > 0.85 and raw_iou < fixed_iou - 0.1
    assert fixed.attrs["undistorted"] and not raw.attrs["undistorted"]


def test_deterministic_and_input_errors(trial, tmp_path):
    gt, frames, masks, calib = trial
    a = prepare_views(frames, masks, calib, tmp_path / "a.h5", size_px=200, resize_px=64,
                      progress=False)
    b = prepare_views(frames, masks, calib, tmp_path / "b.h5", size_px=200, resize_px=64,
                      progress=False)
    assert a.read_bytes() == b.read_bytes()
    names = list(gt["names"])
    names[4] = "camX"
    calib_x = write_calibration(tmp_path / "cx.h5", names, gt["K"], gt["R"], gt["t"],
                                gt["image_size"])
    out = tmp_path / "views.h5"
    with pytest.raises(InputError, match="cam5"):
        prepare_views(frames, masks, calib_x, out, size_px=200, progress=False)
    with pytest.raises(InputError, match="size_px"):
        prepare_views(frames, masks, calib, out, size_px=1200, progress=False)
    other = segment_frames(write_frames(tmp_path / "f2.h5",
                                        read_artifact(frames, "frames")["images"][:3],
                                        gt["names"][:3], gt["time_s"]),
                           tmp_path / "m2.h5", progress=False)
    with pytest.raises(InputError, match="view_names"):
        prepare_views(frames, other, calib, out, size_px=200, progress=False)
    assert not out.exists() and not list(tmp_path.glob(".views.h5.*"))
