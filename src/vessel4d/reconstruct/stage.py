"""The reconstruct stage: ``views.h5`` -> ``trajectories.h5`` (+ training diagnostics).

Reads the masked, cropped views, resizes them to the preset's training resolution
(``K`` adjusted exactly), initialises Gaussians on the visual hull of frame 0, trains
(:func:`vessel4d.reconstruct.train.train`) and exports the Gaussians at every frame
time of ``views.h5`` as a ``trajectories`` artifact, with a training log, a PSNR table
(view, frame) and the data of the preview figure (``reconstruction-preview``, drawn by
:mod:`vessel4d.reconstruct.preview`; this module imports no plotting code).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from vessel4d.errors import InputError
from vessel4d.graph.filtering import FilterSettings
from vessel4d.io import read_artifact, write_artifact
from vessel4d.io.tables import write_table
from vessel4d.reconstruct.config import preset_config
from vessel4d.views import adjust_intrinsics, hidden_pixels, resize_image, resize_mask

log = logging.getLogger("vessel4d")

PathLike = str | os.PathLike


def normalized_times(time_s: np.ndarray) -> np.ndarray:
    """Frame times mapped to [0, 1] (first frame 0, last 1), the deformation field's time."""
    time_s = np.asarray(time_s, dtype=np.float64)
    span = time_s[-1] - time_s[0]
    if len(time_s) < 2 or not span > 0:
        raise InputError(f"need at least two frames with increasing time_s, got {time_s.tolist()}")
    return (time_s - time_s[0]) / span


def training_frames(n_frames: int, count: int | None) -> np.ndarray:
    """Indices of ``count`` evenly spaced frames, first and last included (None: all)."""
    if count is None or count >= n_frames:
        return np.arange(n_frames)
    return np.unique(np.rint(np.linspace(0, n_frames - 1, count)).astype(int))


def load_training_views(views: Mapping[str, np.ndarray], *, image_px: int | None,
                        frames: np.ndarray):
    """TrainingViews from a read ``views`` artifact, resized to ``image_px`` (exact K).

    The ``occluded`` region, when the views have one, is resized conservatively and
    never covers a vessel pixel (:func:`~vessel4d.views.hidden_pixels`).
    """
    from vessel4d.reconstruct.raster import RasterCamera
    from vessel4d.reconstruct.train import TrainingViews

    images, masks = views["images"][:, frames], views["masks"][:, frames]
    occluded = views.get("occluded")
    occluded = None if occluded is None else occluded[:, frames]
    n_views, n_frames, height, width = masks.shape
    if height != width:
        raise InputError(f"views are {width} x {height} px; the reconstruction expects square "
                         f"views (views.h5 from prepare_views)")
    size = width if image_px is None else int(image_px)
    out_images = np.empty((n_views, n_frames, size, size, 3), dtype=np.float32)
    out_masks = np.empty((n_views, n_frames, size, size), dtype=bool)
    out_occluded = None if occluded is None else np.empty_like(out_masks)
    cameras = []
    for v in range(n_views):
        for f in range(n_frames):
            image, mask = images[v, f], masks[v, f]
            if size != width:
                image, mask = resize_image(image, size), resize_mask(mask, size)
            out_images[v, f] = image / 255.0
            out_masks[v, f] = mask
            if occluded is not None:
                out_occluded[v, f] = hidden_pixels(occluded[v, f], mask)
        K = adjust_intrinsics(views["K"][v], (0, 0, width, height), size)
        cameras.append(RasterCamera(K=K, R_cam_world=views["R_cam_world"][v],
                                    t_cam_world=views["t_cam_world"][v], width=size, height=size))
    times = normalized_times(views["time_s"])[frames]
    return TrainingViews(out_images, out_masks, cameras, times, [str(n) for n in views["view_names"]],
                         occluded=out_occluded)


