"""The 4DGS training loop and the reconstruct stage on a tiny known scene."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vessel4d.io import read_artifact, write_artifact  # noqa: E402
from vessel4d.reconstruct.config import ReconstructionConfig, preset_config  # noqa: E402
from vessel4d.reconstruct.raster import RasterCamera, rasterize  # noqa: E402
from vessel4d.reconstruct.stage import (load_training_views, normalized_times,  # noqa: E402
                                        reconstruct_trial, training_frames)
from vessel4d.reconstruct.train import TrainingViews, scene_extent, ssim, train  # noqa: E402
from vessel4d.synthetic.cameras import look_at  # noqa: E402

SIZE, N_FRAMES = 40, 3
SHIFT_MM = np.array([2.0, 0.0, 0.0])     # the scene translates by 2 mm over the sequence


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _cameras():
    f = 4.0 * SIZE
    K = np.array([[f, 0, (SIZE - 1) / 2], [0, f, (SIZE - 1) / 2], [0, 0, 1.0]])
    cams = []
    for center in ([0, -60, 30], [50, 30, 30], [-50, 30, -30]):
        R, t = look_at(np.array(center, float))
        cams.append(RasterCamera(K=K, R_cam_world=R, t_cam_world=t, width=SIZE, height=SIZE))
    return cams


def _scene(seed=0, n=40):
    rng = np.random.default_rng(seed)
    means = rng.uniform(-4, 4, (n, 3)).astype(np.float32)
    colors = rng.uniform(0.2, 1.0, (n, 3)).astype(np.float32)
    return means, colors


def _views(cams):
    """Target images of the moving scene rendered with our rasterizer, and their masks."""
    means, colors = _scene()
    n = len(means)
    images = np.zeros((len(cams), N_FRAMES, SIZE, SIZE, 3), np.float32)
    for f, frac in enumerate(np.linspace(0, 1, N_FRAMES)):
        moved = torch.as_tensor((means + frac * SHIFT_MM).astype(np.float32))
        for v, cam in enumerate(cams):
            out = rasterize(moved, torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1),
                            torch.full((n, 3), 0.8), torch.full((n,), 0.9),
                            torch.as_tensor(colors), cam)
            images[v, f] = out.image.numpy()
    return images, images.max(axis=-1) > 0.05


def _small_config(**overrides):
    values = dict(coarse_iterations=12, fine_iterations=24, checkpoint_every=6,
                  init_points=200, threads=1,
                  densify={"densify_from": 4, "densify_until": 30, "densify_interval": 6,
                           "reset_interval": 100_000, "grad_threshold": 1e-5},
                  optim={"lr_max_steps": 36}, deformation={"resolution": (8, 8, 8, 3)})
    values.update(overrides)
    return ReconstructionConfig().replace(values)


@pytest.fixture(scope="module")
def problem():
    cams = _cameras()
    images, masks = _views(cams)
    data = TrainingViews(images, masks, cams, np.linspace(0, 1, N_FRAMES), ["a", "b", "c"])
    rng = np.random.default_rng(1)
    points = rng.uniform(-5, 5, (200, 3)).astype(np.float32)
    colors = np.full((200, 3), 0.5, np.float32)
    bounds = np.array([[-10.0, -10, -10], [10, 10, 10]])
    return data, points, colors, bounds


def _params(result):
    return {**{f"model.{k}": v.detach().clone() for k, v in result.model.state_dict().items()
               if torch.is_tensor(v)},
            **{f"def.{k}": v.detach().clone() for k, v in result.deformation.state_dict().items()}}


def test_training_lowers_the_loss_and_is_deterministic(problem):
    data, points, colors, bounds = problem
    config = _small_config()
    a = train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
              progress=False)
    b = train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
              progress=False)
    coarse = [h["l1"] for h in a.history if h["stage"] == "coarse"]
    assert np.mean(coarse[-3:]) < 0.9 * np.mean(coarse[:3])
    assert [h["stage"] for h in a.history].count("fine") == config.fine_iterations
    pa, pb = _params(a), _params(b)
    assert pa.keys() == pb.keys()
    for key in pa:
        assert torch.equal(pa[key], pb[key]), key


def test_hidden_pixels_take_no_part_in_training(problem):
    data, points, colors, bounds = problem
    hidden = np.zeros(data.masks.shape, dtype=bool)
    hidden[:, :, 12:20, :] = True            # a strut's band across every view
    rng = np.random.default_rng(5)
    images, masks = data.images.copy(), data.masks.copy()
    images[hidden] = rng.random((int(hidden.sum()), 3), dtype=np.float32)
    masks[hidden] = rng.random(int(hidden.sum())) < 0.5
    config = _small_config()

    def run(images, masks, occluded):
        views = TrainingViews(images, masks, data.cameras, data.times, data.names,
                              occluded=occluded)
        return _params(train(views, config, init_points=points, init_colors=colors,
                             bounds_mm=bounds, progress=False))

    reference = run(data.images, data.masks, hidden)
    scrambled = run(images, masks, hidden)
    for key in reference:
        assert torch.equal(reference[key], scrambled[key]), key
    # Control: without the occluded region the scrambled pixels change the result.
    unmarked = run(images, masks, None)
    assert any(not torch.equal(reference[k], unmarked[k]) for k in reference)


# Inside coarse, at the boundary, in fine, and after the last iteration (a run killed
# before its outputs were written).
@pytest.mark.parametrize("stop_after", [6, 12, 18, 36])
def test_killed_run_resumes_to_the_same_result(problem, tmp_path, stop_after):
    data, points, colors, bounds = problem
    config = _small_config()
    full = train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
                 progress=False)
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
          checkpoint_dir=ckpt, stop_after=stop_after, progress=False)
    resumed = train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
                    checkpoint_dir=ckpt, progress=False)
    assert len(resumed.history) == len(full.history)
    pf, pr = _params(full), _params(resumed)
    for key in pf:
        assert torch.equal(pf[key], pr[key]), key
    other = _small_config(seed=1)
    from vessel4d.errors import InputError

    with pytest.raises(InputError, match="different configuration"):
        train(data, other, init_points=points, init_colors=colors, bounds_mm=bounds,
              checkpoint_dir=ckpt, progress=False)


def test_stale_checkpoint_of_other_data_is_refused_or_restarted(problem, tmp_path, caplog):
    data, points, colors, bounds = problem
    config = _small_config()
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
          checkpoint_dir=ckpt, stop_after=6, progress=False)
    from dataclasses import replace

    from vessel4d.errors import InputError

    other = replace(data, images=np.ascontiguousarray(data.images[:, ::-1]))  # same config
    with pytest.raises(InputError, match="different training data"):
        train(other, config, init_points=points, init_colors=colors, bounds_mm=bounds,
              checkpoint_dir=ckpt, progress=False)
    fresh = train(other, config, init_points=points, init_colors=colors, bounds_mm=bounds,
                  progress=False)
    with caplog.at_level("WARNING", logger="vessel4d"):
        restarted = train(other, config, init_points=points, init_colors=colors,
                          bounds_mm=bounds, checkpoint_dir=ckpt, stale_checkpoint="restart",
                          progress=False)
    assert "starting over" in caplog.text
    # Starting over gives exactly the uninterrupted run on the new data.
    pf, pr = _params(fresh), _params(restarted)
    for key in pf:
        assert torch.equal(pf[key], pr[key]), key


def test_time_ramp_opens_the_frames_in_order():
    from vessel4d.reconstruct.train import frames_open

    times = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    # The window reaches time i / 50 at iteration i, all frames from iteration 50 of 100.
    assert [frames_open(times, it, 100, 0.5) for it in (1, 12, 13, 25, 37, 38, 50, 99)] == \
        [1, 1, 2, 3, 3, 4, 5, 5]
    assert all(frames_open(times, it, 100, 0.0) == 5 for it in (1, 50, 100))
    assert frames_open(times, 100, 100, 1.0) == 5
    from vessel4d.errors import InputError

    with pytest.raises(InputError, match="time_ramp"):
        _small_config(time_ramp=1.5)


def test_densify_extent_follows_the_object_or_the_cameras(problem):
    from vessel4d.reconstruct.train import densify_extent, object_extent

    data, points, *_ = problem
    # Four points at distance 1, 1, 3, 3 from their mean (5, 0, 0): 1.1 x 3.
    rhombus = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 3, 0], [0, -3, 0]]) + [[5, 0, 0]]
    assert object_extent(rhombus) == pytest.approx(1.1 * 3.0)
    cams = data.cameras
    assert densify_extent(_small_config(), cams, points) == pytest.approx(scene_extent(cams))
    assert densify_extent(_small_config(densify_extent_from="object"), cams, points) == \
        pytest.approx(object_extent(points))
    from vessel4d.errors import InputError

    with pytest.raises(InputError, match="densify_extent_from"):
        _small_config(densify_extent_from="scene")


def test_ssim_peer_and_scene_extent():
    from skimage.metrics import structural_similarity

    rng = np.random.default_rng(0)
    a = rng.random((32, 32, 3)).astype(np.float64)
    b = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    ours = float(ssim(torch.as_tensor(a), torch.as_tensor(b)))
    peer = structural_similarity(a, b, channel_axis=2, data_range=1.0, gaussian_weights=True,
                                 sigma=1.5, use_sample_covariance=False)
    # skimage crops the border (valid convolution); ours zero-pads as 3DGS: close, not equal.
    assert ours == pytest.approx(peer, abs=0.03)
    assert float(ssim(torch.as_tensor(a), torch.as_tensor(a))) == pytest.approx(1.0, abs=1e-6)
    cams = _cameras()
    centers = np.array([[0, -60, 30], [50, 30, 30], [-50, 30, -30]], float)
    expected = 1.1 * np.linalg.norm(centers - centers.mean(axis=0), axis=1).max()
    assert scene_extent(cams) == pytest.approx(expected, rel=1e-9)


def test_time_and_frame_helpers():
    np.testing.assert_allclose(normalized_times([0.5, 1.0, 1.5, 2.5]), [0, 0.25, 0.5, 1.0])
    np.testing.assert_array_equal(training_frames(20, 10), [0, 2, 4, 6, 8, 11, 13, 15, 17, 19])
    np.testing.assert_array_equal(training_frames(5, None), np.arange(5))
    np.testing.assert_array_equal(training_frames(5, 9), np.arange(5))


def test_presets_and_overrides():
    from vessel4d.errors import InputError

    paper = preset_config("paper")
    assert (paper.coarse_iterations, paper.fine_iterations) == (3000, 20_000)
    demo = preset_config("cpu-demo", {"fine_iterations": 10, "densify": {"densify_until": 5}})
    assert demo.fine_iterations == 10 and demo.densify.densify_until == 5
    assert demo.densify.densify_interval == 100      # the rest of the preset is kept
    with pytest.raises(InputError, match="unknown setting"):
        preset_config("cpu-demo", {"fine_iteration": 3})
    with pytest.raises(InputError, match="unknown reconstruction preset"):
        preset_config("fast")
    # A value that arrived as text (e.g. a command-line config) is named, not a TypeError.
    with pytest.raises(InputError, match="'coarse_iterations': '20'"):
        preset_config("cpu-demo", {"coarse_iterations": "20"})
    with pytest.raises(InputError, match="image_px"):
        preset_config("cpu-demo", {"image_px": 120.5})
    assert preset_config("cpu-demo", {"lambda_mask": 1}).lambda_mask == 1


def _write_views(path, cams, images, masks, occluded=None):
    V, T = masks.shape[:2]
    extra = {} if occluded is None else {"occluded": occluded}
    write_artifact(path, "views", {
        **extra, "images": np.rint(images * 255).astype(np.uint8), "masks": masks,
        "view_names": [f"cam{v + 1}" for v in range(V)], "time_s": np.arange(T) / 20.0,
        "K": np.stack([c.K for c in cams]), "R_cam_world": np.stack([c.R_cam_world for c in cams]),
        "t_cam_world": np.stack([c.t_cam_world for c in cams]),
        "image_size": np.full((V, 2), SIZE), "crop_box": np.tile([0, 0, SIZE, SIZE], (V, 1))},
        attrs={"undistorted": True})


def test_load_training_views_carries_the_occluded_region(problem, tmp_path):
    data, *_ = problem
    occluded = np.random.default_rng(3).random(data.masks.shape) < 0.03
    occluded &= ~data.masks
    views = tmp_path / "views.h5"
    _write_views(views, data.cameras, data.images, data.masks, occluded)
    full = load_training_views(read_artifact(views, "views"), image_px=None, frames=np.arange(2))
    np.testing.assert_array_equal(full.occluded, occluded[:, :2])
    half = load_training_views(read_artifact(views, "views"), image_px=SIZE // 2,
                               frames=np.arange(N_FRAMES))
    blocks = occluded.reshape(*occluded.shape[:2], SIZE // 2, 2, SIZE // 2, 2).any(axis=(3, 5))
    np.testing.assert_array_equal(half.occluded, blocks & ~half.masks)
    plain = tmp_path / "plain.h5"
    _write_views(plain, data.cameras, data.images, data.masks)
    assert load_training_views(read_artifact(plain, "views"), image_px=None,
                               frames=np.arange(2)).occluded is None


def test_reconstruct_stage_writes_trajectories_and_diagnostics(problem, tmp_path):
    data, *_ = problem
    views = tmp_path / "views.h5"
    _write_views(views, data.cameras, data.images, data.masks)
    half = load_training_views(read_artifact(views, "views"), image_px=SIZE // 2,
                               frames=np.arange(N_FRAMES))
    # A resize by 1/2 maps pixel edges: f' = f / 2, c' = (c + 0.5) / 2 - 0.5.
    np.testing.assert_allclose(half.cameras[0].K[0, 0], 2.0 * SIZE)
    np.testing.assert_allclose(half.cameras[0].K[0, 2], SIZE / 4 - 0.5)
    out = tmp_path / "trajectories.h5"
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    reconstruct_trial(views, out, preset="paper", overrides={
        "coarse_iterations": 6, "fine_iterations": 6, "init": "random", "init_points": 150,
        "threads": 1, "checkpoint_every": 4, "deformation": {"resolution": (8, 8, 8, 3)}},
        checkpoint_dir=ckpt, keep_checkpoint=False,
        log_csv=tmp_path / "log.csv", psnr_csv=tmp_path / "psnr.csv",
        preview=tmp_path / "preview.h5", progress=False)
    assert list(ckpt.iterdir()) == []           # the finished run leaves no checkpoint
    traj = read_artifact(out, "trajectories")
    assert traj.attrs["source_format"] == "vessel4d-4dgs"
    assert traj["positions"].shape[0] == N_FRAMES and traj["scales"].shape == traj["positions"].shape
    np.testing.assert_allclose(traj["time_s"], np.arange(N_FRAMES) / 20.0)
    assert np.all((traj["opacity"] > 0) & (traj["opacity"] < 1))
    import pandas as pd

    psnr = pd.read_csv(tmp_path / "psnr.csv")
    assert len(psnr) == 3 * N_FRAMES and np.isfinite(psnr["psnr_db"]).all()
    assert len(pd.read_csv(tmp_path / "log.csv")) == 12
    # The stage plots nothing: it writes what the preview shows, at the last frame.
    assert not list(tmp_path.glob("*.png"))
    from vessel4d.reconstruct.diagnostics import psnr as psnr_of
    from vessel4d.reconstruct.preview import preview_grid, reconstruction_preview

    shown = read_artifact(tmp_path / "preview.h5", "reconstruction-preview")
    trained = load_training_views(read_artifact(views, "views"), image_px=None,
                                  frames=np.arange(N_FRAMES))
    assert shown["render"].shape == shown["target"].shape == (3, SIZE, SIZE, 3)
    assert list(shown["view_names"]) == trained.names
    assert shown.attrs == {"frame": N_FRAMES - 1, "preset": "paper"}
    np.testing.assert_array_equal(shown["target"], trained.images[:, -1])
    np.testing.assert_array_equal(shown["mask"], trained.masks[:, -1])
    last = psnr[psnr["frame"] == N_FRAMES - 1].set_index("view")["psnr_db"]
    for v in range(3):
        assert psnr_of(shown["render"][v], shown["target"][v], shown["mask"][v]) == \
            pytest.approx(last[v], abs=1e-4)
    reconstruction_preview(tmp_path / "preview.h5", tmp_path / "preview.png")
    assert (tmp_path / "preview.png").stat().st_size > 1000
    # ... the grid of the stored arrays, with the masked PSNR in the row labels.
    preview_grid(shown["render"][:, None], shown["target"][:, None], trained.names,
                 tmp_path / "direct.png", masks=shown["mask"][:, None],
                 title="Reconstruction (paper): target | render | error, last frame")
    assert (tmp_path / "preview.png").read_bytes() == (tmp_path / "direct.png").read_bytes()


def test_reconstruct_stage_adds_the_rigid_pre_registration(problem, tmp_path):
    from vessel4d.errors import InputError

    # The problem's scene translates rigidly by SHIFT_MM: with no fine iterations the
    # exported motion is exactly the registered translation, which must match it.
    data, *_ = problem
    views = tmp_path / "views.h5"
    _write_views(views, data.cameras, data.images, data.masks)
    out = tmp_path / "trajectories.h5"
    reconstruct_trial(views, out, preset="paper", overrides={
        "coarse_iterations": 2, "fine_iterations": 0, "init_points": 300, "threads": 1,
        "init_voxel_mm": 0.25, "global_motion": "translation",
        "deformation": {"resolution": (8, 8, 8, 3)}}, progress=False)
    traj = read_artifact(out, "trajectories")
    found = np.array(traj.params["global_translation_mm"])
    assert found.shape == (N_FRAMES, 3)
    np.testing.assert_allclose(found, np.linspace(0, 1, N_FRAMES)[:, None] * SHIFT_MM, atol=0.1)
    motion = traj["positions"][-1] - traj["positions"][0]
    np.testing.assert_allclose(motion, np.broadcast_to(found[-1], motion.shape), atol=1e-4)
    with pytest.raises(InputError, match="global_motion"):
        preset_config("paper", {"global_motion": "rigid"})
    assert preset_config("cpu-demo").global_motion == "translation"


def test_reconstruct_stage_exports_each_gaussians_visibility(problem, tmp_path, monkeypatch):
    import dataclasses

    import vessel4d.reconstruct.train as train_module
    from vessel4d.reconstruct.raster import rasterize
    from vessel4d.reconstruct.stage import render_training_views

    data, *_ = problem
    views = tmp_path / "views.h5"
    _write_views(views, data.cameras, data.images, data.masks)
    out = tmp_path / "t.h5"
    reconstruct_trial(views, out, preset="paper", progress=False,
                      overrides={"coarse_iterations": 6, "fine_iterations": 6, "init_points": 300,
                                 "threads": 1, "deformation": {"resolution": (8, 8, 8, 3)}})
    traj = read_artifact(out, "trajectories")
    visibility = traj["visibility"]
    assert visibility.dtype == np.float32 and visibility.shape == traj["opacity"].shape
    assert 0.0 <= visibility.min() and visibility.max() <= 1.0
    # After six iterations the Gaussians are still faint (opacity ~0.1), so a pixel sees
    # almost every one, none with a weight above its opacity.
    assert (visibility > 0).mean() > 0.5
    assert np.all(visibility <= traj["opacity"] + 1e-6)

    # The visibility is the largest weight over every view and time, whatever the backend
    # reports: a backend without weights (gsplat) is rendered again with the torch one.
    _, points, colors, bounds = problem
    config = _small_config()
    result = train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
                   progress=False)
    model, field = result.model, result.deformation
    with torch.no_grad():
        _, expected = render_training_views(model, field, data, config, keep_renders=False)
    real = train_module.render_frame

    def gsplat_without_cuda(model, deformation, camera, t, cfg, *, static):
        # A stand-in for gsplat: the torch image without the weights.
        if cfg.backend == "gsplat":
            return dataclasses.replace(
                real(model, deformation, camera, t, dataclasses.replace(cfg, backend="torch"),
                     static=static), max_weight=None)
        return real(model, deformation, camera, t, cfg, static=static)

    monkeypatch.setattr(train_module, "render_frame", gsplat_without_cuda)
    with torch.no_grad():
        renders, fallback = render_training_views(
            model, field, data, dataclasses.replace(config, backend="gsplat"))
    np.testing.assert_allclose(fallback, expected, atol=1e-12)
    assert renders.shape == (len(data.cameras), len(data.times), data.cameras[0].height,
                             data.cameras[0].width, 3)
    by_hand = np.zeros_like(expected)
    with torch.no_grad():
        for camera in data.cameras:
            for time in data.times:
                means, log_scales, quats = field(model.means, model.log_scales, model.quats,
                                                 float(time))
                by_hand = np.maximum(by_hand, rasterize(
                    means, quats, torch.exp(log_scales), model.opacities(), model.colors(),
                    camera).max_weight.numpy())
    np.testing.assert_allclose(expected, by_hand, atol=1e-12)
