"""Recordings on disk: per-camera folders and the lossless composite video."""

from __future__ import annotations

import hashlib

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest
import yaml

from vessel4d.errors import InputError
from vessel4d.io.recording import (RecordingWriter, composite_grid, read_recording_metadata,
                                   tile_views)


def _frames(n_frames=3, n_cams=9, h=24, w=32, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n_frames, n_cams, h, w, 3), dtype=np.uint8)


def test_grid_and_tiling():
    assert composite_grid(9) == (3, 3) and composite_grid(4) == (2, 2) and composite_grid(5) == (2, 3)
    views = _frames(1)[0]
    canvas = tile_views(views)
    assert canvas.shape == (72, 96, 3)
    np.testing.assert_array_equal(canvas[24:48, 64:96], views[5])  # row 1, column 2


def test_camera_folders_round_trip(tmp_path):
    frames = _frames()
    names = [f"cam{k + 1}" for k in range(9)]
    with RecordingWriter(tmp_path / "rec", names, fps=20, extra={"synthetic": True}) as rec:
        for views in frames:
            rec.add_frame(views)
    meta = yaml.safe_load((tmp_path / "rec" / "recording.yaml").read_text())
    assert meta["layout"] == "cameras" and meta["frames"] == 3 and meta["fps"] == 20.0
    assert meta["cameras"] == names and meta["view_size_px"] == [32, 24] and meta["synthetic"]
    np.testing.assert_array_equal(iio.imread(tmp_path / "rec" / "cam4" / "000002.png"), frames[2, 3])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]


def test_composite_video_is_lossless_and_deterministic(tmp_path):
    frames = _frames(n_frames=4)
    names = [f"cam{k + 1}" for k in range(9)]
    for name in ("a", "b"):
        with RecordingWriter(tmp_path / name, names, fps=20, layout="composite") as rec:
            for views in frames:
                rec.add_frame(views)
    video_a = (tmp_path / "a" / "composite.mkv").read_bytes()
    assert hashlib.sha256(video_a).digest() == \
        hashlib.sha256((tmp_path / "b" / "composite.mkv").read_bytes()).digest()
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "a" / "composite.mkv"), pix_fmt="rgb24")
    meta = next(reader)
    decoded = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for f in reader]
    assert len(decoded) == 4
    for t in range(4):
        np.testing.assert_array_equal(decoded[t], tile_views(frames[t]))


def test_failure_leaves_no_folder(tmp_path):
    names = ["cam1", "cam2"]
    with pytest.raises(ValueError):
        with RecordingWriter(tmp_path / "rec", names, fps=20) as rec:
            rec.add_frame(_frames(n_cams=2)[0])
            rec.add_frame(np.zeros((2, 5, 5, 3), dtype=np.uint8))  # size changes: error
    assert list(tmp_path.iterdir()) == []


def test_read_recording_metadata(tmp_path):
    names = [f"cam{k + 1}" for k in range(5)]
    with RecordingWriter(tmp_path / "rec", names, fps=25, layout="composite") as rec:
        rec.add_frame(_frames(1, n_cams=5)[0])
    meta = read_recording_metadata(tmp_path / "rec")
    assert meta["layout"] == "composite" and meta["fps"] == 25.0 and meta["cameras"] == names
    assert meta["composite"]["grid"] == [2, 3] and meta["view_size_px"] == [32, 24]
    path = tmp_path / "rec" / "recording.yaml"
    for field, value, match in (("fps", 0, "'fps'"), ("layout", "tiles", "'layout'"),
                                ("cameras", ["a", "a"], "'cameras'"),
                                ("composite", {"file": "x.mkv", "grid": [1, 2]}, "composite.grid"),
                                ("format", "other", "'format'")):
        broken = dict(meta, **{field: value})
        path.write_text(yaml.safe_dump(broken))
        with pytest.raises(InputError, match=match):
            read_recording_metadata(tmp_path / "rec")
    with pytest.raises(InputError, match="not found"):
        read_recording_metadata(tmp_path)
