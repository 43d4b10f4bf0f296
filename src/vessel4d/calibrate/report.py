"""Calibration figures: the corner figure (``corners.png``) and the rig figure (``rig.png``).

:func:`calibration_figures` draws both from ``calibration.h5`` and the calibration
stills, in a workflow job of its own (the ``calibration_report`` rule): the calibrate
stage writes the artifact and the per-camera CSV (:mod:`vessel4d.calibrate.table`)
but imports no plotting code, so editing a figure reruns no calibration.
:func:`session_figures` draws the same figures from an in-memory
:class:`~vessel4d.calibrate.stage.SessionCalibration`, through the same datasets.

Figures use the Agg backend and the deterministic PNG writer of
:mod:`vessel4d.plotting`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vessel4d.calibrate.table import CSV_COLUMNS, cameras_markdown, write_report_csv
from vessel4d.plotting import pyplot, save_png

# The table helpers lived here before the figures and the CSV were split; still
# importable from this module.
__all__ = ["CSV_COLUMNS", "calibration_figures", "cameras_markdown", "plot_corners",
           "plot_rig", "session_figures", "write_report_csv"]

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


CORNERS_TITLE = ("Calibration: detected (o), reprojected (+), first corner (square),\n"
                 "orientation mark (cyan outline) and the board corner it marks (star)")
RIG_TITLE = "Calibrated rig (world = board at reference pose, mm)"


@dataclass(frozen=True)
class _Outline:
    """A stored blob outline (what :func:`plot_corners` reads of a MarkerBlob)."""

    contour: np.ndarray


@dataclass(frozen=True)
class _Mark:
    """A stored mark (what :func:`plot_corners` reads of a MarkerFinding)."""

    blobs: tuple
    ignored: tuple
    centroid_uv: np.ndarray
    corner_uv: np.ndarray


def _marks(data: Mapping[str, np.ndarray], n_cameras: int) -> list[_Mark] | None:
    """Per camera the mark and rival blobs stored in ``calibration.h5`` (None: no mark).

    A camera without a mark has no outlines and a NaN centroid, which
    :func:`plot_corners` draws exactly like a camera without a mark search.
    """
    if "marker/centroid_uv" not in data:
        return None
    blobs: list[list] = [[] for _ in range(n_cameras)]
    ignored: list[list] = [[] for _ in range(n_cameras)]
    if "marker/outline_camera" in data:
        points = np.asarray(data["marker/outline_uv"], dtype=np.float64)
        ends = np.cumsum(np.asarray(data["marker/outline_points"], dtype=np.int64))
        for camera, chosen, start, stop in zip(data["marker/outline_camera"],
                                               data["marker/outline_chosen"],
                                               np.concatenate([[0], ends[:-1]]), ends):
            (blobs if chosen else ignored)[int(camera)].append(_Outline(points[start:stop]))
    return [_Mark(tuple(blobs[c]), tuple(ignored[c]),
                  np.asarray(data["marker/centroid_uv"][c], dtype=np.float64),
                  np.asarray(data["marker/corner_uv"][c], dtype=np.float64))
            for c in range(n_cameras)]


def _draw(data: Mapping[str, np.ndarray], attrs: Mapping[str, object],
          reference_images: Sequence[np.ndarray], *, corners_figure=None, rig_figure=None,
          synthetic: bool = False) -> None:
    """Both figures from the datasets and root attributes of ``calibration.h5``."""
    names = [str(n) for n in data["camera_names"]]
    prefix = "SYNTHETIC: " if synthetic else ""
    problems = json.loads(str(attrs.get("plausibility", "[]")))
    flagged = sorted({n for p in problems for n in p["cameras"]})
    if corners_figure is not None:
        detectors = data.get("detector", ["?"] * len(names))
        labels = [f"{r:.3f} px, {d}\n{o} ({s})"
                  for r, o, s, d in zip(data["rms_px"], data["corner_order"],
                                        data["order_source"], detectors)]
        plot_corners(reference_images, names, np.asarray(data["corners/detected"]),
                     np.asarray(data["corners/reprojected"]), corners_figure,
                     markers=_marks(data, len(names)), labels=labels, flagged=flagged,
                     title=prefix + CORNERS_TITLE)
    if rig_figure is not None:
        # Half sides of the squared area, as Board.half_extent_mm of the stored board.
        board = json.loads(str(attrs["board"]))
        half = 0.5 * float(board["square_mm"]) * np.asarray(board["squares"], dtype=np.float64)
        outline = np.array([[-half[0], -half[1], 0], [half[0], -half[1], 0],
                            [half[0], half[1], 0], [-half[0], half[1], 0]])
        plot_rig(np.asarray(data["K"]), np.asarray(data["R_cam_world"]),
                 np.asarray(data["t_cam_world"]), np.asarray(data["image_size"]), names,
                 np.asarray(data["board/corners"]), rig_figure, board_outline=outline,
                 flagged=flagged, title=prefix + RIG_TITLE)


def session_figures(result, reference_images: Sequence[np.ndarray], *, corners_figure=None,
                    rig_figure=None, synthetic: bool = False) -> None:
    """The corner and rig figures of an in-memory calibration.

    Drawn from the datasets :func:`~vessel4d.calibrate.stage.calibration_datasets`
    makes of it, so they are the figures :func:`calibration_figures` draws from the
    ``calibration.h5`` of the same calibration.

    Parameters
    ----------
    result : SessionCalibration
        From :func:`~vessel4d.calibrate.stage.calibrate_views`.
    reference_images : sequence (C) of ndarray, shape (H, W, 3), uint8
        The reference view of every camera, in ``result.names`` order.
    corners_figure, rig_figure : path-like or None
        Output PNGs; None skips one.
    synthetic : bool
        Prefix the titles with ``SYNTHETIC:``.
    """
    from vessel4d.calibrate.stage import calibration_attrs, calibration_datasets

    _draw(calibration_datasets(result), calibration_attrs(result), reference_images,
          corners_figure=corners_figure, rig_figure=rig_figure, synthetic=synthetic)


def calibration_figures(calibration: str | os.PathLike,
                        images: str | os.PathLike | Mapping[str, str | os.PathLike], *,
                        corners_figure: str | os.PathLike | None = None,
                        rig_figure: str | os.PathLike | None = None,
                        synthetic: bool | None = None) -> None:
    """Draw ``corners.png`` and ``rig.png`` of a calibration from its files.

    Parameters
    ----------
    calibration : path-like
        ``calibration.h5`` written by :func:`~vessel4d.calibrate.stage.calibrate_session`.
        Format 1.2 stores the outlines of the mark and of its rivals; an older file
        draws the mark's centroid and corner only.
    images : path-like or mapping camera name -> path-like
        The calibration inputs it was solved from: a session folder (as for
        :func:`~vessel4d.calibrate.stage.calibrate_folder`) or the per-camera
        mapping given to :func:`~vessel4d.calibrate.stage.calibrate_session`. Only
        the reference view (the first still) of every camera is read.
    corners_figure, rig_figure : path-like, optional
        Output PNGs; None skips one.
    synthetic : bool, optional
        Prefix the titles with ``SYNTHETIC:``; None: the session folder's
        ``metadata.yaml`` flag (False for a mapping), as the stage decides.

    Raises
    ------
    InputError
        A camera of the calibration missing from ``images``, or inputs whose content
        differs from the ones the calibration was solved from.
    """
    from vessel4d.errors import InputError
    from vessel4d.io import read_artifact, sha256_path
    from vessel4d.io.stills import camera_sources, folder_metadata, read_stills

    if corners_figure is None and rig_figure is None:
        return
    art = read_artifact(calibration, "calibration")
    names = [str(n) for n in art["camera_names"]]
    if isinstance(images, Mapping):
        sources = {str(k): Path(v) for k, v in images.items()}
        synthetic = bool(synthetic)
    else:
        sources = camera_sources(images)
        if synthetic is None:
            synthetic = bool(folder_metadata(images).get("synthetic", False))
    missing = [n for n in names if n not in sources]
    if missing:
        raise InputError(f"{calibration}: cameras {missing} have no calibration input in "
                         f"{images} (it has {sorted(sources)})")
    reference = []
    for name in names:
        recorded = art.inputs.get(f"images/{name}")
        # The figure shows the stills under the calibration's corners: they must be the
        # very inputs it was solved from.
        if recorded is not None and sha256_path(sources[name]) != recorded:
            raise InputError(f"{sources[name]}: not the calibration input of camera {name} "
                             f"that {calibration} was solved from (its content differs)")
        if corners_figure is not None:
            stills = read_stills(sources[name], camera=name,
                                 video_stride=int(art.params.get("video_stride", 20)))
            reference.append(stills[0][1])
    _draw(art.data, art.attrs, reference, corners_figure=corners_figure,
          rig_figure=rig_figure, synthetic=synthetic)
