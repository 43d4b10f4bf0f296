"""The ingest stage end to end: composite split, planted sync recovery, trim, errors, bytes."""

from __future__ import annotations

import hashlib
import logging

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest
import yaml

from vessel4d.errors import InputError
from vessel4d.ingest import ingest_recording
from vessel4d.io import read_artifact
from vessel4d.io.recording import RecordingWriter, tile_views
from vessel4d.synthetic.generate import SynthesisConfig, synthesize

# Tiny trials: 136 px views, one ray per pixel, low-res calibration.
TINY = dict(n_frames=3, scale=0.1, n_surface_samples=2000, supersample=1,
            calibration_scale=None, board_marker=None)
LEAD_IN = 8
OFFSETS = (0, 2, 1, 3, 0, 1, 2, 0, 1)
NAMES = [f"cam{k + 1}" for k in range(9)]


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    """Planted-sync trials (clean per-camera PNGs, benchtop composite) and their L = 0 twins."""
    root = tmp_path_factory.mktemp("ingest_trials")
    specs = {
        "clean_sync": dict(condition="pull", layout="cameras", lead_in_frames=LEAD_IN,
                           sync_offsets_frames=OFFSETS),
        "clean_ref": dict(condition="pull", layout="cameras"),
        "bench_sync": dict(condition="bench-terminus", layout="composite",
                           lead_in_frames=LEAD_IN, sync_offsets_frames=OFFSETS),
        "bench_ref": dict(condition="bench-terminus", layout="cameras"),
    }
    for name, spec in specs.items():
        synthesize(root / name, SynthesisConfig(**TINY, **spec), progress=False)
    return root


def _random_frames(n_frames=6, n_cams=9, h=16, w=20, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n_frames, n_cams, h, w, 3), np.uint8)


def _write_recording(root, frames, layout, names=None, fps=10.0):
    names = names or [f"cam{k + 1}" for k in range(frames.shape[1])]
    with RecordingWriter(root, names, fps=fps, layout=layout) as rec:
        for views in frames:
            rec.add_frame(views)
    return root


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("trial, reference", [("clean_sync", "clean_ref"),
                                              ("bench_sync", "bench_ref")])
def test_planted_sync_is_recovered_and_gives_the_gt_frames(trials, tmp_path, trial, reference,
                                                           caplog):
    meta = yaml.safe_load((trials / trial / "recording" / "recording.yaml").read_text())
    truth = meta["synthetic_sync"]
    assert truth["offsets_frames"] == list(OFFSETS) and truth["lead_in_frames"] == LEAD_IN
    with caplog.at_level(logging.INFO, logger="vessel4d"):
        out = ingest_recording(trials / trial / "recording", tmp_path / "frames.h5",
                               start_s=LEAD_IN / 20.0, progress=False)
    assert "shortened" in caplog.text
    ref = ingest_recording(trials / reference / "recording", tmp_path / "ref.h5", sync=False,
                           progress=False)
    got, want = read_artifact(out, "frames"), read_artifact(ref, "frames")
    np.testing.assert_array_equal(got["sync/offset_frames"], OFFSETS)
    np.testing.assert_array_equal(got["sync/event_frame"], truth["light_on_recording_frame"])
    # exactly the T ground-truth frames, pixel for pixel
    assert got["images"].shape == (9, 3, 136, 136, 3)
    np.testing.assert_array_equal(got["images"], want["images"])
    np.testing.assert_array_equal(got["source_frame"],
                                  LEAD_IN + np.asarray(OFFSETS)[:, None] + np.arange(3))
    np.testing.assert_allclose(got["time_s"], [0.0, 0.05, 0.1])
    n_recorded = LEAD_IN + 3 + max(OFFSETS)
    assert got["sync/brightness"].shape == (9, n_recorded)
    assert got.attrs == {"source_layout": "composite" if trial == "bench_sync" else "images",
                         "fps": 20.0, "source_fps": 20.0, "synced": True}
    assert list(got["view_names"]) == NAMES
    assert got.params["reference_camera"] == "cam1"
    # without sync the lagging views are misaligned: the check above is not vacuous
    unsynced = read_artifact(ingest_recording(trials / trial / "recording", tmp_path / "u.h5",
                                              start_s=LEAD_IN / 20.0, sync=False, progress=False),
                             "frames")
    assert unsynced["images"].shape[1] == 3 + max(OFFSETS)      # to the end of the stream
    assert not np.array_equal(unsynced["images"][1, :3], want["images"][1])
    np.testing.assert_array_equal(unsynced["images"][0, :3], want["images"][0])


