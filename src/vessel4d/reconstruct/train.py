"""Training loop of the 4DGS reconstruction: coarse static stage, fine dynamic stage.

:func:`train` fits canonical Gaussians and a HexPlane deformation field to the
masked, cropped views of a trial (arrays from ``views.h5``), checkpointing every
``checkpoint_every`` iterations so a killed run resumes where it stopped with the same
result as an uninterrupted one (same seed, same machine and thread count). Each
iteration draws one frame and ``views_per_iteration`` views of it with a seeded
``torch.Generator``; the loss is the mean over those views of L1 (plus optional
D-SSIM and alpha-vs-mask terms), plus the HexPlane regularisers in the fine stage.
Pixels an occluder may hide the vessel in (``TrainingViews.occluded``) take no part
in the losses.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from vessel4d.errors import InputError
from vessel4d.reconstruct.config import ReconstructionConfig
from vessel4d.reconstruct.gaussians import GaussianModel
from vessel4d.reconstruct.optim import make_optimizer_from_config, step_schedule
from vessel4d.reconstruct.raster import rasterize
from vessel4d.reconstruct.strategy import DensificationStrategy

log = logging.getLogger("vessel4d")

STAGES = ("coarse", "fine")
CHECKPOINT_FILE = "checkpoint.pt"


@dataclass
class TrainingViews:
    """The training data: views of every frame and their cameras.

    Attributes
    ----------
    images : ndarray, shape (V, T, H, W, 3), float32 in [0, 1]
    masks : ndarray, shape (V, T, H, W), bool
    cameras : list of RasterCamera, length V
    times : ndarray, shape (T,)
        Normalised times in [0, 1] of the frames (first 0, last 1).
    names : list of str
    occluded : ndarray, shape (V, T, H, W), bool, or None
        Pixels an occluder may hide the vessel in (``views.h5`` ``occluded``): the
        losses take no part of them (the render is replaced by the target there).
        None: every pixel is known.
    """

    images: np.ndarray
    masks: np.ndarray
    cameras: list
    times: np.ndarray
    names: list = field(default_factory=list)
    occluded: np.ndarray | None = None


@dataclass
class TrainResult:
    """A trained reconstruction."""

    model: GaussianModel
    deformation: torch.nn.Module
    history: list
    config: ReconstructionConfig


def scene_extent(cameras) -> float:
    """3DGS's scene scale: 1.1 x the largest distance of a camera centre from their mean (mm)."""
    centers = np.array([-np.asarray(c.R_cam_world, float).T @ np.asarray(c.t_cam_world, float)
                        for c in cameras])
    return _spread(centers)


def object_extent(points) -> float:
    """The same measure over the initial Gaussian centres (mm): the size of the object."""
    return _spread(np.asarray(points, float))


def _spread(points: np.ndarray) -> float:
    return float(1.1 * np.linalg.norm(points - points.mean(axis=0), axis=1).max())


def densify_extent(config: ReconstructionConfig, cameras, init_points) -> float:
    """The length (mm) the densification sizes (split boundary, prune size) are fractions of.

    ``config.densify_extent_from`` "cameras" is the reference's choice (:func:`scene_extent`);
    "object" (:func:`object_extent`) suits a narrow-angle rig whose cameras stand far
    from a small object, where the camera spread (~300 mm for a ~40 mm phantom) makes
    the split boundary (1 %) 3 mm, larger than the vessel, so nothing ever splits.
    """
    if config.densify_extent_from == "object":
        return object_extent(init_points)
    return scene_extent(cameras)


