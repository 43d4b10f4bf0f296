"""Threshold segmentation, coverage report and the segment stage (masks.h5)."""

from __future__ import annotations

import csv
import time

import numpy as np
import pytest

from test_segment_helpers import (gt_arrays, iou, recording_images, synthetic_trial,
                                  write_frames)
from vessel4d.errors import InputError
from vessel4d.io import read_artifact
from vessel4d.segment import (UV_BENCHTOP, ThresholdParams, flag_flicker, occluder_mask,
                              segment_frames, threshold_mask, threshold_masks)
from vessel4d.segment.report import coverage_figure, plot_coverage


@pytest.fixture(scope="session")
def clean(tmp_path_factory):
    trial = synthetic_trial(tmp_path_factory.getbasetemp(), "clean")
    gt = gt_arrays(trial)
    frames = write_frames(trial / "frames.h5", recording_images(trial, gt["names"]),
                          gt["names"], gt["time_s"])
    return trial, gt, frames


@pytest.fixture(scope="session")
def benchtop(tmp_path_factory):
    trial = synthetic_trial(tmp_path_factory.getbasetemp(), "benchtop")
    gt = gt_arrays(trial)
    return trial, gt, recording_images(trial, gt["names"])


def _per_view_iou(masks, coverage):
    truth = coverage >= 128
    return [iou(masks[v], truth[v]) for v in range(len(masks))]


def test_threshold_masks_match_true_silhouettes_clean(clean, tmp_path):
    trial, gt, frames = clean
    out = segment_frames(frames, tmp_path / "masks.h5", progress=False)
    art = read_artifact(out, "masks")
    ious = _per_view_iou(art["masks"], gt["coverage"])
    print("clean per-view IoU:", np.round(ious, 4).tolist())
    assert min(ious) >= 0.95, ious
    # coverage is the mask fraction of the image, recomputed independently
    np.testing.assert_allclose(art["coverage"], art["masks"].mean(axis=(2, 3)), rtol=0, atol=1e-12)
    assert art.attrs["backend"] == "threshold"
    assert art.params["threshold"] == ThresholdParams().as_dict()
    assert list(art["view_names"]) == gt["names"]
    assert not art["flicker"].any()  # two smoothly deforming frames


def test_threshold_masks_match_true_silhouettes_benchtop(benchtop):
    _, gt, images = benchtop
    masks = np.array([[threshold_mask(img, **UV_BENCHTOP.mask_kwargs()) for img in view]
                      for view in images])
    ious = _per_view_iou(masks, gt["coverage"])
    print("benchtop per-view IoU:", np.round(ious, 4).tolist())
    assert min(ious) >= 0.85, ious
    # The default (black-background) parameters do not fit this footage: the
    # bright struts and background get segmented, so the preset is needed.
    naive = threshold_mask(images[0, 0])
    assert iou(naive, gt["coverage"][0, 0] >= 128) < 0.5


def _strut_coverage(gt, camera):
    """Ray-cast silhouette coverage (H, W) of the benchtop's struts alone in one camera."""
    from vessel4d.synthetic.cameras import Rig
    from vessel4d.synthetic.generate import _clutter
    from vessel4d.synthetic.render import render_mesh

    rig = Rig(gt["names"], gt["K"], gt["R"], gt["t"], gt["image_size"])
    struts, _ = _clutter(None)
    vertices, faces, offset = [], [], 0
    for v, f, _rgb in struts:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    result = render_mesh(rig, camera, np.concatenate(vertices), np.concatenate(faces),
                         shade_fn=lambda f, b: np.ones((len(f), 3)), supersample=3)
    return result.coverage


def test_occluder_mask_covers_the_struts_and_nothing_far_from_them(benchtop):
    import cv2

    _, gt, images = benchtop
    recalls = []
    for v in range(len(images)):
        strut = _strut_coverage(gt, v)
        reach = cv2.dilate((strut > 0).astype(np.uint8), cv2.getStructuringElement(
            cv2.MORPH_ELLIPSE, (2 * UV_BENCHTOP.occluder_dilate_px + 3,) * 2)).astype(bool)
        for image in images[v]:
            vessel = threshold_mask(image, **UV_BENCHTOP.mask_kwargs())
            occluded = occluder_mask(image, vessel, UV_BENCHTOP)
            assert not (occluded & vessel).any()
            # Every pixel mostly covered by a strut (and not claimed by the vessel in
            # front of it) is unknown; nothing is beyond the dilation of the struts.
            seen = (strut >= 0.5) & ~vessel
            if seen.sum() >= 20:
                recalls.append(float(occluded[seen].mean()))
            assert not (occluded & ~reach).any(), v
    print("occluder recall per image:", np.round(recalls, 3).tolist())
    assert len(recalls) >= len(images) and min(recalls) >= 0.9, recalls
    with pytest.raises(InputError, match="occluder_contrast"):
        occluder_mask(images[0, 0], vessel, ThresholdParams())
    # The one-pass pair is the two functions; without occluder_contrast, no occluder mask.
    both = threshold_masks(images[0, 0], UV_BENCHTOP)
    np.testing.assert_array_equal(both[0], threshold_mask(images[0, 0], **UV_BENCHTOP.mask_kwargs()))
    np.testing.assert_array_equal(both[1], occluder_mask(images[0, 0], both[0], UV_BENCHTOP))
    plain = ThresholdParams()
    vessel, none = threshold_masks(images[0, 0], plain)
    assert none is None
    np.testing.assert_array_equal(vessel, threshold_mask(images[0, 0], **plain.mask_kwargs()))