def render_training_views(model, deformation, data, config, *, keep_renders=True):
    """Render every training view at every training time, with each Gaussian's visibility.

    Parameters
    ----------
    model : GaussianModel
    deformation : DeformationField
    data : TrainingViews
    config : ReconstructionConfig
    keep_renders : bool, keyword-only
        False: return no images (only the visibility; they take V F H W 3 floats).

    Returns
    -------
    renders : ndarray, shape (V, F, H, W, 3), or None
        Images in [0, 1] from ``config.backend`` (None without ``keep_renders``).
    visibility : ndarray, shape (N,), float64
        Each Gaussian's largest compositing weight ``alpha T`` over every pixel of every
        training view and time (0: no training pixel sees it). From the ``torch`` or
        ``numba`` rasterizer, which report it; a backend that does not (gsplat) is
        rendered a second time with the torch one.
    """
    import dataclasses

    import torch

    from vessel4d.reconstruct.train import render_frame

    with_weights = dataclasses.replace(config, backend="torch")
    renders, visibility = [], torch.zeros(len(model.means), dtype=torch.float64)
    for camera in data.cameras:
        renders.append([])
        for time in data.times:
            out = render_frame(model, deformation, camera, float(time), config, static=False)
            if keep_renders:
                renders[-1].append(out.image.clamp(0, 1).cpu().numpy())
            weight = out.max_weight
            if weight is None:
                weight = render_frame(model, deformation, camera, float(time), with_weights,
                                      static=False).max_weight
            visibility = torch.maximum(visibility, weight.cpu())
    return (np.asarray(renders) if keep_renders else None), visibility.numpy()