def test_reference_camera_changes_the_clock(trials, tmp_path):
    out = ingest_recording(trials / "clean_sync" / "recording", tmp_path / "f.h5",
                           reference_camera="cam4", start_s=(LEAD_IN + 3) / 20.0, progress=False)
    got = read_artifact(out, "frames")
    np.testing.assert_array_equal(got["sync/offset_frames"], np.asarray(OFFSETS) - 3)
    want = read_artifact(ingest_recording(trials / "clean_ref" / "recording", tmp_path / "r.h5",
                                          sync=False, progress=False), "frames")
    np.testing.assert_array_equal(got["images"], want["images"])


def test_composite_split_is_exact_and_matches_camera_folders(tmp_path):
    frames = _random_frames()
    comp = _write_recording(tmp_path / "comp", frames, "composite")
    cams = _write_recording(tmp_path / "cams", frames, "cameras")
    a = read_artifact(ingest_recording(comp, tmp_path / "a.h5", sync=False, progress=False),
                      "frames")
    b = read_artifact(ingest_recording(cams, tmp_path / "b.h5", sync=False, progress=False),
                      "frames")
    expected = frames.transpose(1, 0, 2, 3, 4)
    np.testing.assert_array_equal(a["images"], expected)
    np.testing.assert_array_equal(b["images"], expected)
    assert a.attrs["source_layout"] == "composite" and b.attrs["source_layout"] == "images"
    assert "sync/brightness" not in a and (a["sync/event_frame"] == -1).all()
    assert not a.attrs["synced"]


def test_bare_composite_video_with_grid_tile_size_and_names(tmp_path):
    # five cameras on a 2 x 3 grid: the sixth cell is black padding
    frames = _random_frames(n_frames=4, n_cams=5, h=12, w=14, seed=3)
    rec = _write_recording(tmp_path / "rec", frames, "composite")
    video = rec / "composite.mkv"
    names = ["a", "b", "c", "d", "e"]
    out = ingest_recording(video, tmp_path / "f.h5", cameras=names, grid=(2, 3), tile_px=(14, 12),
                           fps=10.0, sync=False, progress=False)
    got = read_artifact(out, "frames")
    assert list(got["view_names"]) == names
    np.testing.assert_array_equal(got["images"], frames.transpose(1, 0, 2, 3, 4))
    # a plain numpy-tiled canvas decodes to the same tiles
    reader = imageio_ffmpeg.read_frames(str(video), pix_fmt="rgb24")
    size = next(reader)["size"]
    first = np.frombuffer(next(reader), np.uint8).reshape(size[1], size[0], 3)
    np.testing.assert_array_equal(first, tile_views(frames[0]))
    default = read_artifact(ingest_recording(video, tmp_path / "g.h5", grid=(2, 3), sync=False,
                                             progress=False), "frames")
    assert list(default["view_names"]) == [f"cam{k}" for k in range(1, 7)]
    np.testing.assert_array_equal(default["images"][:5], got["images"])
    assert (default["images"][5] == 0).all()


