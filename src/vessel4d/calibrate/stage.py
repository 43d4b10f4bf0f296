"""The calibrate stage: board views of every camera -> ``calibration.h5`` + report."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vessel4d.calibrate.board import Board
from vessel4d.calibrate.detect import detect_charuco, detect_corners
from vessel4d.calibrate.order import (
    ORDERS,
    OrderResolution,
    apply_order,
    colour_candidates,
    marker_scores,
    resolve_order,
)
from vessel4d.calibrate.solve import (
    Calibration,
    calibrate_cameras,
    refine_calibration,
    rms_per_camera,
)
from vessel4d.errors import InputError

__all__ = ["SessionCalibration", "calibrate_folder", "calibrate_session", "calibrate_views",
           "write_report"]

log = logging.getLogger("vessel4d")


@dataclass(frozen=True)
class SessionCalibration:
    """Everything :func:`calibrate_views` found.

    Attributes
    ----------
    names : tuple of str, length C
    board : Board
    calibration : Calibration
    image_points : list (C) of list (V_c) of ndarray, shape (N, 2)
        Detected corners in board order, px.
    orders : list (C) of OrderResolution
        How each camera's reference-view order was resolved.
    rms_px : ndarray, shape (C,)
        True RMS reprojection error over all views of each camera, px.
    image_size : ndarray, shape (C, 2)
        ``(width, height)``, px.
    refined : bool
    """

    names: tuple[str, ...]
    board: Board
    calibration: Calibration
    image_points: list
    orders: list
    rms_px: np.ndarray
    image_size: np.ndarray
    refined: bool

    def reprojected(self) -> np.ndarray:
        """Reference-view board corners reprojected per camera, shape (C, N, 2)."""
        obj = self.board.object_points()
        return np.stack([self.calibration.project(c, 0, obj) for c in range(len(self.names))])


def _detect(image: np.ndarray, board: Board):
    if board.kind == "charuco":
        return detect_charuco(image, board)
    return detect_corners(image, board.inner_corners)


def _order_extra_view(image: np.ndarray, grid: np.ndarray, board: Board,
                      reference: np.ndarray) -> np.ndarray:
    """Board-order corners of an extra view of the same camera.

    The marker decides when it is found; otherwise, among the orders the square
    colours allow, the one whose grid is closest, corner for corner, to the
    camera's reference grid (the board is moved and tilted between views, but not
    turned by 180 degrees in the image).
    """
    if board.marker is not None:
        scores, _ = marker_scores(image, grid, board)
        ranked = sorted((s, o) for o, s in scores.items() if np.isfinite(s))
        if ranked and ranked[-1][0] >= 0.5 and (len(ranked) < 2 or ranked[-2][0] < 0.25):
            return apply_order(grid, ranked[-1][1])
    candidates, _ = colour_candidates(image, grid, board)
    best = min(candidates,
               key=lambda o: float(np.sum((apply_order(grid, o) - reference) ** 2)))
    return apply_order(grid, best)


def calibrate_views(
    views: Mapping[str, Sequence[np.ndarray]],
    *,
    board: Board | None = None,
    order_overrides: Mapping[str, str] | None = None,
    intrinsics: str = "auto",
    distortion: str = "plain5",
    fix_aspect_ratio: bool = True,
    refine: bool = False,
    labels: Mapping[str, Sequence[str]] | None = None,
    progress: bool = True,
) -> SessionCalibration:
    """Calibrate a rig from in-memory board views.

    Parameters
    ----------
    views : mapping camera name -> sequence of ndarray (H, W, 3) uint8
        Board views per camera; the first is the reference pose (world frame).
        Cameras keep the mapping's order.
    board : Board, optional
        Default: the authors' 7 x 5 inner-corner board, 7.74375 mm, no marker.
    order_overrides : mapping camera -> order, optional
        Explicit reference-view orders (:data:`~vessel4d.calibrate.order.ORDERS`).
    intrinsics, distortion, fix_aspect_ratio
        As in :func:`~vessel4d.calibrate.solve.calibrate_cameras`.
    refine : bool
        Run :func:`~vessel4d.calibrate.solve.refine_calibration` afterwards.
    labels : mapping camera -> sequence of str, optional
        Names of the views (file names) for error messages.
    progress : bool
        Show a tqdm bar over the cameras.

    Returns
    -------
    SessionCalibration
    """
    board = board or Board()
    names = tuple(str(n) for n in views)
    overrides = dict(order_overrides or {})
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise InputError(f"order_overrides: unknown camera(s) {unknown}; the cameras are "
                         f"{list(names)}")
    for cam, order in overrides.items():
        if order not in ORDERS:
            raise InputError(f"order_overrides[{cam!r}]: unknown corner order {order!r}; "
                             f"expected one of {list(ORDERS)}")
    image_points, orders, sizes = [], [], []
    for name in tqdm(names, desc="calibrate: detect", disable=not progress, unit="camera"):
        cam_views = list(views[name])
        cam_labels = list((labels or {}).get(name, [f"view {k}" for k in range(len(cam_views))]))
        if not cam_views:
            raise InputError(f"camera {name}: no calibration views")
        size = cam_views[0].shape[1::-1]
        det = _detect(cam_views[0], board)
        if det is None:
            raise InputError(
                f"camera {name}: no {board.inner_corners[0]} x {board.inner_corners[1]} "
                f"inner-corner {board.kind} found in the reference view {cam_labels[0]} "
                "(expected the whole board in view)")
        if board.kind == "charuco":
            # Corner ids fix the order; an override still wins (and says so).
            override = overrides.get(name)
            resolution = OrderResolution(override or "identity",
                                         "override" if override else "unique",
                                         ("identity",), float("nan"))
        else:
            resolution = resolve_order(cam_views[0], det.grid, board,
                                       override=overrides.get(name), camera=name)
        reference = apply_order(det.grid, resolution.order)
        pts = [reference.reshape(-1, 2)]
        for k in range(1, len(cam_views)):
            if cam_views[k].shape[1::-1] != size:
                raise InputError(f"camera {name}: view {cam_labels[k]} has size "
                                 f"{cam_views[k].shape[1::-1]}, the reference {size}")
            extra = _detect(cam_views[k], board)
            if extra is None:
                log.warning("camera %s: no board in %s; view skipped", name, cam_labels[k])
                continue
            if board.kind == "charuco":
                pts.append(extra.corners)
            else:
                pts.append(_order_extra_view(cam_views[k], extra.grid, board,
                                             reference).reshape(-1, 2))
        log.info("camera %s: %d views, order %s (%s), detector %s", name, len(pts),
                 resolution.order, resolution.source, det.method)
        image_points.append(pts)
        orders.append(resolution)
        sizes.append(size)
    obj = board.object_points()
    sizes = np.asarray(sizes, dtype=np.int64)
    cal = calibrate_cameras(image_points, obj, sizes, intrinsics=intrinsics,
                            distortion=distortion, fix_aspect_ratio=fix_aspect_ratio)
    if refine:
        cal = refine_calibration(cal, image_points, obj)
    rms = rms_per_camera(cal, image_points, obj)
    return SessionCalibration(names, board, cal, image_points, orders, rms, sizes, bool(refine))


def calibrate_session(
    images: Mapping[str, str | os.PathLike],
    out: str | os.PathLike,
    *,
    inner_corners: tuple[int, int] = (7, 5),
    square_mm: float = 7.74375,
    first_square: str = "black",
    marker: str | None = None,
    marker_corner: str = "first",
    board_type: str = "chessboard",
    aruco_dictionary: str = "DICT_4X4_50",
    aruco_marker_mm: float | None = None,
    order_overrides: Mapping[str, str] | None = None,
    intrinsics: str = "auto",
    distortion: str = "plain5",
    fix_aspect_ratio: bool = True,
    refine: bool = False,
    video_stride: int = 20,
    corners_figure: str | os.PathLike | None = None,
    rig_figure: str | os.PathLike | None = None,
    report_csv: str | os.PathLike | None = None,
    synthetic: bool = False,
    progress: bool = True,
) -> Path:
    """Calibrate one rig session from calibration images and write ``calibration.h5``.

    Parameters
    ----------
    images : mapping camera name -> path-like
        Per camera an image file, a folder of images (sorted by name; the first is
        the reference pose) or a video (every ``video_stride``-th frame; frame 0 is
        the reference pose). Cameras keep the mapping's order.
    out : path-like
        Output ``calibration.h5``.
    inner_corners : (int, int)
        Inner corners along the board x and y (8 x 6 squares -> (7, 5)).
    square_mm : float
        Square side in mm: the metric scale of the world frame.
    first_square : {"black", "white"}
        Colour of the square at the board's (-x, -y) corner.
    marker : str, optional
        Colour name of the orientation dot (``"blue"``, ``"red"``, ``"green"``, ...).
    marker_corner : str
        Outer corner the dot marks: ``"first"`` (next to corner 0), ``"x_end"``,
        ``"y_end"`` or ``"last"``.
    board_type : {"chessboard", "charuco"}
        ``charuco``: an OpenCV ChArUco board with ``inner_corners + 1`` squares
        (corner ids make the order unambiguous, ``order_source = "unique"``).
    aruco_dictionary : str
        ``cv2.aruco`` dictionary name of a ChArUco board.
    aruco_marker_mm : float, optional
        ArUco marker side of a ChArUco board (default 0.75 x ``square_mm``).
    order_overrides : mapping camera -> order, optional
        ``identity``, ``rot180``, ``flip_lr`` or ``flip_ud`` per camera.
    intrinsics : {"auto", "shared", "per-camera"}
    distortion : {"plain5", "none", "radial1", "radial2", "rational8"}
    fix_aspect_ratio : bool
        Square pixels (fx = fy).
    refine : bool
        Joint least-squares refinement of everything.
    video_stride : int
        Frame step for video inputs.
    corners_figure, rig_figure, report_csv : path-like, optional
        Report outputs (PNG, PNG, CSV); skipped when None.
    synthetic : bool
        Prefix figure titles with ``SYNTHETIC:``.
    progress : bool
        Show progress bars.

    Returns
    -------
    pathlib.Path
        ``out``.
    """
    from vessel4d.io import write_artifact
    from vessel4d.io.stills import read_stills

    board = Board(inner_corners=tuple(inner_corners), square_mm=square_mm,
                  first_square=first_square, marker=marker, marker_corner=marker_corner,
                  kind=board_type, aruco_dictionary=aruco_dictionary,
                  aruco_marker_mm=aruco_marker_mm)
    views, labels = {}, {}
    for name, source in images.items():
        stills = read_stills(source, camera=str(name), video_stride=video_stride)
        labels[str(name)] = [f"{Path(source)}:{label}" if Path(source).is_dir() or
                             "#" in label else str(source) for label, _ in stills]
        views[str(name)] = [img for _, img in stills]
    result = calibrate_views(views, board=board, order_overrides=order_overrides,
                             intrinsics=intrinsics, distortion=distortion,
                             fix_aspect_ratio=fix_aspect_ratio, refine=refine, labels=labels,
                             progress=progress)
    cal = result.calibration
    obj = board.object_points()
    detected = np.stack([p[0] for p in result.image_points])
    reprojected = result.reprojected()
    params = {
        "inner_corners": list(board.inner_corners), "square_mm": board.square_mm,
        "first_square": first_square, "marker": marker, "marker_corner": marker_corner,
        "board_type": board_type, "aruco_dictionary": aruco_dictionary,
        "aruco_marker_mm": aruco_marker_mm,
        "order_overrides": dict(sorted((order_overrides or {}).items())),
        "intrinsics": intrinsics, "distortion": distortion,
        "fix_aspect_ratio": bool(fix_aspect_ratio), "refine": bool(refine),
        "video_stride": int(video_stride),
    }
    write_artifact(
        out, "calibration",
        {
            "camera_names": list(result.names),
            "K": cal.K,
            "dist": cal.dist,
            "R_cam_world": cal.R_cam_world,
            "t_cam_world": cal.t_cam_world,
            "image_size": result.image_size,
            "rms_px": result.rms_px,
            "n_views": [len(p) for p in result.image_points],
            "intrinsics_group": cal.group,
            "corner_order": [o.order for o in result.orders],
            "order_source": [o.source for o in result.orders],
            "board/corners": obj,
            "corners/detected": detected,
            "corners/reprojected": reprojected,
        },
        params=params,
        inputs={f"images/{name}": source for name, source in images.items()},
        attrs={"board": board.to_json(), "intrinsics_mode": cal.mode,
               "distortion_model": cal.distortion, "refined": bool(refine)},
    )
    write_report(result, [views[n][0] for n in result.names], corners_figure=corners_figure,
                 rig_figure=rig_figure, report_csv=report_csv, synthetic=synthetic)
    return Path(out)


def write_report(
    result: SessionCalibration,
    reference_images: Sequence[np.ndarray],
    *,
    corners_figure=None,
    rig_figure=None,
    report_csv=None,
    synthetic: bool = False,
) -> None:
    """Write the corner figure, rig figure and per-camera CSV of a calibration.

    Parameters
    ----------
    result : SessionCalibration
    reference_images : sequence (C) of ndarray, shape (H, W, 3), uint8
    corners_figure, rig_figure, report_csv : path-like or None
        Outputs; None skips one.
    synthetic : bool
        Prefix figure titles with ``SYNTHETIC:``.
    """
    from vessel4d.calibrate import report

    cal = result.calibration
    prefix = "SYNTHETIC: " if synthetic else ""
    centres = cal.centers()
    if corners_figure is not None:
        labels = [f"{r:.3f} px\n{o.order} ({o.source})"
                  for r, o in zip(result.rms_px, result.orders)]
        report.plot_corners(
            reference_images, result.names, np.stack([p[0] for p in result.image_points]),
            result.reprojected(), corners_figure,
            marker_uv=np.stack([o.marker_uv for o in result.orders]), labels=labels,
            title=prefix + "Calibration: detected (o), reprojected (+), first corner (square), "
                           "marker (ring)")
    if rig_figure is not None:
        half = result.board.half_extent_mm()
        outline = np.array([[-half[0], -half[1], 0], [half[0], -half[1], 0],
                            [half[0], half[1], 0], [-half[0], half[1], 0]])
        report.plot_rig(cal.K, cal.R_cam_world, cal.t_cam_world, result.image_size,
                        result.names, result.board.object_points(), rig_figure,
                        board_outline=outline,
                        title=prefix + "Calibrated rig (world = board at reference pose, mm)")
    if report_csv is not None:
        rows = [{"camera": n, "rms_px": float(result.rms_px[c]),
                 "center_x_mm": float(centres[c, 0]), "center_y_mm": float(centres[c, 1]),
                 "center_z_mm": float(centres[c, 2]),
                 "distance_to_board_origin_mm": float(np.linalg.norm(centres[c])),
                 "corner_order": result.orders[c].order,
                 "order_source": result.orders[c].source,
                 "n_views": len(result.image_points[c])}
                for c, n in enumerate(result.names)]
        report.write_report_csv(report_csv, rows)


def calibrate_folder(folder: str | os.PathLike, out: str | os.PathLike, **options) -> Path:
    """:func:`calibrate_session` over a session folder's per-camera inputs.

    Parameters
    ----------
    folder : path-like
        One image/video ``<camera>.<ext>`` or sub-folder ``<camera>/`` per camera
        (see :func:`vessel4d.io.stills.camera_sources`).
    out : path-like
        Output ``calibration.h5``.
    **options
        Keywords of :func:`calibrate_session`. ``synthetic`` defaults to the
        folder's ``metadata.yaml`` flag (the synthetic generator sets it), so the
        figures of rendered stills say SYNTHETIC.

    Returns
    -------
    pathlib.Path
    """
    from vessel4d.io.stills import camera_sources, folder_metadata

    options.setdefault("synthetic", bool(folder_metadata(folder).get("synthetic", False)))
    return calibrate_session(camera_sources(folder), out, **options)
