"""Checks of the front of the pipeline against a synthetic trial's truth (arrays only).

Calibration: intrinsic, rotation and camera-centre errors of estimated cameras
against the true rig. Segmentation: intersection over union of masks with the true
silhouettes. Views: the fraction of true surface points whose projection through a
view's (cropped, resized) camera lands on that view's mask, which fails if the
crop bookkeeping of ``K`` is wrong (the field-of-view slip the authors hit) or if
the masks are misplaced.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def camera_errors(K, R_cam_world, t_cam_world, K_true, R_true, t_true) -> dict[str, np.ndarray]:
    """Per-camera errors of estimated cameras against the truth.

    Parameters
    ----------
    K, K_true : ndarray, shape (C, 3, 3)
        Estimated and true intrinsics (px).
    R_cam_world, R_true : ndarray, shape (C, 3, 3)
        World -> camera rotations.
    t_cam_world, t_true : ndarray, shape (C, 3)
        World -> camera translations (mm).

    Returns
    -------
    dict of str to ndarray, each shape (C,)
        ``fx_rel_error``, ``fy_rel_error`` (|f - f_true| / f_true),
        ``principal_point_error_px`` (Euclidean), ``center_error_mm`` (distance of
        the camera centres ``-R^T t``), ``rotation_error_deg`` (angle of
        ``R R_true^T``).
    """
    K, K_true = np.asarray(K, float), np.asarray(K_true, float)
    R, R_true = np.asarray(R_cam_world, float), np.asarray(R_true, float)
    t, t_true = np.asarray(t_cam_world, float), np.asarray(t_true, float)
    centers = -np.einsum("cji,cj->ci", R, t)
    centers_true = -np.einsum("cji,cj->ci", R_true, t_true)
    relative = np.einsum("cij,ckj->cik", R, R_true)
    cos_angle = np.clip((np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return {
        "fx_rel_error": np.abs(K[:, 0, 0] - K_true[:, 0, 0]) / K_true[:, 0, 0],
        "fy_rel_error": np.abs(K[:, 1, 1] - K_true[:, 1, 1]) / K_true[:, 1, 1],
        "principal_point_error_px": np.linalg.norm(K[:, :2, 2] - K_true[:, :2, 2], axis=1),
        "center_error_mm": np.linalg.norm(centers - centers_true, axis=1),
        "rotation_error_deg": np.degrees(np.arccos(cos_angle)),
    }


def mask_iou(masks, truth) -> np.ndarray:
    """Intersection over union of boolean masks over their last two axes.

    Parameters
    ----------
    masks, truth : array_like of bool, shape (..., H, W)

    Returns
    -------
    iou : ndarray, shape (...)
        1.0 where both masks are empty.
    """
    masks, truth = np.asarray(masks, bool), np.asarray(truth, bool)
    if masks.shape != truth.shape:
        raise ValueError(f"mask shapes differ: {masks.shape} vs {truth.shape}")
    inter = np.logical_and(masks, truth).sum(axis=(-2, -1))
    union = np.logical_or(masks, truth).sum(axis=(-2, -1))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def points_on_mask(points_mm, K, R_cam_world, t_cam_world, mask, *, tolerance_px: int = 0) -> float:
    """Fraction of world points whose projection falls on (or near) a mask pixel.

    A point projects to pixel ``round(u), round(v)`` (pixel centres at integer
    coordinates); points behind the camera or outside the image count as misses.
    Surface points of a tube crowd at its silhouette rims, whose pixels are partly
    covered, so even the true (>= 50 % coverage) silhouette holds only ~90 % of them
    at 272 px; ``tolerance_px = 1`` accepts the pixel-quantisation band (the mask
    dilated by a 3 x 3 square).

    Parameters
    ----------
    points_mm : ndarray, shape (M, 3)
        World points (mm).
    K : ndarray, shape (3, 3)
    R_cam_world : ndarray, shape (3, 3)
    t_cam_world : ndarray, shape (3,)
    mask : ndarray of bool, shape (H, W)
    tolerance_px : int
        Chebyshev distance in px from the mask that still counts as a hit.

    Returns
    -------
    float
        Hit fraction in [0, 1].
    """
    p = np.asarray(points_mm, float).reshape(-1, 3)
    cam = p @ np.asarray(R_cam_world, float).T + np.asarray(t_cam_world, float)
    in_front = cam[:, 2] > 0
    uvw = cam @ np.asarray(K, float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(uvw[:, 0] / uvw[:, 2])
        v = np.rint(uvw[:, 1] / uvw[:, 2])
    mask = np.asarray(mask, bool)
    if tolerance_px > 0:
        mask = ndimage.binary_dilation(mask, np.ones((3, 3), bool), iterations=int(tolerance_px))
    h, w = mask.shape
    inside = in_front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    hits = np.zeros(len(p), dtype=bool)
    hits[inside] = mask[v[inside].astype(int), u[inside].astype(int)]
    return float(hits.mean()) if len(p) else float("nan")