def test_mapping_of_image_folders_and_videos_with_trim_and_stride(tmp_path):
    frames = _random_frames(n_frames=12, n_cams=2, seed=4)
    folders, videos = {}, {}
    for c, name in enumerate(["left", "right"]):
        folders[name] = tmp_path / name
        folders[name].mkdir()
        for t in range(12):
            iio.imwrite(folders[name] / f"{t:04d}.png", frames[t, c])
        # one lossless video per camera, as a capture tool might write them
        videos[name] = _write_recording(tmp_path / f"v_{name}", frames[:, c:c + 1],
                                        "composite") / "composite.mkv"
    for source, layout in ((folders, "images"), (videos, "videos")):
        out = ingest_recording(source, tmp_path / f"{layout}.h5", fps=10.0, start_s=0.2,
                               end_s=1.0, stride=3, sync=False, progress=False, layout=layout)
        got = read_artifact(out, "frames")
        np.testing.assert_array_equal(got["source_frame"], [[2, 5, 8], [2, 5, 8]])
        np.testing.assert_allclose(got["time_s"], [0.0, 0.3, 0.6])
        assert got.attrs["fps"] == pytest.approx(10 / 3) and got.attrs["source_layout"] == layout
        np.testing.assert_array_equal(got["images"], frames[[2, 5, 8]].transpose(1, 0, 2, 3, 4))
    # camera subset and order
    got = read_artifact(ingest_recording(folders, tmp_path / "s.h5", cameras=["right"], fps=10.0,
                                         target_total_frames=4, sync=False, progress=False),
                        "frames")
    assert list(got["view_names"]) == ["right"]
    np.testing.assert_array_equal(got["source_frame"], [[0, 3, 6, 9]])   # stride ceil(12/4)


def test_identical_runs_give_identical_bytes(trials, tmp_path):
    src = trials / "bench_sync" / "recording"
    a = ingest_recording(src, tmp_path / "a.h5", start_s=0.2, progress=False)
    b = ingest_recording(src, tmp_path / "sub" / "b.h5", start_s=0.2, progress=False)
    assert _sha(a) == _sha(b)


def test_bad_inputs_raise_and_leave_no_file(tmp_path):
    frames = _random_frames(n_frames=20)
    rec = _write_recording(tmp_path / "rec", frames, "composite")
    out = tmp_path / "out" / "frames.h5"
    cases = [
        (dict(source=tmp_path / "missing"), "not found"),
        (dict(source=rec / "composite.mkv", tile_px=25), "tile_px"),
        (dict(source=rec / "composite.mkv", grid=(7, 7)), "does not divide"),
        (dict(source=rec, cameras=["cam1", "cam12"]), "cam12"),
        (dict(source=rec, start_s=5.0), "no frame left"),
        (dict(source=rec, stride=2, target_frames=3), "exclusive"),
        (dict(source=rec, reference_camera="cam0"), "reference_camera"),
        (dict(source=rec, layout="images"), "layout"),
        (dict(source=rec, target_total_frames=5), "target_total_frames"),
        # random frames hold no light event
        (dict(source=rec), "camera 'cam1'"),
    ]
    for kwargs, match in cases:
        kwargs.setdefault("sync", match == "camera 'cam1'")
        with pytest.raises(InputError, match=match):
            ingest_recording(kwargs.pop("source"), out, progress=False, **kwargs)
        assert not out.exists() and not list(tmp_path.glob("out/*"))
    folder = tmp_path / "imgs"
    folder.mkdir()
    iio.imwrite(folder / "0.png", frames[0, 0])
    with pytest.raises(InputError, match="fps"):
        ingest_recording({"cam1": folder}, out, sync=False, progress=False)
    with pytest.raises(InputError, match="recording.yaml"):
        ingest_recording(folder, out, sync=False, progress=False)


def test_sync_failure_zero_keeps_going(tmp_path):
    # random frames: cam2's trace has no event; cam1 gets a planted step
    frames = _random_frames(n_frames=16, n_cams=2, seed=7)
    frames[:3, 0] //= 8
    rec = _write_recording(tmp_path / "rec", frames, "cameras")
    got = read_artifact(ingest_recording(rec, tmp_path / "f.h5", sync_failure="zero",
                                         progress=False), "frames")
    assert not got.attrs["synced"]
    np.testing.assert_array_equal(got["sync/event_frame"], [3, -1])
    np.testing.assert_array_equal(got["sync/offset_frames"], [0, 0])
    assert got["images"].shape[1] == 16


