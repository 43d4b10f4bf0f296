"""Calibration report: corner figure, rig figure and per-camera CSV.

Figures use the Agg backend and the deterministic PNG writer of
:mod:`vessel4d.plotting`; the CSV is written atomically through
:func:`vessel4d.io.atomic_path`.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from vessel4d.plotting import pyplot, save_png

__all__ = ["CSV_COLUMNS", "cameras_markdown", "plot_corners", "plot_rig", "write_report_csv"]

CSV_COLUMNS = ("camera", "rms_px", "center_x_mm", "center_y_mm", "center_z_mm",
               "distance_to_board_origin_mm", "corner_order", "order_source", "n_views",
               "detector", "marker", "marker_distance_squares", "first_square_seen",
               "problems")
_DPI = 150
_MARK = "#00e0ff"
_IGNORED = "#ff8000"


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
    markers: Sequence | None = None,
    labels: Sequence[str] | None = None,
    flagged: Sequence[str] = (),
    title: str = "Calibration: detected (o) and reprojected (+) corners",
    dpi: int = _DPI,
) -> None:
    """One panel per camera: the reference view cropped to the board and its mark.

    Parameters
    ----------
    images : sequence (C) of ndarray, shape (H, W, 3), uint8
        Reference views.
    names : sequence (C) of str
    detected, reprojected : ndarray, shape (C, N, 2)
        Corners in board order, px.
    path : path-like
        Output PNG.
    markers : sequence (C) of MarkerFinding or None, optional
        The mark found per camera: its outline and centroid (cyan), a line to the
        outer corner it was assigned to (yellow star); blobs that lost at another
        corner in orange.
    labels : sequence (C) of str, optional
        Extra panel text (e.g. RMS, order and its source).
    flagged : sequence of str
        Cameras with a rig problem: panel title in red.
    title : str
    dpi : int
    """
    plt = pyplot()
    C = len(images)
    rows, cols = _grid_shape(C)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows + 0.5), squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.set_axis_off()
        if k >= C:
            continue
        img = images[k]
        det, rep = np.asarray(detected[k]), np.asarray(reprojected[k])
        mark = None if markers is None else markers[k]
        pts = [det[np.isfinite(det).all(axis=1)]]
        if mark is not None:
            pts += [np.asarray(b.contour) for b in tuple(mark.blobs) + tuple(mark.ignored)]
        pts = np.vstack(pts)
        ax.imshow(img, interpolation="nearest")
        if len(pts):
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            pad = 0.15 * float(max(hi - lo)) + 10
            ax.set_xlim(max(lo[0] - pad, -0.5), min(hi[0] + pad, img.shape[1] - 0.5))
            ax.set_ylim(min(hi[1] + pad, img.shape[0] - 0.5), max(lo[1] - pad, -0.5))
        ax.plot(det[:, 0], det[:, 1], "o", ms=3, mfc="none", mec="#00c000", mew=0.7)
        ax.plot(rep[:, 0], rep[:, 1], "+", ms=3, color="#ff2020", mew=0.7)
        # The first corner and the corner path show the resolved order at a glance.
        ax.plot(det[:, 0], det[:, 1], "-", lw=0.4, color="#ffb000")
        ax.plot(det[0, 0], det[0, 1], "s", ms=6, mfc="none", mec="#ff00ff", mew=1.2)
        if mark is not None:
            for blob in mark.ignored:
                loop = np.vstack([blob.contour, blob.contour[:1]])
                ax.plot(loop[:, 0], loop[:, 1], "--", lw=0.8, color=_IGNORED)
            for blob in mark.blobs:
                loop = np.vstack([blob.contour, blob.contour[:1]])
                ax.plot(loop[:, 0], loop[:, 1], "-", lw=1.0, color=_MARK)
            if np.isfinite(mark.centroid_uv).all():
                (cu, cv), (ku, kv) = mark.centroid_uv, mark.corner_uv
                ax.plot([cu, ku], [cv, kv], "-", lw=0.9, color="#ffff00")
                ax.plot(cu, cv, "x", ms=5, color=_MARK, mew=1.2)
                ax.plot(ku, kv, "*", ms=9, mfc="#ffff00", mec="k", mew=0.5)
        text = names[k] if labels is None else f"{names[k]}  {labels[k]}"
        ax.set_title(text, fontsize=7, color="#d00000" if names[k] in flagged else "k")
    fig.suptitle(title, fontsize=8)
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
    flagged: Sequence[str] = (),
    frustum_mm: float = 40.0,
    title: str = "Calibrated rig (world = board at the reference pose, mm)",
    dpi: int = _DPI,
) -> None:
    """The camera frusta and the board in 3-D, with a top (x-y) and a side (x-z) view.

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
    flagged : sequence of str
        Cameras with a rig problem, drawn in red.
    frustum_mm : float
        Depth of the drawn frusta, mm.
    title : str
    dpi : int
    """
    plt = pyplot()
    fig = plt.figure(figsize=(9.6, 4.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(2, 2, 2)
    side = fig.add_subplot(2, 2, 4)
    corners = np.asarray(board_corners)
    pts = [corners]
    ax.scatter(*corners.T, s=3, color="k")
    loop = None if board_outline is None else np.vstack([board_outline, board_outline[:1]])
    if loop is not None:
        ax.plot(*loop.T, color="k", lw=1.0)
        top.plot(loop[:, 0], loop[:, 1], color="k", lw=1.0)
        side.plot(loop[:, 0], loop[:, 2], color="k", lw=1.5)
    span = float(np.ptp(corners[:, :2], axis=0).max())
    for axis, colour, label in ((0, "r", "x"), (1, "g", "y"), (2, "b", "z")):
        d = np.zeros(3)
        d[axis] = 0.6 * span
        ax.quiver(0, 0, 0, *d, color=colour, lw=1.5, arrow_length_ratio=0.15)
        ax.text(*(1.1 * d), label, color=colour, fontsize=8)
    centres = []
    for c in range(len(names)):
        colour = "#d00000" if names[c] in flagged else "#3060c0"
        centre, far = _frustum(K[c], R_cam_world[c], t_cam_world[c], image_size[c], frustum_mm)
        centres.append(centre)
        pts += [centre[None], far]
        for p in far:
            ax.plot(*np.stack([centre, p]).T, color=colour, lw=0.6)
        ax.plot(*np.vstack([far, far[:1]]).T, color=colour, lw=0.8)
        # Top image edge in a second colour: shows each camera's roll.
        ax.plot(*far[:2].T, color="#e07000", lw=1.5)
        ax.text(*centre, f" {names[c]}", fontsize=7, color=colour)
        for view, (i, j) in ((top, (0, 1)), (side, (0, 2))):
            view.plot([centre[i], 0.0], [centre[j], 0.0], ":", lw=0.6, color=colour)
            view.plot(centre[i], centre[j], "o", ms=4, color=colour)
            view.annotate(names[c], (centre[i], centre[j]), textcoords="offset points",
                          xytext=(3, 3), fontsize=7, color=colour)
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
    ax.set_title(title, fontsize=8)
    for view, ylabel, name in ((top, "y (mm)", "top view (board plane)"),
                               (side, "z (mm)", "side view (+z: unmirrored side)")):
        view.set_aspect("equal", adjustable="datalim")
        view.axhline(0.0, color="0.7", lw=0.5)
        view.axvline(0.0, color="0.7", lw=0.5)
        view.set_ylabel(ylabel, fontsize=8)
        view.set_title(name, fontsize=8)
        view.tick_params(labelsize=7)
    side.set_xlabel("x (mm)", fontsize=8)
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


def cameras_markdown(rows: Sequence[Mapping[str, object]]) -> str:
    """The per-camera rows as a Markdown table (for the documentation).

    Parameters
    ----------
    rows : sequence of mapping
        As for :func:`write_report_csv`.

    Returns
    -------
    str
        Header, separator and one line per camera, newline-terminated.
    """
    header = ("| camera | detector | mark (squares from its corner) | order (source) | "
              "first square seen | RMS (px) | centre x, y, z (mm) | distance (mm) |")
    lines = [header, "|" + "---|" * 8]
    for r in rows:
        mark = r["marker"] if r["marker"] != "found" else \
            f"found ({float(r['marker_distance_squares']):.2f})"
        lines.append(
            f"| {r['camera']} | {r['detector']} | {mark} | {r['corner_order']} "
            f"({r['order_source']}) | {r['first_square_seen']} | {float(r['rms_px']):.3f} | "
            f"{float(r['center_x_mm']):.1f}, {float(r['center_y_mm']):.1f}, "
            f"{float(r['center_z_mm']):.1f} | {float(r['distance_to_board_origin_mm']):.1f} |")
    return "\n".join(lines) + "\n"