def test_segment_stage_writes_the_occluded_region_only_when_asked(benchtop, tmp_path):
    _, gt, images = benchtop
    frames = write_frames(tmp_path / "frames.h5", images[:2], gt["names"][:2], gt["time_s"])
    out = segment_frames(frames, tmp_path / "masks.h5", threshold_preset="uv-benchtop",
                         progress=False)
    art = read_artifact(out, "masks")
    assert art.params["threshold"]["occluder_contrast"] == UV_BENCHTOP.occluder_contrast
    for v in range(2):
        for t in range(images.shape[1]):
            vessel = threshold_mask(images[v, t], **UV_BENCHTOP.mask_kwargs())
            np.testing.assert_array_equal(art["masks"][v, t], vessel)
            np.testing.assert_array_equal(art["occluded"][v, t],
                                          occluder_mask(images[v, t], vessel, UV_BENCHTOP))
    assert art["occluded"].any()
    plain = segment_frames(frames, tmp_path / "plain.h5", threshold_preset="uv-benchtop",
                           threshold={"occluder_contrast": None}, progress=False)
    plain = read_artifact(plain, "masks")
    assert "occluded" not in plain
    np.testing.assert_array_equal(plain["masks"], art["masks"])
    with pytest.raises(InputError, match="occluder_contrast"):
        ThresholdParams(occluder_contrast=-1.0)
    with pytest.raises(InputError, match="occluder_dilate_px"):
        ThresholdParams(occluder_dilate_px=1.5)


def test_boundary_sits_at_half_coverage_on_an_analytic_edge():
    # A vertical edge at x = 19.5 + f covers pixel 20 (spanning [19.5, 20.5]) to the
    # fraction f: kept for f = 0.55, dropped for f = 0.45 (boundary at 50 %).
    h, w, level = 40, 40, 60.0
    x = np.arange(w)
    for f, expected_last in ((0.55, 20), (0.45, 19), (0.95, 20), (0.05, 19)):
        covered = np.clip(19.5 + f - (x - 0.5), 0, 1)  # fraction of pixel x left of the edge
        img = np.repeat((level * covered)[None, :, None], 3, axis=2).repeat(h, axis=0)
        mask = threshold_mask(np.rint(img).astype(np.uint8))
        cols = np.flatnonzero(mask.all(axis=0))
        assert cols.tolist() == list(range(expected_last + 1)), (f, cols)
        assert mask.sum() == h * (expected_last + 1)


def test_components_cleanup_and_empty_image():
    img = np.zeros((50, 50, 3), np.uint8)
    assert not threshold_mask(img).any()
    img[10:30, 10:14] = 100      # vessel piece, 80 px
    img[35:45, 30:33] = 100      # second piece (30 px >= 10 % of 80): kept
    img[2, 45] = 100             # isolated speck (1 px < 10 %): dropped
    mask = threshold_mask(img)
    assert mask[10:30, 10:14].all() and mask[35:45, 30:33].all() and not mask[2, 45]
    assert mask.sum() == 80 + 30
    only_largest = threshold_mask(img, min_component_fraction=1.0)
    assert only_largest.sum() == 80
    img[20, 20] = 0
    img[22, 12] = 0              # pinhole inside the first piece
    assert not threshold_mask(img)[22, 12]
    assert threshold_mask(img, close_radius_px=1)[22, 12]


def test_flicker_rule():
    t = np.arange(20)
    smooth = 0.02 + 0.004 * np.sin(t / 4.0)           # slow, 20 % swing over many frames
    planted = smooth.copy()
    planted[11] *= 0.6                                  # mask loses 40 % in one frame
    flags = flag_flicker(np.stack([smooth, planted]))
    assert not flags[0].any()
    assert flags[1].tolist() == [i in (11, 12) for i in t]   # the drop and the recovery
    # threshold boundary: a 20 % step is flagged at k = 0.15, not at k = 0.25
    step = np.array([[1.0, 1.0, 1.2, 1.2, 1.2]])
    assert flag_flicker(step, flicker_threshold=0.15)[0].tolist() == [0, 0, 1, 0, 0]
    assert not flag_flicker(step).any()
    with pytest.raises(InputError):
        flag_flicker(step, flicker_threshold=0)


