"""Calibration report: corner figure, rig figure and per-camera CSV.

Figures use the Agg backend and the deterministic PNG writer of
:mod:`vessel4d.figures`; the CSV is written atomically through
:func:`vessel4d.io.atomic_path`.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from vessel4d.figures import pyplot, save_png

__all__ = ["CSV_COLUMNS", "plot_corners", "plot_rig", "write_report_csv"]

CSV_COLUMNS = ("camera", "rms_px", "center_x_mm", "center_y_mm", "center_z_mm",
               "distance_to_board_origin_mm", "corner_order", "order_source", "n_views")
_DPI = 150


def _grid_shape(n: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n))
    return math.ceil(n / cols), cols


def plot_corners(
    images: Sequence[np.ndarray],
    names: Sequence[str],
    detected: np.ndarray,
    reprojected: np.ndarray,
    path: str | os.PathLike,
    *,
    marker_uv: np.ndarray | None = None,
    labels: Sequence[str] | None = None,
    title: str = "Calibration: detected (o) and reprojected (+) corners",
    dpi: int = _DPI,
) -> None:
    """One panel per camera: the reference view cropped to the board.

    Parameters
    ----------
    images : sequence (C) of ndarray, shape (H, W, 3), uint8
        Reference views.
    names : sequence (C) of str
    detected, reprojected : ndarray, shape (C, N, 2)
        Corners in board order, px.
    path : path-like
        Output PNG.
    marker_uv : ndarray, shape (C, 2), optional
        Predicted marker centre per camera (NaN: none), drawn as a ring.
    labels : sequence (C) of str, optional
        Extra panel text (e.g. RMS, order and its source).
    title : str
    dpi : int
    """
    plt = pyplot()
    C = len(images)
    rows, cols = _grid_shape(C)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.4 * rows + 0.4), squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.set_axis_off()
        if k >= C:
            continue
        img = images[k]
        det, rep = np.asarray(detected[k]), np.asarray(reprojected[k])
        pts = det[np.isfinite(det).all(axis=1)]
        ax.imshow(img, interpolation="nearest")
        if len(pts):
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            pad = 0.35 * float(max(hi - lo)) + 10
            ax.set_xlim(max(lo[0] - pad, -0.5), min(hi[0] + pad, img.shape[1] - 0.5))
            ax.set_ylim(min(hi[1] + pad, img.shape[0] - 0.5), max(lo[1] - pad, -0.5))
        ax.plot(det[:, 0], det[:, 1], "o", ms=3, mfc="none", mec="#00c000", mew=0.7)
        ax.plot(rep[:, 0], rep[:, 1], "+", ms=3, color="#ff2020", mew=0.7)
        # The first corner and the corner path show the resolved order at a glance.
        ax.plot(det[:, 0], det[:, 1], "-", lw=0.4, color="#ffb000")
        ax.plot(det[0, 0], det[0, 1], "s", ms=6, mfc="none", mec="#ff00ff", mew=1.2)
        if marker_uv is not None and np.isfinite(marker_uv[k]).all():
            ax.plot(marker_uv[k][0], marker_uv[k][1], "o", ms=10, mfc="none", mec="#00e0ff",
                    mew=1.2)
        text = names[k] if labels is None else f"{names[k]}  {labels[k]}"
        ax.set_title(text, fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_png(fig, path, dpi)
    plt.close(fig)


def _frustum(K, R, t, size, depth_mm):
    """Camera centre and the four image-corner rays at ``depth_mm``, world mm."""
    w, h = size
    corners = np.array([[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, h - 0.5, 1],
                        [-0.5, h - 0.5, 1]], dtype=np.float64)
    rays = corners @ np.linalg.inv(K).T * depth_mm
    centre = -R.T @ t
    return centre, rays @ R + centre


def plot_rig(
    K: np.ndarray,
    R_cam_world: np.ndarray,
    t_cam_world: np.ndarray,
    image_size: np.ndarray,
    names: Sequence[str],
    board_corners: np.ndarray,
    path: str | os.PathLike,
    *,
    board_outline: np.ndarray | None = None,
    frustum_mm: float = 40.0,
    title: str = "Calibrated rig (world = board at the reference pose, mm)",
    dpi: int = _DPI,
) -> None:
    """3-D view of the camera frusta, their names and the board with its axes.

    Parameters
    ----------
    K, R_cam_world, t_cam_world : ndarray, shapes (C, 3, 3), (C, 3, 3), (C, 3)
    image_size : ndarray, shape (C, 2)
    names : sequence (C) of str
    board_corners : ndarray, shape (N, 3)
        Inner corners, world mm.
    path : path-like
        Output PNG.
    board_outline : ndarray, shape (4, 3), optional
        Outer corners of the squared area (drawn as a closed polygon).
    frustum_mm : float
        Depth of the drawn frusta, mm.
    title : str
    dpi : int
    """
    plt = pyplot()
    fig = plt.figure(figsize=(6.0, 5.4))
    ax = fig.add_subplot(projection="3d")
    pts = [np.asarray(board_corners)]
    ax.scatter(*np.asarray(board_corners).T, s=3, color="k")
    if board_outline is not None:
        loop = np.vstack([board_outline, board_outline[:1]])
        ax.plot(*loop.T, color="k", lw=1.0)
    span = float(np.ptp(np.asarray(board_corners)[:, :2], axis=0).max())
    for axis, colour, label in ((0, "r", "x"), (1, "g", "y"), (2, "b", "z")):
        d = np.zeros(3)
        d[axis] = 0.6 * span
        ax.quiver(0, 0, 0, *d, color=colour, lw=1.5, arrow_length_ratio=0.15)
        ax.text(*(1.1 * d), label, color=colour, fontsize=8)
    for c in range(len(names)):
        centre, far = _frustum(K[c], R_cam_world[c], t_cam_world[c], image_size[c], frustum_mm)
        pts += [centre[None], far]
        for p in far:
            ax.plot(*np.stack([centre, p]).T, color="#3060c0", lw=0.6)
        ax.plot(*np.vstack([far, far[:1]]).T, color="#3060c0", lw=0.8)
        # Top image edge in a second colour: shows each camera's roll.
        ax.plot(*far[:2].T, color="#e07000", lw=1.5)
        ax.text(*centre, f" {names[c]}", fontsize=7)
    allp = np.vstack(pts)
    mid = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.5 * float(np.ptp(allp, axis=0).max())
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (mm)", fontsize=8)
    ax.set_ylabel("y (mm)", fontsize=8)
    ax.set_zlabel("z (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_png(fig, path, dpi)
    plt.close(fig)


def write_report_csv(path: str | os.PathLike, rows: Sequence[Mapping[str, object]]) -> None:
    """Per-camera calibration table (columns :data:`CSV_COLUMNS`), written atomically.

    Parameters
    ----------
    path : path-like
    rows : sequence of mapping
        One mapping per camera with the keys of :data:`CSV_COLUMNS`; floats are
        written with 6 decimals so the file is deterministic.
    """
    from vessel4d.io import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(CSV_COLUMNS)
            for row in rows:
                writer.writerow([f"{row[k]:.6f}" if isinstance(row[k], float) else row[k]
                                 for k in CSV_COLUMNS])