def test_sync_survives_a_lossy_composite_and_a_search_window(tmp_path):
    # An OBS-like lossy (yuv420p H.264) composite: nine textured, noisy views whose
    # light comes on at frame 10 + d_c, with a gradient of uneven lighting in each view.
    rng = np.random.default_rng(11)
    lags = np.array([0, 2, 1, 3, 0, 1, 2, 0, 1])
    h, w, n = 24, 32, 40
    texture = rng.uniform(60, 200, (9, h, w, 3)) * np.linspace(0.4, 1.0, w)[None, None, :, None]
    frames = np.empty((n, 9, h, w, 3), np.uint8)
    for i in range(n):
        light = np.where(i >= 10 + lags, 1.0, 0.35)[:, None, None, None]
        frames[i] = np.clip(texture * light + rng.normal(0, 3, texture.shape), 0, 255)
    rec = tmp_path / "rec"
    with RecordingWriter(rec, NAMES, fps=20, layout="composite", lossless=False) as writer:
        for views in frames:
            writer.add_frame(views)
    got = read_artifact(ingest_recording(rec, tmp_path / "f.h5", sync_window_s=1.5,
                                         start_s=0.5, progress=False), "frames")
    np.testing.assert_array_equal(got["sync/offset_frames"], lags)
    np.testing.assert_array_equal(got["sync/event_frame"], 10 + lags)
    assert got["sync/brightness"].shape == (9, 30)            # 1.5 s at 20 fps
    np.testing.assert_array_equal(got["source_frame"][:, 0], 10 + lags)
    assert got["images"].shape == (9, n - 10 - 3, h, w, 3)     # cam4 lags 3: range shortened
    # lossy (chroma-subsampled random texture): pixels differ, tile means barely
    stored, sent = got["images"][:, 0].astype(float), frames[10 + lags, np.arange(9)]
    assert not np.array_equal(stored, sent)
    np.testing.assert_allclose(stored.mean(axis=(1, 2, 3)), sent.mean(axis=(1, 2, 3)), atol=2.0)


# ------------------------------------------------- recordings laid out by a lab