def ssim(a: torch.Tensor, b: torch.Tensor, *, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Mean SSIM of two (H, W, 3) images in [0, 1] (Gaussian window, as 3DGS).

    Parameters
    ----------
    a, b : torch.Tensor, shape (H, W, 3)
    window : int
        Side of the Gaussian window (px).
    sigma : float
        Its standard deviation (px).

    Returns
    -------
    torch.Tensor
        Scalar SSIM.
    """
    coords = torch.arange(window, dtype=a.dtype, device=a.device) - (window - 1) / 2
    g = torch.exp(-coords**2 / (2 * sigma**2))
    g = g / g.sum()
    kernel = (g[:, None] * g[None, :]).expand(3, 1, window, window).contiguous()
    x, y = a.permute(2, 0, 1)[None], b.permute(2, 0, 1)[None]

    def blur(z):
        return F.conv2d(z, kernel, padding=window // 2, groups=3)

    mu_x, mu_y = blur(x), blur(y)
    var_x = blur(x * x) - mu_x**2
    var_y = blur(y * y) - mu_y**2
    cov = blur(x * y) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    value = ((2 * mu_x * mu_y + c1) * (2 * cov + c2)) / ((mu_x**2 + mu_y**2 + c1) * (var_x + var_y + c2))
    return value.mean()


def render_frame(model, deformation, camera, t, config, *, static):
    """Render the Gaussians deformed to normalised time ``t`` (canonical if ``static``).

    Parameters
    ----------
    model : GaussianModel
    deformation : DeformationField
    camera : RasterCamera
    t : float
        Normalised time in [0, 1].
    config : ReconstructionConfig
        Supplies the rasteriser backend.
    static : bool
        Coarse stage: no deformation.

    Returns
    -------
    RenderOutput
    """
    means, log_scales, quats = deformation(model.means, model.log_scales, model.quats,
                                           None if static else t, static=static)
    return rasterize(means, quats, torch.exp(log_scales), model.opacities(), model.colors(),
                     camera, backend=config.backend)


def _make_stage(model, deformation, config, stage, extent):
    optimizer = make_optimizer_from_config(model, deformation if stage == "fine" else None,
                                           config.optim, scene_extent=extent)
    return optimizer, DensificationStrategy(config.densify)


def frames_open(times: np.ndarray, iteration: int, iterations: int, ramp: float) -> int:
    """How many of the (sorted) training frames the fine stage may draw from at ``iteration``.

    With ``ramp`` > 0 the time window widens linearly from the first frame to all of
    them over the first ``ramp`` fraction of the ``iterations``, so a motion larger than
    the vessel is wide (the 14 mm bulk control moves ~40 px; a vessel is ~8 px) is
    followed frame by frame instead of being sought where the rendered and target
    silhouettes no longer overlap (no gradient). Pair it with cumulative time planes
    (:class:`~vessel4d.reconstruct.hexplane.HexPlaneField`). ``ramp`` 0 (the reference)
    draws from every frame from the start.

    Returns
    -------
    int
        ``n``: frames ``0 .. n - 1`` may be drawn (at least 1, at most ``len(times)``).
    """
    times = np.asarray(times, dtype=float)
    if ramp <= 0:
        return len(times)
    reach = times[0] + (times[-1] - times[0]) * min(1.0, iteration / (ramp * iterations))
    return max(1, int(np.searchsorted(times, reach, side="right")))


def data_fingerprint(data: TrainingViews, init_points, init_colors, bounds_mm,
                     global_translation_mm=None) -> str:
    """SHA-256 of everything a run trains on besides its config (a checkpoint's key).

    A checkpoint resumed on other views, cameras or initial Gaussians would silently
    mix two problems, so it records this and :func:`train` compares it.
    """
    digest = hashlib.sha256()
    arrays = [data.images, data.masks, data.times, init_points, init_colors, bounds_mm]
    if data.occluded is not None:
        arrays.append(data.occluded)
    if global_translation_mm is not None:
        arrays.append(np.asarray(global_translation_mm, dtype=np.float64))
    for camera in data.cameras:
        arrays += [camera.K, camera.R_cam_world, camera.t_cam_world,
                   [camera.width, camera.height]]
    for array in arrays:
        array = np.ascontiguousarray(array)
        digest.update(f"{array.dtype.str}{array.shape}".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def _save_checkpoint(path: Path, state: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def train(data: TrainingViews, config: ReconstructionConfig, *, init_points: np.ndarray,
          init_colors: np.ndarray, bounds_mm: np.ndarray,
          global_translation_mm: np.ndarray | None = None, checkpoint_dir=None,
          stop_after: int | None = None, stale_checkpoint: str = "error",
          progress: bool = True) -> TrainResult:
    """Fit the Gaussians and the deformation field to ``data``.

    Parameters
    ----------
    data : TrainingViews
    config : ReconstructionConfig
    init_points : ndarray, shape (M, 3)
        Initial centres (mm).
    init_colors : ndarray, shape (M, 3)
        Their colours in [0, 1].
    bounds_mm : ndarray, shape (2, 3)
        Box of the deformation field (mm).
    global_translation_mm : ndarray, shape (F, 3), optional
        Rigid translation of the object at each training frame (mm), added to the
        learnt displacement (:meth:`DeformationField.set_global_translation`); None: none.
    checkpoint_dir : path-like, optional
        Folder of ``checkpoint.pt``; an existing checkpoint there is resumed.
    stop_after : int, optional
        Stop (after checkpointing) once this many iterations in total have run; for
        testing resumption. None: run to the end.
    stale_checkpoint : {"error", "restart"}
        What to do with a checkpoint of another configuration or other data
        (:func:`data_fingerprint`): raise, or log a warning and start over (the
        workflow's choice: an edited config must not need a manual clean-up).
    progress : bool
        tqdm progress with loss and PSNR.

    Returns
    -------
    TrainResult
    """
    if stale_checkpoint not in ("error", "restart"):
        raise InputError(f"stale_checkpoint must be 'error' or 'restart', got {stale_checkpoint!r}")
    if config.threads is not None:
        torch.set_num_threads(int(config.threads))
    device = torch.device(config.device)
    torch.manual_seed(config.seed)
    extent = scene_extent(data.cameras)
    split_extent = densify_extent(config, data.cameras, init_points)
    images = torch.as_tensor(data.images, dtype=torch.float32, device=device)
    masks = torch.as_tensor(data.masks, dtype=torch.float32, device=device)
    hidden = (None if data.occluded is None
              else torch.as_tensor(data.occluded, dtype=torch.bool, device=device))
    n_views = images.shape[0]
    if config.views_per_iteration > n_views:
        raise InputError(f"views_per_iteration={config.views_per_iteration} but only {n_views} "
                         f"views")

    model = GaussianModel.from_points(np.asarray(init_points, np.float32),
                                      np.asarray(init_colors, np.float32)).to(device)
    deformation = config.deformation.build(bounds_mm[0], bounds_mm[1]).to(device)
    if global_translation_mm is not None:
        if np.shape(global_translation_mm) != (len(data.times), 3):
            raise InputError(f"global_translation_mm must be (frames, 3) = "
                             f"({len(data.times)}, 3), got {np.shape(global_translation_mm)}")
        deformation.set_global_translation(data.times, global_translation_mm)
    generator = torch.Generator().manual_seed(config.seed)
    history: list[dict] = []
    stage_index, iteration = 0, 0
    ckpt = None if checkpoint_dir is None else Path(checkpoint_dir) / CHECKPOINT_FILE
    optimizer, strategy = _make_stage(model, deformation, config, STAGES[0], extent)
    fingerprint = None if ckpt is None else data_fingerprint(data, init_points, init_colors,
                                                             bounds_mm, global_translation_mm)
    state = None
    if ckpt is not None and ckpt.is_file():
        state = torch.load(ckpt, map_location=device, weights_only=True)
        stale = [what for what, same in (("configuration", state["config"] == config.as_dict()),
                                          ("training data", state.get("data") == fingerprint))
                 if not same]
        if stale and stale_checkpoint == "error":
            raise InputError(f"{ckpt}: checkpoint of a different {' and '.join(stale)}; delete "
                             f"it to start over")
        if stale:
            log.warning("%s: checkpoint of a different %s: starting over", ckpt,
                        " and ".join(stale))
            state = None
    if state is not None:
        model.load_state_dict(state["model"])
        deformation.load_state_dict(state["deformation"])
        stage_index, iteration = int(state["stage_index"]), int(state["iteration"])
        if stage_index < len(STAGES):
            optimizer, strategy = _make_stage(model, deformation, config, STAGES[stage_index],
                                              extent)
        if state["optimizer"] is not None:   # None: saved at a stage boundary
            optimizer.load_state_dict(state["optimizer"])
            strategy.load_state_dict(state["strategy"])
        generator.set_state(state["generator"])
        history = list(state["history"])
        # A run killed after its last checkpoint but before its outputs were written
        # resumes past the last stage: nothing is left to train.
        log.info("resumed from %s: %s, iteration %d", ckpt,
                 f"{STAGES[stage_index]} stage" if stage_index < len(STAGES) else "finished",
                 iteration)

    totals = {"coarse": config.coarse_iterations, "fine": config.fine_iterations}
    done_before = sum(totals[s] for s in STAGES[:stage_index]) + iteration
    bar = tqdm(total=sum(totals.values()), initial=done_before, desc="reconstruct",
               unit="it", disable=not progress)
    run_count = 0
    with bar:
        while stage_index < len(STAGES):
            stage = STAGES[stage_index]
            static = stage == "coarse"
            while iteration < totals[stage]:
                iteration += 1
                step_schedule(optimizer, iteration)
                frame = 0 if static else int(torch.randint(
                    frames_open(data.times, iteration, totals[stage], config.time_ramp), (1,),
                    generator=generator))
                chosen = torch.randperm(n_views, generator=generator)[:config.views_per_iteration]
                t = float(data.times[frame])
                loss = torch.zeros((), device=device)
                l1_sum = 0.0
                renders = []
                for v in chosen.tolist():
                    out = render_frame(model, deformation, data.cameras[v], t, config, static=static)
                    out.means2d.retain_grad()
                    target, target_alpha = images[v, frame], masks[v, frame]
                    image, alpha = out.image, out.alpha
                    if hidden is not None:
                        # Unknown pixels agree with their target: no loss, no gradient.
                        unknown = hidden[v, frame]
                        image = torch.where(unknown[:, :, None], target, image)
                        alpha = torch.where(unknown, target_alpha, alpha)
                    l1 = (image - target).abs().mean()
                    term = (1.0 - config.lambda_dssim) * l1
                    if config.lambda_dssim:
                        term = term + config.lambda_dssim * (1.0 - ssim(image, target))
                    if config.lambda_mask:
                        term = term + config.lambda_mask * (alpha - target_alpha).abs().mean()
                    loss = loss + term / len(chosen)
                    l1_sum += float(l1.detach())
                    renders.append((v, out))
                if not static:
                    loss = loss + deformation.regularization(config.deformation)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                for v, out in renders:
                    camera = data.cameras[v]
                    grad = out.means2d.grad
                    if grad is not None:
                        strategy.accumulate(grad, out.radii > 0, camera.width, camera.height,
                                            out.radii, loss_views=len(renders))
                optimizer.step()
                report = strategy.step(model, optimizer, iteration, scene_extent=split_extent)
                l1_mean = l1_sum / len(renders)
                record = {"stage": stage, "iteration": iteration, "loss": float(loss.detach()),
                          "l1": l1_mean, "num_gaussians": model.num_gaussians,
                          "cloned": report["cloned"], "split": report["split"],
                          "pruned": report["pruned"]}
                history.append(record)
                bar.update(1)
                bar.set_postfix(stage=stage, loss=f"{record['loss']:.4f}", n=model.num_gaussians)
                run_count += 1
                last = iteration == totals[stage]
                if not progress and (iteration % config.checkpoint_every == 0 or last):
                    # Without a bar (workflow jobs), the log shows where a long run is.
                    log.info("reconstruct: %s iteration %d/%d, loss %.5f, %d Gaussians", stage,
                             iteration, totals[stage], record["loss"], model.num_gaussians)
                if ckpt is not None and (iteration % config.checkpoint_every == 0 or last):
                    next_stage, next_iter = (stage_index + 1, 0) if last else (stage_index, iteration)
                    _save_checkpoint(ckpt, {
                        "config": config.as_dict(), "data": fingerprint,
                        "model": model.state_dict(),
                        "deformation": deformation.state_dict(),
                        "optimizer": (optimizer.state_dict() if not last else None),
                        "strategy": (strategy.state_dict() if not last else None),
                        "stage_index": next_stage, "iteration": next_iter,
                        "generator": generator.get_state(), "history": history})
                if stop_after is not None and done_before + run_count >= stop_after:
                    return TrainResult(model, deformation, history, config)
            stage_index += 1
            iteration = 0
            if stage_index < len(STAGES):
                optimizer, strategy = _make_stage(model, deformation, config,
                                                  STAGES[stage_index], extent)
    return TrainResult(model, deformation, history, config)

