"""The segment stage: ``frames.h5`` -> ``masks.h5`` (+ coverage CSV).

The coverage figure is drawn from ``masks.h5`` by
:func:`vessel4d.segment.report.coverage_figure` (this module imports no plotting code).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from tqdm import tqdm

from vessel4d.errors import InputError
from vessel4d.io import ArtifactWriter, open_artifact
from vessel4d.segment.coverage import DEFAULT_FLICKER_THRESHOLD, flag_flicker, write_coverage_csv
from vessel4d.segment.threshold import THRESHOLD_PRESETS, ThresholdParams, threshold_masks

log = logging.getLogger("vessel4d")

BACKENDS = ("threshold", "sam2")


def segment_frames(frames, out, *, backend: str = "threshold",
                   threshold_preset: str = "black-background",
                   threshold: ThresholdParams | Mapping[str, Any] | None = None,
                   checkpoint=None, model_config=None, prompts=None, device: str = "cpu",
                   flicker_threshold: float = DEFAULT_FLICKER_THRESHOLD,
                   report_csv=None, progress: bool = True) -> Path:
    """Segment every view and frame of ``frames.h5`` into ``masks.h5``.

    Parameters
    ----------
    frames : path-like
        ``frames`` artifact (``images`` (view, frame, H, W, 3) uint8), read lazily.
    out : path-like
        Destination ``masks`` artifact: ``masks`` (view, frame, H, W) bool,
        ``coverage`` and ``flicker`` (view, frame), ``view_names``, ``time_s``;
        root attribute ``backend``; with the threshold parameter
        ``occluder_contrast`` also ``occluded`` (view, frame, H, W) bool, the pixels
        an occluder may hide the vessel in (:func:`~vessel4d.segment.threshold.occluder_mask`).
        Written atomically, view by view and frame by frame.
    backend : {"threshold", "sam2"}
        ``threshold``: :func:`~vessel4d.segment.threshold.threshold_mask` per image.
        ``sam2``: the SAM2 video predictor per view
        (:func:`vessel4d.segment.sam2.sam2_video_masks`, imported only here).
    threshold_preset : {"black-background", "uv-benchtop"}
        Starting point of the threshold parameters
        (:data:`~vessel4d.segment.threshold.THRESHOLD_PRESETS`).
    threshold : ThresholdParams or mapping, optional
        Threshold parameters overriding the preset's; all are recorded in the
        artifact's ``params``. Ignored by ``sam2``.
    checkpoint, model_config : path-like or str
        SAM2 checkpoint file and model config; required for ``sam2``.
    prompts : path-like
        Prompt file (:func:`vessel4d.io.prompts.read_prompts`); required for
        ``sam2``, with prompts for every view.
    device : str
        Torch device of SAM2 (``"cpu"``, ``"cuda"``).
    flicker_threshold : float
        Frame-to-frame coverage change, as a fraction of the view's median
        coverage, above which a frame is flagged (see
        :func:`~vessel4d.segment.coverage.flag_flicker`).
    report_csv : path-like, optional
        Write the coverage report as CSV (``view, frame, time_s, coverage,
        flicker``). Its figure is drawn from ``out`` by
        :func:`vessel4d.segment.report.coverage_figure`.
    progress : bool
        tqdm progress over views and frames.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    InputError
        Unknown backend; sam2 without checkpoint, model config or prompts, or a
        view without prompts; unreadable frames artifact.
    """
    frames, out = Path(frames), Path(out)
    if backend not in BACKENDS:
        raise InputError(f"segment backend must be one of {BACKENDS}, got {backend!r}")
    if not flicker_threshold > 0:
        raise InputError(f"flicker_threshold must be > 0, got {flicker_threshold!r}")
    params: dict[str, Any] = {"backend": backend, "flicker_threshold": float(flicker_threshold)}
    inputs: dict[str, Any] = {"frames": frames}
    tparams = None
    if backend == "threshold":
        if threshold_preset not in THRESHOLD_PRESETS:
            raise InputError(f"threshold_preset must be one of {sorted(THRESHOLD_PRESETS)}, "
                             f"got {threshold_preset!r}")
        tparams = ThresholdParams.from_mapping(threshold, base=THRESHOLD_PRESETS[threshold_preset])
        params["threshold"] = tparams.as_dict()
    else:
        missing = [name for name, value in (("checkpoint", checkpoint),
                                             ("model_config", model_config),
                                             ("prompts", prompts)) if value is None]
        if missing:
            raise InputError(f"segment backend 'sam2' needs {missing} (a local SAM2 checkpoint, "
                             f"its model config and a prompt file); none given")
        params.update(checkpoint=str(checkpoint), model_config=str(model_config),
                      device=str(device))
        inputs["prompts"] = Path(prompts)

    with open_artifact(frames, "frames") as art:
        images = art["images"]
        n_views, n_frames, height, width = images.shape[:4]
        view_names = [str(s) for s in art["view_names"].asstr()[()]]
        time_s = np.asarray(art["time_s"][()], dtype=np.float64)
        if backend == "sam2":
            view_prompts = _prompts_per_view(Path(prompts), view_names)
        coverage = np.zeros((n_views, n_frames), dtype=np.float64)
        hidden = np.zeros((n_views, n_frames), dtype=np.float64)
        with_occluders = tparams is not None and tparams.occluder_contrast is not None
        streamed = {"masks": (n_views, n_frames, height, width), "coverage": (n_views, n_frames),
                    "flicker": (n_views, n_frames)}
        if with_occluders:
            streamed["occluded"] = (n_views, n_frames, height, width)
        with ArtifactWriter(out, "masks", data={"view_names": view_names, "time_s": time_s},
                            streamed=streamed,
                            params=params, inputs=inputs, attrs={"backend": backend}) as w:
            bar = tqdm(total=n_views * n_frames, desc=f"segment ({backend})", unit="frame",
                       disable=not progress)
            with bar:
                for v in range(n_views):
                    if backend == "threshold":
                        for t in range(n_frames):
                            mask, occluded = threshold_masks(images[v, t], tparams)
                            w["masks"][v, t] = mask
                            coverage[v, t] = mask.mean()
                            if with_occluders:
                                w["occluded"][v, t] = occluded
                                hidden[v, t] = occluded.mean()
                            bar.update(1)
                    else:
                        from vessel4d.segment.sam2 import sam2_video_masks

                        try:
                            masks = np.asarray(sam2_video_masks(
                                images[v], view_prompts[view_names[v]], checkpoint=checkpoint,
                                model_config=model_config, device=device, progress=progress),
                                dtype=bool)
                        except InputError as exc:
                            raise InputError(f"{prompts}, camera {view_names[v]}: {exc}") from None
                        if masks.shape != (n_frames, height, width):
                            raise InputError(
                                f"sam2 returned masks of shape {masks.shape} for view "
                                f"{view_names[v]!r}, expected {(n_frames, height, width)}")
                        for t in range(n_frames):
                            w["masks"][v, t] = masks[t]
                        coverage[v] = masks.reshape(n_frames, -1).mean(axis=1)
                        bar.update(n_frames)
            flicker = flag_flicker(coverage, flicker_threshold=flicker_threshold)
            w["coverage"][...] = coverage
            w["flicker"][...] = flicker
    for v in np.flatnonzero(flicker.any(axis=1)):
        log.warning("segment: view %s flickers at frames %s (re-prompt candidates)",
                    view_names[v], np.flatnonzero(flicker[v]).tolist())
    if with_occluders:
        log.info("segment: occluders mark %.1f %% of the pixels unknown (median over views "
                 "and frames; largest %.1f %%, view %s)", 100 * np.median(hidden),
                 100 * hidden.max(), view_names[int(np.argmax(hidden.max(axis=1)))])
    if report_csv is not None:
        write_coverage_csv(report_csv, view_names, time_s, coverage, flicker)
    log.info("segment: %d views x %d frames -> %s (%s backend)", n_views, n_frames, out, backend)
    return out


def _prompts_per_view(path: Path, view_names: list[str]) -> dict:
    from vessel4d.io.prompts import read_prompts

    prompts = read_prompts(path)
    missing = [name for name in view_names if not prompts.get(name)]
    if missing:
        raise InputError(f"{path}: no prompts for camera(s) {missing}; every view of the frames "
                         f"needs at least one prompt on its first frame")
    return prompts
