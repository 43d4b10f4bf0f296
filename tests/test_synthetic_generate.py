"""A whole synthetic trial: files, ground truth consistency with the renders, determinism."""

from __future__ import annotations

import dataclasses
import hashlib

import imageio.v3 as iio
import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from vessel4d.io import read_artifact
from vessel4d.io.regions import read_rois
from vessel4d.synthetic import cameras as cams
from vessel4d.synthetic.figures import recorded_views, synthetic_previews
from vessel4d.synthetic.generate import (LIGHT_OFF_FRACTION, SynthesisConfig,
                                         board_marker_geometry, synthesize)

# 4 x 4 rays per pixel: the anti-aliased coverage then resolves the thin (5-10 px)
# vessel's limbs finely enough for the projection test below.
SMALL = dict(n_frames=4, scale=0.2, n_surface_samples=20_000, supersample=4)


def _digests(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def pull_trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "pull"
    synthesize(out, SynthesisConfig(condition="pull", magnitude_mm=3.0, **SMALL), progress=False)
    return out


def _rig_from_gt(gt):
    return cams.Rig(names=tuple(gt["cameras/names"]), K=gt["cameras/K"],
                    R_cam_world=gt["cameras/R_cam_world"], t_cam_world=gt["cameras/t_cam_world"],
                    image_size=gt["cameras/image_size"])


def test_trial_layout(pull_trial):
    names = {p.name for p in pull_trial.iterdir()}
    # The generator plots nothing: the previews are drawn from these files.
    assert names == {"recording", "calibration", "rois.yaml", "gt.h5"}
    meta = yaml.safe_load((pull_trial / "recording" / "recording.yaml").read_text())
    assert meta["synthetic"] is True and meta["frames"] == 4 and len(meta["cameras"]) == 9
    first = iio.imread(pull_trial / "recording" / "cam1" / "000000.png")
    assert first.shape == (272, 272, 3)
    assert len(list((pull_trial / "calibration").glob("cam*.png"))) == 9
    # calibration stills at full resolution by default, like a real rig's
    assert iio.imread(pull_trial / "calibration" / "cam1.png").shape == (1360, 1360, 3)
    rois = read_rois(pull_trial / "rois.yaml")
    assert [r.name for r in rois] == ["R1", "R2", "R3", "R4", "R5"]
    gt = read_artifact(pull_trial / "gt.h5", "synthetic-gt")
    assert gt.attrs["condition"] == "pull" and gt.attrs["magnitude_mm"] == 3.0
    assert gt.attrs["synthetic"]


def test_previews_are_drawn_from_the_trial_files(pull_trial, tmp_path):
    synthetic_previews(pull_trial / "gt.h5", pull_trial / "recording", pull_trial / "rois.yaml",
                       tmp_path / "views.png", tmp_path / "deformation.png")
    for name in ("views.png", "deformation.png"):
        assert iio.imread(tmp_path / name).shape[0] > 300
    # The views shown are the last ground-truth frame as recorded.
    names = [f"cam{k}" for k in range(1, 10)]
    views = recorded_views(pull_trial / "recording", names, 3)
    for k, name in enumerate(names):
        np.testing.assert_array_equal(
            views[k], iio.imread(pull_trial / "recording" / name / "000003.png"))


def test_projected_surface_points_fill_the_silhouettes(pull_trial):
    gt = read_artifact(pull_trial / "gt.h5", "synthetic-gt")
    rig = _rig_from_gt(gt)
    for t in (0, 3):
        points = gt["surface/points"][t]
        for c in range(len(rig.names)):
            coverage = gt["silhouette_coverage"][c, t]
            mask = coverage >= 128
            uv, depth = cams.project(rig, c, points)
            assert (depth > 0).all()
            pix = np.rint(uv).astype(int)
            w, h = rig.image_size[c]
            inside_image = (pix[:, 0] >= 0) & (pix[:, 0] < w) & (pix[:, 1] >= 0) & (pix[:, 1] < h)
            assert inside_image.all()
            # inside the rendered silhouette: a pixel some of whose rays hit the vessel
            inside = coverage[pix[:, 1], pix[:, 0]] > 0
            assert inside.mean() >= 0.99, (c, t, inside.mean())
            # ... and every silhouette pixel is near a projected surface point
            vs, us = np.nonzero(mask)
            distance, _ = cKDTree(uv).query(np.column_stack([us, vs]))
            assert distance.max() < 1.0, (c, t, distance.max())


def test_beads_are_visible_and_move_with_the_surface(pull_trial):
    gt = read_artifact(pull_trial / "gt.h5", "synthetic-gt")
    beads, mesh = gt["beads/positions"], gt["mesh/vertices"]
    assert len(beads[0]) > 100
    # beads lie on the surface in every frame (they are material points of it)
    for t in (0, 3):
        d, _ = cKDTree(mesh[t]).query(beads[t])
        assert d.max() < 0.5
    image = iio.imread(pull_trial / "recording" / "cam7" / "000003.png").astype(float)
    red = (image[..., 0] > 60) & (image[..., 0] > 2.5 * image[..., 1])
    vessel = read_artifact(pull_trial / "gt.h5", "synthetic-gt")["silhouette_coverage"][6, 3] >= 128
    # bead pixels are red on the dark (R ~ 23) vessel, and only on the vessel
    assert red.sum() > 0.05 * vessel.sum()
    assert (red & ~vessel).sum() < 0.05 * red.sum()


def test_bulk_keeps_every_edge_length(tmp_path):
    out = tmp_path / "bulk"
    synthesize(out, SynthesisConfig(condition="bulk", magnitude_mm=14.0, n_frames=3,
                                    scale=0.1, n_surface_samples=2000, calibration_scale=None),
               progress=False)
    gt = read_artifact(out / "gt.h5", "synthetic-gt")
    v, e = gt["mesh/vertices"], gt["mesh/edges"]
    lengths = np.linalg.norm(v[:, e[:, 0]] - v[:, e[:, 1]], axis=-1)
    np.testing.assert_allclose(lengths[-1], lengths[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(v[-1] - v[0], np.broadcast_to([14.0, 0, 0], v[0].shape), atol=1e-9)


def test_same_seed_gives_identical_bytes(tmp_path):
    # low-res calibration renders: full-res ones take ~13 s and are tested above
    config = SynthesisConfig(condition="bench-terminus", n_frames=2, scale=0.1,
                             n_surface_samples=2000, layout="composite", calibration_scale=None,
                             lead_in_frames=2, sync_offsets_frames=(1, 0, 0, 0, 0, 0, 0, 0, 2))
    synthesize(tmp_path / "a", config, progress=False)
    synthesize(tmp_path / "b", config, progress=False)
    assert _digests(tmp_path / "a") == _digests(tmp_path / "b")
    gt = read_artifact(tmp_path / "a" / "gt.h5", "synthetic-gt")
    assert gt.attrs["variant"] == "benchtop"
    # The previews read each camera's last frame after the lead-in and its lag, from
    # the lossless composite exactly as from per-camera PNGs of the same trial.
    synthesize(tmp_path / "c", dataclasses.replace(config, layout="cameras"), progress=False)
    names = list(gt["cameras/names"])
    composite = recorded_views(tmp_path / "a" / "recording", names, 1)
    np.testing.assert_array_equal(composite,
                                  recorded_views(tmp_path / "c" / "recording", names, 1))
    np.testing.assert_array_equal(composite[8],
                                  iio.imread(tmp_path / "c" / "recording" / "cam9" / "000005.png"))
    for trial in ("a", "c"):
        out = tmp_path / trial
        synthetic_previews(out / "gt.h5", out / "recording", out / "rois.yaml",
                           out / "preview_views.png", out / "preview_deformation.png")
    for name in ("preview_views.png", "preview_deformation.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "c" / name).read_bytes()
    # benchtop-like: no black background
    import imageio_ffmpeg
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "a" / "recording" / "composite.mkv"))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
              for f in reader]
    assert len(frames) == 2 + 2 + 2          # lead-in + T + max lag
    # benchtop-like: no black background once every camera shows the lit scene (frame 4);
    # frame 0 is dark in every tile (light off)
    assert np.median(frames[4]) > 5 and np.median(frames[0]) <= 3


def test_board_marker_geometry_and_metadata(pull_trial):
    rgb, centre, radius = board_marker_geometry("blue")
    assert rgb == (0.15, 0.35, 1.0) and radius == 3.0
    np.testing.assert_allclose(centre, (-34.975, -27.23125), rtol=0, atol=1e-12)
    assert board_marker_geometry(None) is None
    meta = yaml.safe_load((pull_trial / "calibration" / "metadata.yaml").read_text())
    marker = meta["board"]["marker"]
    assert marker.pop("centre_mm") == pytest.approx([-34.975, -27.23125], abs=1e-12)
    assert marker == {"color": "blue", "rgb": [0.15, 0.35, 1.0], "radius_mm": 3.0,
                      "corner": "first"}
    assert meta["image_size_px"] == [1360, 1360] and meta["scale"] == 1.0
    # the dot is rendered where the full-res camera projects its centre, in every view
    rig = cams.paper_rig(scale=1.0)
    for c, name in enumerate(rig.names):
        image = iio.imread(pull_trial / "calibration" / f"{name}.png")
        uv, _ = cams.project(rig, c, np.array([[*centre, 0.0]]))
        u, v = np.rint(uv[0]).astype(int)
        np.testing.assert_array_equal(image[v - 2:v + 3, u - 2:u + 3],
                                      np.broadcast_to(np.rint(np.multiply(rgb, 255)), (5, 5, 3)))


@pytest.fixture(scope="module")
def sync_trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "sync"
    synthesize(out, SynthesisConfig(condition="pull", n_frames=3, scale=0.1, supersample=1,
                                    n_surface_samples=2000, calibration_scale=None,
                                    lead_in_frames=5, sync_offsets_frames=SYNC_OFFSETS),
               progress=False)
    return out


SYNC_OFFSETS = (0, 2, 1, 3, 0, 1, 2, 0, 1)


def test_planted_sync_event_timeline(sync_trial):
    meta = yaml.safe_load((sync_trial / "recording" / "recording.yaml").read_text())
    lead_in, lags, T = 5, np.array(SYNC_OFFSETS), 3
    n = lead_in + T + lags.max()
    assert meta["frames"] == n
    # light on at tau = -(5 // 2) = -2, i.e. recording frame 5 - 2 + d_c of camera c
    assert meta["synthetic_sync"] == {
        "lead_in_frames": 5, "offsets_frames": list(SYNC_OFFSETS), "light_on_tau": -2,
        "light_on_recording_frame": (3 + lags).tolist(),
        "gt_frame0_recording_frame": (5 + lags).tolist()}
    gt = read_artifact(sync_trial / "gt.h5", "synthetic-gt")
    assert gt["time_s"].shape == (T,) and gt["silhouette_coverage"].shape[1] == T
    for c, name in enumerate(meta["cameras"]):
        frames = np.stack([iio.imread(sync_trial / "recording" / name / f"{i:06d}.png")
                           for i in range(n)])
        tau = np.arange(n) - lead_in - lags[c]
        first = frames[lead_in + lags[c]]                    # GT frame 0
        for i in range(n):
            if tau[i] < -2:       # light off: the rest scene at 3 % (clean: no noise)
                np.testing.assert_array_equal(
                    frames[i], np.rint(first * LIGHT_OFF_FRACTION).astype(np.uint8))
            elif tau[i] <= 0:     # light on, rest pose
                np.testing.assert_array_equal(frames[i], first)
            elif tau[i] >= T - 1:  # the last GT frame is held
                np.testing.assert_array_equal(frames[i], frames[lead_in + lags[c] + T - 1])
        # the GT frames themselves move (the pull deforms the vessel)
        assert not np.array_equal(frames[lead_in + lags[c] + T - 1], first)


def test_plain_trial_has_no_sync_block(pull_trial):
    meta = yaml.safe_load((pull_trial / "recording" / "recording.yaml").read_text())
    assert "synthetic_sync" not in meta and meta["frames"] == 4


def test_bad_sync_options_are_rejected():
    with pytest.raises(ValueError, match="sync_offsets_frames"):
        SynthesisConfig(sync_offsets_frames=(0, 1)).resolved()
    with pytest.raises(ValueError, match="sync_offsets_frames"):
        SynthesisConfig(sync_offsets_frames=(0,) * 8 + (-1,)).resolved()
    with pytest.raises(ValueError, match="lead_in_frames"):
        SynthesisConfig(lead_in_frames=-1).resolved()
    with pytest.raises(ValueError, match="board_marker"):
        SynthesisConfig(board_marker="ultraviolet").resolved()