def _distinct_views(n_frames, h, w, seed=0):
    """Nine views that differ in colour and texture, so a wrong tile cannot pass."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
    frames = np.empty((n_frames, 9, h, w, 3), np.uint8)
    for c in range(9):
        # Smooth patterns (what a lossy codec keeps), each view with its own phases.
        base = np.stack([np.sin(2 * np.pi * xx + c), np.cos(2 * np.pi * yy + 0.7 * c),
                         np.sin(np.pi * (xx + yy) + 1.3 * c)], axis=-1)
        for t in range(n_frames):
            frames[t, c] = np.clip(128 + 90 * base + rng.normal(0, 2, base.shape), 0, 255)
    return frames


def test_lossy_obs_composite_ingests_with_the_right_tiles(tmp_path):
    # As OBS records it: one lossy yuv420p H.264 video of the 3 x 3 tiled views.
    frames = _distinct_views(5, 96, 96, seed=1)
    rec = tmp_path / "obs"
    with RecordingWriter(rec, NAMES, fps=20, layout="composite", lossless=False) as writer:
        for views in frames:
            writer.add_frame(views)
    video = rec / "composite.mkv"
    import subprocess
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(video)],
                           capture_output=True, text=True).stderr
    assert "yuv420p" in probe and "h264" in probe
    got = read_artifact(ingest_recording(video, tmp_path / "f.h5", sync=False, progress=False),
                        "frames")
    assert list(got["view_names"]) == NAMES and got["images"].shape == (9, 5, 96, 96, 3)
    stored = got["images"].astype(float)
    sent = frames.transpose(1, 0, 2, 3, 4).astype(float)
    err = np.abs(stored[:, None] - sent[None, :]).mean(axis=(2, 3, 4, 5))  # (9, 9)
    # Each stored view is its own tile (lossy: a few grey levels off) and far from the
    # others.
    assert np.all(np.diag(err) < 4.0), np.diag(err)  # measured 2.7-2.8
    off = err + np.diag(np.full(9, np.inf))
    assert np.all(off.min(axis=1) > 10 * np.diag(err)), err


def test_plain_folder_of_camera_image_folders_needs_no_recording_yaml(tmp_path):
    frames = _random_frames(n_frames=12, n_cams=3, seed=5)
    names = ["cam1", "cam2", "cam10"]  # natural order, not cam1, cam10, cam2
    plain = tmp_path / "plain"
    for c, name in enumerate(names):
        (plain / name).mkdir(parents=True)
        for t in range(12):  # unpadded frame numbers: 9.png before 10.png
            iio.imwrite(plain / name / f"frame{t}.png", frames[t, c])
    (plain / "notes.txt").write_text("rig log\n")  # other files are ignored
    out = tmp_path / "f.h5"
    with pytest.raises(InputError, match="trial sheet column 'fps'"):
        ingest_recording(plain, out, sync=False, progress=False)
    assert not out.exists()
    got = read_artifact(ingest_recording(plain, out, fps=10.0, sync=False, progress=False),
                        "frames")
    assert list(got["view_names"]) == names and got.attrs["source_layout"] == "images"
    np.testing.assert_array_equal(got["images"], frames.transpose(1, 0, 2, 3, 4))
    # The same frames with our recording.yaml layout give the same artifact content.
    ours = read_artifact(ingest_recording(_write_recording(tmp_path / "ours", frames, "cameras",
                                                           names=names),
                                          tmp_path / "g.h5", sync=False, progress=False),
                         "frames")
    np.testing.assert_array_equal(ours["images"], got["images"])
    np.testing.assert_allclose(ours["time_s"], got["time_s"])


def test_plain_folder_of_camera_videos_and_of_one_composite(tmp_path):
    frames = _random_frames(n_frames=8, n_cams=2, seed=6)
    plain = tmp_path / "videos"
    plain.mkdir()
    for c, name in enumerate(["right", "left"]):
        one = _write_recording(tmp_path / f"v{c}", frames[:, c:c + 1], "composite", fps=25.0)
        (one / "composite.mkv").rename(plain / f"{name}.mkv")
    got = read_artifact(ingest_recording(plain, tmp_path / "a.h5", sync=False, progress=False),
                        "frames")
    assert list(got["view_names"]) == ["left", "right"] and got.attrs["fps"] == 25.0
    np.testing.assert_array_equal(got["images"], frames[:, ::-1].transpose(1, 0, 2, 3, 4))
    # A folder with one video is a composite (grid from the ingest options).
    nine = _random_frames(n_frames=3, seed=7)
    comp = tmp_path / "comp"
    comp.mkdir()
    (_write_recording(tmp_path / "c", nine, "composite") / "composite.mkv").rename(
        comp / "2026-12-01 10-00-00.mkv")
    got = read_artifact(ingest_recording(comp, tmp_path / "b.h5", sync=False, progress=False),
                        "frames")
    assert got.attrs["source_layout"] == "composite" and list(got["view_names"]) == NAMES
    np.testing.assert_array_equal(got["images"], nine.transpose(1, 0, 2, 3, 4))
    # Image folders and videos together are not one recording.
    (plain / "cam3").mkdir()
    iio.imwrite(plain / "cam3" / "0.png", frames[0, 0])
    with pytest.raises(InputError, match="both image folders"):
        ingest_recording(plain, tmp_path / "c.h5", sync=False, progress=False)


def test_no_light_event_names_the_option_that_skips_sync(tmp_path):
    rec = _write_recording(tmp_path / "rec", _random_frames(n_frames=12), "cameras")
    with pytest.raises(InputError) as info:
        ingest_recording(rec, tmp_path / "f.h5", progress=False)
    assert "ingest: sync: false" in str(info.value) and "--no-sync" in str(info.value)
