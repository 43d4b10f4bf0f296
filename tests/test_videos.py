"""Tests of vessel4d.videos: the MP4 decodes to the frames written, and is deterministic."""

from __future__ import annotations

import imageio_ffmpeg
import numpy as np
import pytest

from graphs import ring_grid_edges
from vessel4d.videos import write_graph_video

SIZE = (320, 240)
T = 6


def moving_tube(n_frames=T, n_rings=6, per_ring=8):
    """A tube along x whose middle bends in +y over time; returns points, edges, |u|."""
    theta = 2 * np.pi * np.arange(per_ring) / per_ring
    rest = np.array([(6.0 * r, 3 * np.cos(t), 3 * np.sin(t))
                     for r in range(n_rings) for t in theta])
    bump = np.exp(-((rest[:, 0] - 15.0) / 8.0) ** 2)
    points = np.stack([rest + np.outer(bump, [0.0, 2.0 * t, 0.0]) for t in range(n_frames)])
    u = np.linalg.norm(points - points[0], axis=2)
    return points, ring_grid_edges(n_rings, per_ring), u


def read_frames(path, size):
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = size
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in gen]
    return meta, frames


@pytest.mark.parametrize("kind", ["vertex", "edge"])
def test_video_decodes_to_t_moving_frames_and_is_deterministic(tmp_path, kind):
    points, edges, u = moving_tube()
    values = u if kind == "vertex" else u[:, edges].mean(axis=2)
    a, b = tmp_path / "a.mp4", tmp_path / "b.mp4"
    for p in (a, b):
        write_graph_video(points, edges, values, p, quantity="|u|", unit="mm", vmax=10.0,
                          time_s=0.1 * np.arange(T), title="pull", size_px=SIZE)
    assert a.read_bytes() == b.read_bytes()
    meta, frames = read_frames(a, SIZE)
    assert tuple(meta["size"]) == SIZE
    assert len(frames) == T
    for t in range(1, T):
        diff = np.abs(frames[t].astype(int) - frames[t - 1].astype(int))
        assert (diff > 40).sum() > 50, f"frame {t} looks like frame {t - 1}"
    assert not list(tmp_path.glob(".*.tmp")), "temporary file left behind"


def test_video_without_time_and_on_other_axes(tmp_path):
    points, edges, u = moving_tube(n_frames=3)
    write_graph_video(points, edges, u, tmp_path / "v.mp4", quantity="|u|", unit="mm",
                      vmax=5.0, axes=(0, 2), title="pull", synthetic=False, size_px=SIZE)
    _, frames = read_frames(tmp_path / "v.mp4", SIZE)
    assert len(frames) == 3


@pytest.mark.parametrize("size", [(321, 240), (320, 239)])
def test_odd_size_is_rejected(tmp_path, size):
    points, edges, u = moving_tube(n_frames=2)
    with pytest.raises(ValueError, match="even"):
        write_graph_video(points, edges, u, tmp_path / "v.mp4", quantity="|u|", unit="mm",
                          vmax=1.0, title="t", size_px=size)
    assert not (tmp_path / "v.mp4").exists()


def test_shape_checks(tmp_path):
    points, edges, u = moving_tube(n_frames=2)
    kw = dict(quantity="|u|", unit="mm", vmax=1.0, title="t", size_px=SIZE)
    with pytest.raises(ValueError, match=r"\(T, K, 3\)"):
        write_graph_video(points[:, :, :2], edges, u, tmp_path / "v.mp4", **kw)
    with pytest.raises(ValueError, match=r"values must be \(T, E\)"):
        write_graph_video(points, edges, u[:, :5], tmp_path / "v.mp4", **kw)
    with pytest.raises(ValueError, match=r"values must be \(T, E\)"):
        write_graph_video(points, edges, u[:1], tmp_path / "v.mp4", **kw)
    with pytest.raises(ValueError, match="time_s"):
        write_graph_video(points, edges, u, tmp_path / "v.mp4", time_s=[0.0], **kw)
    with pytest.raises(ValueError, match=r"edge values must be \(T, E\)"):
        write_graph_video(points, edges, u, tmp_path / "v.mp4", kind="edge", **kw)
    with pytest.raises(ValueError, match="vmax"):
        write_graph_video(points, edges, u, tmp_path / "v.mp4",
                          **{**kw, "vmax": 0.0})