def test_report_csv_figure_and_planted_flicker(clean, tmp_path):
    trial, gt, _ = clean
    images = recording_images(trial, gt["names"])[:2]
    images = np.concatenate([images, images[:, -1:]], axis=1)  # 3 frames
    images[1, 2] = 0                                          # view 1 loses its vessel
    frames = write_frames(tmp_path / "frames.h5", images, gt["names"][:2], np.arange(3) / 20.0)
    out = segment_frames(frames, tmp_path / "masks.h5", report_csv=tmp_path / "cov.csv",
                         progress=False)
    # The stage plots nothing; the figure is drawn from masks.h5.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cov.csv", "frames.h5", "masks.h5"]
    coverage_figure(out, tmp_path / "cov.png")
    art = read_artifact(out, "masks")
    assert art["flicker"].tolist() == [[False, False, False], [False, False, True]]
    rows = list(csv.DictReader(open(tmp_path / "cov.csv", newline="")))
    assert [r["view"] for r in rows] == [gt["names"][0]] * 3 + [gt["names"][1]] * 3
    assert [int(r["flicker"]) for r in rows] == [0, 0, 0, 0, 0, 1]
    np.testing.assert_allclose([float(r["coverage"]) for r in rows], art["coverage"].ravel(),
                               rtol=1e-7)
    np.testing.assert_allclose([float(r["time_s"]) for r in rows], [0, 0.05, 0.1] * 2)
    assert (tmp_path / "cov.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # ... the figure of the stage's in-memory report, flicker cross included.
    plot_coverage(tmp_path / "direct.png", gt["names"][:2], np.arange(3) / 20.0,
                  art["coverage"], art["flicker"], title="Mask coverage per view "
                                                         "(threshold backend)")
    assert (tmp_path / "cov.png").read_bytes() == (tmp_path / "direct.png").read_bytes()


def test_deterministic_bytes_and_params(clean, tmp_path):
    _, _, frames = clean
    a = segment_frames(frames, tmp_path / "a.h5", threshold={"rim_percentile": 2.0},
                       progress=False)
    b = segment_frames(frames, tmp_path / "b.h5", threshold=ThresholdParams(rim_percentile=2.0),
                       progress=False)
    assert a.read_bytes() == b.read_bytes()
    assert read_artifact(a, "masks").params["threshold"]["rim_percentile"] == 2.0


def test_bad_input_raises_and_leaves_no_artifact(clean, tmp_path):
    _, _, frames = clean
    out = tmp_path / "masks.h5"
    with pytest.raises(InputError, match="unknown threshold parameters"):
        segment_frames(frames, out, threshold={"treshold": 3}, progress=False)
    with pytest.raises(InputError, match="backend"):
        segment_frames(frames, out, backend="otsu", progress=False)
    with pytest.raises(InputError, match="checkpoint"):
        segment_frames(frames, out, backend="sam2", prompts="p.yaml", model_config="c.yaml",
                       progress=False)
    with pytest.raises(InputError, match="prompts"):
        segment_frames(frames, out, backend="sam2", checkpoint="x.pt", model_config="c.yaml",
                       progress=False)
    with pytest.raises(InputError, match="frames"):
        segment_frames(tmp_path / "missing.h5", out, progress=False)
    with pytest.raises(InputError, match="fraction"):
        ThresholdParams(fraction=0)
    with pytest.raises(InputError, match=r"\(H, W, 3\) uint8"):
        threshold_mask(np.zeros((5, 5), np.uint8))
    assert not out.exists() and not list(tmp_path.glob(".masks.h5.*"))


def test_sam2_is_not_imported_by_the_threshold_path():
    # A fresh interpreter: other tests of the session import torch themselves.
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from vessel4d.segment import threshold_mask\n"
            "image = np.zeros((16, 16, 3), np.uint8); image[4:12, 4:12] = 200\n"
            "assert threshold_mask(image).sum() == 64\n"
            "bad = [m for m in ('torch', 'sam2') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_threshold_speed(clean):
    trial, gt, _ = clean
    img = recording_images(trial, gt["names"][:1])[0, 0]
    start = time.perf_counter()
    for _ in range(20):
        threshold_mask(img)
    per_image = (time.perf_counter() - start) / 20
    print(f"threshold_mask: {per_image * 1e3:.2f} ms per 272 px image")
    assert per_image < 0.1
