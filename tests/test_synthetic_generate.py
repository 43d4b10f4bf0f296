"""A whole synthetic trial: files, ground truth consistency with the renders, determinism."""

from __future__ import annotations

import hashlib

import imageio.v3 as iio
import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from vessel4d.io import read_artifact
from vessel4d.io.regions import read_rois
from vessel4d.synthetic import cameras as cams
from vessel4d.synthetic.generate import SynthesisConfig, synthesize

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
    assert {"recording", "calibration", "rois.yaml", "gt.h5", "preview_views.png",
            "preview_deformation.png"} <= names
    meta = yaml.safe_load((pull_trial / "recording" / "recording.yaml").read_text())
    assert meta["synthetic"] is True and meta["frames"] == 4 and len(meta["cameras"]) == 9
    first = iio.imread(pull_trial / "recording" / "cam1" / "000000.png")
    assert first.shape == (272, 272, 3)
    assert len(list((pull_trial / "calibration").glob("cam*.png"))) == 9
    rois = read_rois(pull_trial / "rois.yaml")
    assert [r.name for r in rois] == ["R1", "R2", "R3", "R4", "R5"]
    gt = read_artifact(pull_trial / "gt.h5", "synthetic-gt")
    assert gt.attrs["condition"] == "pull" and gt.attrs["magnitude_mm"] == 3.0
    assert gt.attrs["synthetic"]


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
                                    scale=0.1, n_surface_samples=2000), progress=False)
    gt = read_artifact(out / "gt.h5", "synthetic-gt")
    v, e = gt["mesh/vertices"], gt["mesh/edges"]
    lengths = np.linalg.norm(v[:, e[:, 0]] - v[:, e[:, 1]], axis=-1)
    np.testing.assert_allclose(lengths[-1], lengths[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(v[-1] - v[0], np.broadcast_to([14.0, 0, 0], v[0].shape), atol=1e-9)


def test_same_seed_gives_identical_bytes(tmp_path):
    config = SynthesisConfig(condition="bench-terminus", n_frames=2, scale=0.1,
                             n_surface_samples=2000, layout="composite")
    synthesize(tmp_path / "a", config, progress=False)
    synthesize(tmp_path / "b", config, progress=False)
    assert _digests(tmp_path / "a") == _digests(tmp_path / "b")
    gt = read_artifact(tmp_path / "a" / "gt.h5", "synthetic-gt")
    assert gt.attrs["variant"] == "benchtop"
    # benchtop-like: no black background
    import imageio_ffmpeg
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "a" / "recording" / "composite.mkv"))
    meta = next(reader)
    frame = np.frombuffer(next(reader), np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
    assert np.median(frame) > 5
