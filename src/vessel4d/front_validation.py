"""Stage: check calibration, masks and views of a synthetic trial against its truth.

Writes one CSV row per camera (see :func:`validate_front`); the array-level checks
are in :mod:`vessel4d.validation.front`.
"""

from __future__ import annotations

import logging
import os

import numpy as np
import pandas as pd

from vessel4d.errors import InputError
from vessel4d.io import open_artifact, read_artifact
from vessel4d.io.tables import write_table
from vessel4d.validation import front
from vessel4d.views import rescale_intrinsics

log = logging.getLogger("vessel4d")

PathLike = str | os.PathLike

#: A pixel is on the true silhouette when at least half of its rays hit the vessel.
TRUE_MASK_COVERAGE = 128


def _index_by_name(names, wanted, path, what) -> list[int]:
    names = [str(n) for n in names]
    missing = [n for n in wanted if n not in names]
    if missing:
        raise InputError(f"{path}: {what} has no camera(s) {missing}; it has {names}")
    return [names.index(n) for n in wanted]


def validate_front(gt_path: PathLike, calibration_path: PathLike, masks_path: PathLike,
                   views_path: PathLike, out_csv: PathLike, *, trial: str) -> pd.DataFrame:
    """Per-camera errors of calibration, segmentation and views against the truth.

    Columns: ``trial``, ``camera``; calibration ``rms_px``, ``fx_rel_error``,
    ``fy_rel_error``, ``principal_point_error_px``, ``center_error_mm``,
    ``rotation_error_deg``, ``corner_order``, ``order_source``; masks
    ``iou_mean`` and ``iou_min`` over frames against the true silhouettes
    (coverage >= 50 %); views ``points_near_mask_min``: the smallest, over frames,
    fraction of true surface samples that project onto the view's mask or within 1 px
    of it (see :func:`vessel4d.validation.front.points_on_mask`).

    Parameters
    ----------
    gt_path, calibration_path, masks_path, views_path : path-like
        ``synthetic-gt``, ``calibration``, ``masks`` and ``views`` artifacts.
    out_csv : path-like
    trial : str

    Returns
    -------
    pandas.DataFrame
        The table written.
    """
    gt = read_artifact(gt_path, "synthetic-gt")
    calib = read_artifact(calibration_path, "calibration")
    gt_names = [str(n) for n in gt["cameras/names"]]
    ci = _index_by_name(calib["camera_names"], gt_names, calibration_path, "calibration")
    # Calibration stills may be at a higher resolution than the frames: compare K at
    # the ground truth's image size (exact edge mapping of a uniform resampling).
    scale = gt["cameras/image_size"][:, 0] / calib["image_size"][ci, 0]
    K = np.stack([rescale_intrinsics(calib["K"][c], s) for c, s in zip(ci, scale)])
    errors = front.camera_errors(K, calib["R_cam_world"][ci], calib["t_cam_world"][ci],
                                 gt["cameras/K"], gt["cameras/R_cam_world"],
                                 gt["cameras/t_cam_world"])
    table = pd.DataFrame({"trial": trial, "camera": gt_names, "rms_px": calib["rms_px"][ci],
                          **errors,
                          "corner_order": np.asarray(calib["corner_order"])[ci],
                          "order_source": np.asarray(calib["order_source"])[ci]})

    truth = gt["silhouette_coverage"] >= TRUE_MASK_COVERAGE
    surface = gt["surface/points"]
    with open_artifact(masks_path, "masks") as masks:
        mi = _index_by_name(masks["view_names"].asstr()[()], gt_names, masks_path, "masks")
        _check_times(masks["time_s"][()], gt["time_s"], masks_path, gt_path)
        iou = np.stack([front.mask_iou(masks["masks"][v], truth[c]) for c, v in enumerate(mi)])
    with open_artifact(views_path, "views") as views:
        vi = _index_by_name(views["view_names"].asstr()[()], gt_names, views_path, "views")
        _check_times(views["time_s"][()], gt["time_s"], views_path, gt_path)
        K, R, t = views["K"][()], views["R_cam_world"][()], views["t_cam_world"][()]
        on_mask = np.array([
            min(front.points_on_mask(surface[f], K[v], R[v], t[v], views["masks"][v, f],
                                     tolerance_px=1)
                for f in range(len(gt["time_s"])))
            for v in vi
        ])
    table["iou_mean"] = iou.mean(axis=1)
    table["iou_min"] = iou.min(axis=1)
    table["points_near_mask_min"] = on_mask
    log.info("%s front check: max centre error %.3f mm, max K error %.2f %%, min IoU %.3f, "
             "min points within 1 px of the masks %.4f", trial, table["center_error_mm"].max(),
             100 * table[["fx_rel_error", "fy_rel_error"]].to_numpy().max(),
             table["iou_min"].min(), table["points_near_mask_min"].min())
    write_table(table, out_csv, float_format="%.6g")
    return table


def _check_times(times, gt_times, path, gt_path) -> None:
    if len(times) != len(gt_times) or not np.allclose(times, gt_times, atol=1e-6):
        raise InputError(
            f"{path}: {len(times)} frames at times {np.round(times[:3], 4).tolist()}..., but "
            f"the ground truth {gt_path} has {len(gt_times)} frames at "
            f"{np.round(np.asarray(gt_times)[:3], 4).tolist()}...; trim the recording to the "
            f"ground-truth frames (start_s = lead-in / fps)")