def reconstruct_trial(views_path: PathLike, out: PathLike, *, preset: str = "cpu-demo",
                      overrides: Mapping[str, Any] | None = None, checkpoint_dir=None,
                      stale_checkpoint: str = "error", keep_checkpoint: bool = True,
                      log_csv: PathLike | None = None, psnr_csv: PathLike | None = None,
                      preview: PathLike | None = None, progress: bool = True) -> Path:
    """Reconstruct one trial from ``views.h5`` into ``trajectories.h5``.

    Parameters
    ----------
    views_path : path-like
        ``views`` artifact.
    out : path-like
        Destination ``trajectories`` artifact (``source_format`` ``vessel4d-4dgs``):
        positions and scales at every frame time of the views, colours and opacity.
    preset : {"paper", "cpu-demo"}
    overrides : mapping, optional
        Settings replacing the preset's (:meth:`ReconstructionConfig.replace`).
    checkpoint_dir : path-like, optional
        Resume from / checkpoint to ``checkpoint_dir/checkpoint.pt``.
    stale_checkpoint : {"error", "restart"}
        A checkpoint there of another configuration or other views: raise, or start
        over (see :func:`~vessel4d.reconstruct.train.train`).
    keep_checkpoint : bool
        False: delete the checkpoint once ``out`` is written (it only matters while a
        run is unfinished).
    log_csv, psnr_csv : path-like, optional
        Training log (one row per iteration), and PSNR of every view and frame of the
        final model at the training resolution.
    preview : path-like, optional
        ``reconstruction-preview`` artifact: render, target and mask of every view at
        the last training frame, from which
        :func:`vessel4d.reconstruct.preview.reconstruction_preview` draws the target |
        render | error grid.
    progress : bool

    Returns
    -------
    pathlib.Path
        ``out``.
    """
    import torch

    from vessel4d.reconstruct.diagnostics import psnr_table, trajectories_data
    from vessel4d.reconstruct.init import visual_hull_points, random_volume_points, \
        view_frustum_bounds
    from vessel4d.reconstruct.registration import silhouette_translations
    from vessel4d.reconstruct.train import CHECKPOINT_FILE, train

    config = preset_config(preset, overrides)
    views = read_artifact(views_path, "views")
    n_frames = len(views["time_s"])
    frames = training_frames(n_frames, config.frames)
    data = load_training_views(views, image_px=config.image_px, frames=frames)
    K = np.stack([np.asarray(c.K, float) for c in data.cameras])
    R, t = views["R_cam_world"], views["t_cam_world"]
    size = np.array([[c.width, c.height] for c in data.cameras])
    hull_points = None
    if config.init == "visual-hull" or config.global_motion == "translation":
        hull_points, hull_colors = visual_hull_points(
            data.masks[:, 0], K, R, t, size, images=(data.images[:, 0] * 255).astype(np.uint8),
            unknown=None if data.occluded is None else data.occluded[:, 0],
            voxel_mm=config.init_voxel_mm, n_points=config.init_points, seed=config.seed)
        if len(hull_points) == 0:
            raise InputError(f"{views_path}: the visual hull of frame 0 is empty (masks "
                             f"disagree between views?); try init='random' and "
                             f"global_motion='none'")
    if config.init == "visual-hull":
        points, colors = hull_points, hull_colors
    else:
        points, colors = random_volume_points(view_frustum_bounds(K, R, t, size),
                                              config.init_points, seed=config.seed)
    bounds = np.stack([points.min(axis=0) - config.bounds_padding_mm,
                       points.max(axis=0) + config.bounds_padding_mm])
    translations = None
    motion_params = {}
    if config.global_motion == "translation":
        translations, residual = silhouette_translations(
            data.masks, K, R, t, hull_points, truncation_px=config.global_motion_truncation_px)
        log.info("reconstruct: rigid translation of the last training frame %s mm "
                 "(|T| %.3f mm), silhouette residual max %.2f px",
                 np.round(translations[-1], 3).tolist(), np.linalg.norm(translations[-1]),
                 residual.max())
        motion_params = {"global_translation_mm": np.round(translations, 4).tolist(),
                         "global_translation_residual_px": np.round(residual, 4).tolist()}
    log.info("reconstruct %s: %d views x %d training frames at %d px, %d initial Gaussians "
             "(%s), preset %s", views_path, len(data.cameras), len(frames), data.cameras[0].width,
             len(points), config.init, preset)
    result = train(data, config, init_points=points, init_colors=colors, bounds_mm=bounds,
                   global_translation_mm=translations, checkpoint_dir=checkpoint_dir,
                   stale_checkpoint=stale_checkpoint, progress=progress)

    model, deformation = result.model, result.deformation
    all_times = normalized_times(views["time_s"])
    with torch.no_grad():
        renders, visibility = render_training_views(
            model, deformation, data, config, keep_renders=psnr_csv is not None or preview is not None)
        threshold = FilterSettings.min_visibility
        log.info("reconstruct: %d of %d Gaussians reach a compositing weight of %g (the "
                 "filter stage's default min_visibility) in some training pixel",
                 int((visibility >= threshold).sum()), len(visibility), threshold)
        positions, scales = [], []
        for time in all_times:
            means_t, log_scales_t, _ = deformation(model.means, model.log_scales, model.quats,
                                                   float(time))
            positions.append(means_t.cpu().numpy())
            # A log-scale driven very negative underflows exp() to 0 in float32: keep such
            # degenerate Gaussians at a positive 1e-6 mm (the analysis filters them by radius).
            scales.append(torch.exp(log_scales_t).clamp_min(1e-6).cpu().numpy())
        data_out = trajectories_data(np.stack(positions), model.colors().clamp(0, 1).cpu().numpy(),
                                     model.opacities().cpu().numpy(), np.stack(scales),
                                     views["time_s"], visibility=visibility)
    write_artifact(out, "trajectories", data_out,
                   params={"preset": preset, "config": config.as_dict(),
                           "training_frames": frames.tolist(), **motion_params},
                   inputs={"views": views_path}, attrs={"source_format": "vessel4d-4dgs"})
    if log_csv is not None:
        write_table(pd.DataFrame(result.history), log_csv, float_format="%.6g")
    if psnr_csv is not None:
        table = psnr_table(renders, data.images, data.masks, view_names=data.names)
        table["frame"] = frames[table["frame"].to_numpy()]
        write_table(table, psnr_csv, float_format="%.4f")
        log.info("reconstruct: PSNR (masked) median %.2f dB, min %.2f dB",
                 table["psnr_db"].median(), table["psnr_db"].min())
    if preview is not None:
        last = len(frames) - 1
        write_artifact(preview, "reconstruction-preview",
                       {"render": renders[:, last], "target": data.images[:, last],
                        "mask": data.masks[:, last], "view_names": data.names},
                       params={"preset": preset, "config": config.as_dict()},
                       inputs={"views": views_path},
                       attrs={"frame": int(frames[last]), "preset": preset})
    if checkpoint_dir is not None and not keep_checkpoint:
        Path(checkpoint_dir, CHECKPOINT_FILE).unlink(missing_ok=True)
    return Path(out)