def test_e_equal_k_needs_kind(tmp_path):
    # A ring of K vertices has exactly K edges.
    K = 8
    theta = 2 * np.pi * np.arange(K) / K
    ring = np.column_stack([10 * np.cos(theta), 10 * np.sin(theta), np.zeros(K)])
    points = np.stack([ring, ring * 1.2])
    edges = np.column_stack([np.arange(K), (np.arange(K) + 1) % K])
    values = np.ones((2, K))
    kw = dict(quantity="q", unit="mm", vmax=1.0, title="t", size_px=SIZE)
    with pytest.raises(ValueError, match="kind"):
        write_graph_video(points, edges, values, tmp_path / "v.mp4", **kw)
    write_graph_video(points, edges, values, tmp_path / "v.mp4", kind="edge", **kw)
    assert len(read_frames(tmp_path / "v.mp4", SIZE)[1]) == 2


def test_views_video_tiles_every_view_in_place(tmp_path):
    """Issue 19 (Videos S1/S6/S9): each view's frames appear in its own tile of the grid,
    in view order, every frame, deterministically; bad inputs are refused."""
    from vessel4d.videos import views_grid, write_views_video

    assert views_grid(9) == (3, 3) and views_grid(2) == (1, 2) and views_grid(5) == (2, 3)
    n_views, n_frames, height, width = 5, 4, 60, 80
    colours = np.array([[200, 30, 30], [30, 200, 30], [30, 30, 200], [200, 200, 30],
                        [30, 200, 200]], np.uint8)
    images = np.zeros((n_views, n_frames, height, width, 3), np.uint8)
    for v in range(n_views):
        images[v] = colours[v]
        for k in range(n_frames):
            images[v, k, 40:, :20 * (k + 1)] = 255  # a white bar growing with time
    path = tmp_path / "views.mp4"
    write_views_video(images, path, view_names=[f"cam{v}" for v in range(n_views)],
                      time_s=np.arange(n_frames) / 5.0, fps=5.0, title="t", tile_width_px=160)
    tile_w, tile_h = 160, 120
    banner = 2 * max(16, tile_w // 12)
    w, h = 3 * tile_w, 2 * tile_h + banner
    meta, frames = read_frames(path, (w, h))
    assert meta["size"] == (w, h) and len(frames) == n_frames
    for k, frame in enumerate(frames):
        for v in range(n_views):
            r, c = divmod(v, 3)
            y0, x0 = banner + r * tile_h, c * tile_w
            # Away from the name box and the bar: the view's colour (H.264 tolerance).
            patch = frame[y0 + 40:y0 + 70, x0 + 100:x0 + 150].reshape(-1, 3).mean(axis=0)
            np.testing.assert_allclose(patch, colours[v], atol=12)
            bar = frame[y0 + 95:y0 + 115, x0 + 2:x0 + 38].reshape(-1, 3).mean(axis=0)
            np.testing.assert_allclose(bar, 255, atol=12)  # 20 px of 80 -> 40 of 160
        # The unused sixth tile stays white.
        assert frame[banner + tile_h + 20:, 2 * tile_w + 20:].mean() > 240
    again = tmp_path / "again.mp4"
    write_views_video(images, again, view_names=[f"cam{v}" for v in range(n_views)],
                      time_s=np.arange(n_frames) / 5.0, fps=5.0, title="t", tile_width_px=160)
    assert again.read_bytes() == path.read_bytes()
    with pytest.raises(ValueError, match="uint8"):
        write_views_video(images.astype(float), tmp_path / "x.mp4", view_names=["a"] * 5,
                          time_s=np.arange(4.0), fps=5.0, title="t")
    with pytest.raises(ValueError, match="must match"):
        write_views_video(images, tmp_path / "x.mp4", view_names=["a"] * 4,
                          time_s=np.arange(4.0), fps=5.0, title="t")
    assert not (tmp_path / "x.mp4").exists()
