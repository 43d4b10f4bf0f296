"""The calibrate stage: board views of every camera -> ``calibration.h5`` + ``cameras.csv``.

Per camera the reference view is detected, its mark searched for and its order
resolved; the colour of the board's first square is inferred from the marked (or
overridden) views of the whole rig, since the board is the same in every view; after
solving, :func:`~vessel4d.calibrate.plausibility.check_rig` rejects a physically
impossible rig unless it is accepted explicitly.

The stage draws no figure: ``calibration.h5`` holds what the corner and rig figures
show (corners, mark outlines, orders, flagged cameras, the cameras), and
:func:`vessel4d.calibrate.report.calibration_figures` draws them from it and the stills.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vessel4d.calibrate.board import Board
from vessel4d.calibrate.detect import Detection, detect_charuco, detect_corners
from vessel4d.calibrate.marker import agree_across_views, find_marker
from vessel4d.calibrate.order import (
    ORDERS,
    OrderResolution,
    apply_order,
    colour_candidates,
    first_square_vote,
    resolve_order,
)
from vessel4d.calibrate.plausibility import RigProblem, check_rig
from vessel4d.calibrate.settings import CalibrationSettings
from vessel4d.calibrate.solve import (
    Calibration,
    calibrate_cameras,
    refine_calibration,
    rms_per_camera,
    rms_per_view,
)
from vessel4d.calibrate.table import write_report_csv
from vessel4d.errors import InputError

__all__ = ["ImplausibleRigError", "SessionCalibration", "calibrate_folder",
           "calibrate_session", "calibrate_views", "calibration_attrs", "calibration_datasets",
           "camera_rows"]

log = logging.getLogger("vessel4d")


class ImplausibleRigError(InputError):
    """The solved rig is physically impossible (see :mod:`vessel4d.calibrate.plausibility`).

    Attributes
    ----------
    problems : list of RigProblem
    """

    def __init__(self, message: str, problems: Sequence[RigProblem]):
        super().__init__(message)
        self.problems = list(problems)


@dataclass(frozen=True)
class SessionCalibration:
    """Everything :func:`calibrate_views` found.

    Attributes
    ----------
    names : tuple of str, length C
    board : Board
        With the first-square colour the rig was solved with (inferred or given).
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
    grids : list (C) of ndarray, shape (ny, nx, 2)
        Reference-view corners in detection order, px.
    view_labels, view_detectors : list (C) of list (V_c) of str
        Name and succeeding detector of every view used.
    view_rms_px : list (C) of ndarray, shape (V_c,)
        RMS reprojection error of every view used, px.
    first_square_votes : dict camera -> str or None
        Colour of board square (0, 0) each marked or overridden camera sees.
    first_square_source : str
        ``"inferred"`` (majority of the votes) or ``"given"``.
    problems : tuple of RigProblem
        Plausibility problems (non-empty only when accepted explicitly).
    """

    names: tuple[str, ...]
    board: Board
    calibration: Calibration
    image_points: list
    orders: list
    rms_px: np.ndarray
    image_size: np.ndarray
    refined: bool
    grids: list = dataclasses.field(default_factory=list)
    view_labels: list = dataclasses.field(default_factory=list)
    view_detectors: list = dataclasses.field(default_factory=list)
    view_rms_px: list = dataclasses.field(default_factory=list)
    first_square_votes: dict = dataclasses.field(default_factory=dict)
    first_square_source: str = "given"
    problems: tuple = ()

    def reprojected(self) -> np.ndarray:
        """Reference-view board corners reprojected per camera, shape (C, N, 2)."""
        obj = self.board.object_points()
        return np.stack([self.calibration.project(c, 0, obj) for c in range(len(self.names))])


def _detect(image: np.ndarray, board: Board) -> Detection | None:
    if board.kind == "charuco":
        return detect_charuco(image, board)
    return detect_corners(image, board.inner_corners)


def _order_extra_view(image: np.ndarray, grid: np.ndarray, board: Board,
                      reference: np.ndarray) -> np.ndarray:
    """Board-order corners of an extra view of the same camera.

    The mark decides when it is found; otherwise, among the orders the square
    colours allow, the one whose grid is closest, corner for corner, to the
    camera's reference grid (the board is moved and tilted between views, but not
    turned by 180 degrees in the image).
    """
    if board.marker is not None:
        finding = find_marker(image, grid, board)
        if finding.order is not None:
            return apply_order(grid, finding.order)
    candidates, _ = colour_candidates(image, grid, board)
    best = min(candidates,
               key=lambda o: float(np.sum((apply_order(grid, o) - reference) ** 2)))
    return apply_order(grid, best)


def _detect_camera(name: str, views: Sequence[np.ndarray], labels: Sequence[str],
                   board: Board) -> list[tuple[str, np.ndarray, Detection]]:
    """(label, image, detection) of every view of one camera in which the board is found.

    The reference view (the first) must show the board; an extra view without it is
    skipped with a warning.
    """
    if not views:
        raise InputError(f"camera {name}: no calibration views")
    size = views[0].shape[1::-1]
    detections = []
    for k, (label, image) in enumerate(zip(labels, views)):
        if image.shape[1::-1] != size:
            raise InputError(f"camera {name}: view {label} has size {image.shape[1::-1]}, "
                             f"the reference {size}")
        det = _detect(image, board)
        if det is None and k == 0:
            raise InputError(
                f"camera {name}: no {board.inner_corners[0]} x {board.inner_corners[1]} "
                f"inner-corner {board.kind} found in the reference view {labels[0]} "
                f"(expected the whole board in view; detectors tried: "
                f"{', '.join(_detectors_tried(board))})")
        if det is None:
            log.warning("camera %s: no board in %s; view skipped", name, label)
            continue
        detections.append((label, image, det))
    return detections


def _infer_first_square(votes: Mapping[str, str | None], board: Board, infer: bool
                        ) -> tuple[Board, str, list[str]]:
    """The rig's first-square colour from the cameras' votes, and the dissenters."""
    counts = Counter(v for v in votes.values() if v is not None)
    colour, source = board.first_square, "given"
    if infer and counts:
        ranked = counts.most_common()
        if len(ranked) > 1 and ranked[0][1] == ranked[1][1]:
            log.warning("the marked cameras disagree on the colour of the board's first "
                        "square (%s); keeping first_square=%s", dict(counts), colour)
        else:
            colour, source = ranked[0][0], "inferred"
            log.info("board square (0, 0) at the %s corner is %s in %d of %d marked or "
                     "overridden cameras", board.marker_corner, colour, ranked[0][1],
                     sum(counts.values()))
    elif infer:
        log.info("no camera has a mark or an override: the square colours are read with "
                 "first_square=%s as given", colour)
    dissent = sorted(n for n, v in votes.items() if v is not None and v != colour)
    return dataclasses.replace(board, first_square=colour), source, dissent


def _rig_message(problems: Sequence[RigProblem], names, centres, orders) -> str:
    lines = ["the solved rig is implausible:"]
    lines += [f"  - {p.message}; fix: {p.suggestion}" for p in problems]
    lines.append("  cameras: " + ", ".join(
        f"{n} at ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm [{o.order}, {o.source}]"
        for n, c, o in zip(names, centres, orders)))
    lines.append("  to keep this rig anyway, accept it explicitly (calibration "
                 "accept_implausible: true; CLI --accept-implausible)")
    return "\n".join(lines)


def calibrate_views(
    views: Mapping[str, Sequence[np.ndarray]],
    *,
    board: Board | None = None,
    order_overrides: Mapping[str, str] | None = None,
    infer_first_square: bool = True,
    intrinsics: str = CalibrationSettings.intrinsics,
    distortion: str = CalibrationSettings.distortion,
    fix_aspect_ratio: bool = CalibrationSettings.fix_aspect_ratio,
    refine: bool = CalibrationSettings.refine,
    accept_implausible: bool = CalibrationSettings.accept_implausible,
    min_camera_separation_mm: float = CalibrationSettings.min_camera_separation_mm,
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
    infer_first_square : bool
        Take the colour of board square (0, 0) from the views whose order the mark
        or an override fixes (majority), instead of ``board.first_square``; cameras
        that see the other colour are rig problems (``colours``).
    intrinsics, distortion, fix_aspect_ratio
        As in :func:`~vessel4d.calibrate.solve.calibrate_cameras`.
    refine : bool
        Run :func:`~vessel4d.calibrate.solve.refine_calibration` afterwards.
    accept_implausible : bool
        Keep a rig that fails :func:`~vessel4d.calibrate.plausibility.check_rig`
        (with warnings, and the problems recorded) instead of raising.
    min_camera_separation_mm : float
        Closest two camera centres may be, mm.
    labels : mapping camera -> sequence of str, optional
        Names of the views (file names) for error messages.
    progress : bool
        Show a tqdm bar over the cameras.

    Returns
    -------
    SessionCalibration

    Raises
    ------
    InputError
        No board in a camera's reference view, bad overrides, unequal view sizes.
    ImplausibleRigError
        The solved rig fails the plausibility checks and ``accept_implausible`` is
        False; the message names every camera concerned and the fix.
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
    chessboard = board.kind == "chessboard"
    # Pass 1: every view detected, every reference view's mark searched for.
    found: dict[str, list] = {}
    for name in tqdm(names, desc="calibrate: detect", disable=not progress, unit="camera"):
        cam_views = list(views[name])
        cam_labels = list((labels or {}).get(name, [f"view {k}" for k in range(len(cam_views))]))
        detections = _detect_camera(name, cam_views, cam_labels, board)
        marker = (find_marker(cam_views[0], detections[0][2].grid, board)
                  if chessboard and board.marker is not None else None)
        found[name] = [detections, marker, cam_views[0].shape[1::-1]]
    # Pass 2: one mark for the whole rig, then the first square's colour from the views
    # whose order is known.
    if chessboard and board.marker is not None:
        agreed = agree_across_views({n: found[n][1] for n in names},
                                    {n: found[n][0][0][2].grid for n in names}, board)
        for name in names:
            found[name][1] = agreed[name]
    votes: dict[str, str | None] = {}
    if chessboard:
        for name in names:
            detections, marker, _ = found[name]
            order = overrides.get(name) or (marker.order if marker is not None else None)
            if order is not None:
                votes[name] = first_square_vote(detections[0][1], detections[0][2].grid,
                                                order, board)
    board, square_source, dissent = _infer_first_square(votes, board, infer_first_square)
    for name in dissent:
        log.warning("camera %s: with its %s order, board square (0, 0) is %s, not %s as in "
                    "the rest of the rig", name,
                    "override" if name in overrides else "marked", votes[name],
                    board.first_square)
    # Pass 3: orders, then the solve.
    image_points, orders, sizes, grids, view_labels, view_detectors = [], [], [], [], [], []
    for name in names:
        detections, marker, size = found[name]
        label0, image0, det0 = detections[0]
        if chessboard:
            resolution = resolve_order(image0, det0.grid, board, override=overrides.get(name),
                                       marker=marker, camera=name)
        else:
            # ChArUco corner ids fix the order; an override still wins (and says so).
            override = overrides.get(name)
            resolution = OrderResolution(override or "identity",
                                         "override" if override else "unique",
                                         ("identity",), float("nan"))
        reference = apply_order(det0.grid, resolution.order)
        pts = [reference.reshape(-1, 2)]
        for _, image, det in detections[1:]:
            pts.append(det.corners if not chessboard else
                       _order_extra_view(image, det.grid, board, reference).reshape(-1, 2))
        log.info("camera %s: %d views, order %s (%s), detectors %s", name, len(pts),
                 resolution.order, resolution.source,
                 ", ".join(f"{lab}: {det.method}" for lab, _, det in detections))
        image_points.append(pts)
        orders.append(resolution)
        sizes.append(size)
        grids.append(det0.grid)
        view_labels.append([lab for lab, _, _ in detections])
        view_detectors.append([det.method for _, _, det in detections])
    obj = board.object_points()
    sizes = np.asarray(sizes, dtype=np.int64)
    cal = calibrate_cameras(image_points, obj, sizes, intrinsics=intrinsics,
                            distortion=distortion, fix_aspect_ratio=fix_aspect_ratio)
    if refine:
        cal = refine_calibration(cal, image_points, obj)
    view_rms = rms_per_view(cal, image_points, obj)
    rms = rms_per_camera(cal, image_points, obj)
    problems = check_rig(
        names, cal.centers(), grids, [o.order for o in orders],
        [o.candidates for o in orders], obj, cal.K, cal.dist, view_rms_px=view_rms,
        shared=cal.mode == "shared", colour_conflicts=dissent,
        first_square=board.first_square, min_separation_mm=min_camera_separation_mm)
    if problems:
        message = _rig_message(problems, names, cal.centers(), orders)
        if dissent and square_source == "given":
            message += (f"\n  {len(dissent)} of {len([v for v in votes.values() if v])} "
                        f"marked or overridden cameras see board square (0, 0) "
                        f"{'white' if board.first_square == 'black' else 'black'}: if the "
                        f"board's first_square ({board.first_square}) is wrong, set "
                        f"first_square: auto")
        if not accept_implausible:
            raise ImplausibleRigError("calibration: " + message, problems)
        log.warning("ACCEPTED explicitly (accept_implausible): %s", message)
    return SessionCalibration(names, board, cal, image_points, orders, rms, sizes,
                              bool(refine), grids, view_labels, view_detectors, view_rms,
                              votes, square_source, tuple(problems))


def _marker_corner_uv(resolution: OrderResolution) -> np.ndarray:
    return (np.full(2, np.nan) if resolution.marker is None
            else np.asarray(resolution.marker.corner_uv, dtype=np.float64))


def _detectors_tried(board: Board) -> tuple[str, ...]:
    from vessel4d.calibrate.detect import DETECTORS

    return ("charuco",) if board.kind == "charuco" else DETECTORS


def calibrate_session(
    images: Mapping[str, str | os.PathLike],
    out: str | os.PathLike,
    *,
    inner_corners: tuple[int, int] = CalibrationSettings.inner_corners,
    square_mm: float = CalibrationSettings.square_mm,
    first_square: str = CalibrationSettings.first_square,
    marker: str | None = None,
    marker_corner: str = CalibrationSettings.marker_corner,
    board_type: str = CalibrationSettings.board_type,
    aruco_dictionary: str = CalibrationSettings.aruco_dictionary,
    aruco_marker_mm: float | None = CalibrationSettings.aruco_marker_mm,
    order_overrides: Mapping[str, str] | None = None,
    intrinsics: str = CalibrationSettings.intrinsics,
    distortion: str = CalibrationSettings.distortion,
    fix_aspect_ratio: bool = CalibrationSettings.fix_aspect_ratio,
    refine: bool = CalibrationSettings.refine,
    accept_implausible: bool = CalibrationSettings.accept_implausible,
    min_camera_separation_mm: float = CalibrationSettings.min_camera_separation_mm,
    video_stride: int = CalibrationSettings.video_stride,
    report_csv: str | os.PathLike | None = None,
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
    first_square : {"auto", "black", "white"}
        Colour of the square at the board's (-x, -y) corner (the corner the marker
        names as ``"first"``); ``"auto"`` infers it from the views whose order the
        mark or an override fixes (the board is the same in every view).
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
    accept_implausible : bool
        Keep a rig that fails the plausibility checks (two cameras in one place, a
        camera on the wrong side of the board, a view far off the shared model)
        instead of stopping with an error; the problems are recorded.
    min_camera_separation_mm : float
        Closest two camera centres may be, mm.
    video_stride : int
        Frame step for video inputs.
    report_csv : path-like, optional
        Per-camera table (``cameras.csv``, :mod:`vessel4d.calibrate.table`); skipped
        when None. The figures are drawn from ``out`` by
        :func:`vessel4d.calibrate.report.calibration_figures`.
    progress : bool
        Show progress bars.

    Returns
    -------
    pathlib.Path
        ``out``.
    """
    from vessel4d.io import write_artifact
    from vessel4d.io.stills import read_stills

    if first_square not in ("auto", "black", "white"):
        raise InputError(f"first_square must be 'auto', 'black' or 'white', got "
                         f"{first_square!r}")
    board = Board(inner_corners=tuple(inner_corners), square_mm=square_mm,
                  first_square="black" if first_square == "auto" else first_square,
                  marker=marker, marker_corner=marker_corner,
                  kind=board_type, aruco_dictionary=aruco_dictionary,
                  aruco_marker_mm=aruco_marker_mm)
    views, labels = {}, {}
    for name, source in images.items():
        stills = read_stills(source, camera=str(name), video_stride=video_stride)
        labels[str(name)] = [f"{Path(source)}:{label}" if Path(source).is_dir() or
                             "#" in label else str(source) for label, _ in stills]
        views[str(name)] = [img for _, img in stills]
    result = calibrate_views(views, board=board, order_overrides=order_overrides,
                             infer_first_square=first_square == "auto",
                             intrinsics=intrinsics, distortion=distortion,
                             fix_aspect_ratio=fix_aspect_ratio, refine=refine,
                             accept_implausible=accept_implausible,
                             min_camera_separation_mm=min_camera_separation_mm, labels=labels,
                             progress=progress)
    params = {
        "inner_corners": list(result.board.inner_corners), "square_mm": result.board.square_mm,
        "first_square": first_square, "marker": marker, "marker_corner": marker_corner,
        "board_type": board_type, "aruco_dictionary": aruco_dictionary,
        "aruco_marker_mm": aruco_marker_mm,
        "order_overrides": dict(sorted((order_overrides or {}).items())),
        "intrinsics": intrinsics, "distortion": distortion,
        "fix_aspect_ratio": bool(fix_aspect_ratio), "refine": bool(refine),
        "accept_implausible": bool(accept_implausible),
        "min_camera_separation_mm": float(min_camera_separation_mm),
        "video_stride": int(video_stride),
    }
    write_artifact(out, "calibration", calibration_datasets(result), params=params,
                   inputs={f"images/{name}": source for name, source in images.items()},
                   attrs=calibration_attrs(result))
    if report_csv is not None:
        write_report_csv(report_csv, camera_rows(result))
    return Path(out)


def calibration_datasets(result: SessionCalibration) -> dict[str, object]:
    """The datasets of ``calibration.h5`` (format ``calibration``) of a calibration.

    Parameters
    ----------
    result : SessionCalibration

    Returns
    -------
    dict
        Dataset name -> array (or list of str), as
        :func:`~vessel4d.io.write_artifact` takes them. Besides the cameras, what
        the corner figure shows: reference-view corners (detected, reprojected), the
        detector, order and its source, and with a marker search the mark's centroid
        and corner and the outlines of its blobs and of the rival blobs
        (``marker/outline_*``: one row per outline, its points consecutive in
        ``marker/outline_uv``; per camera the mark's blobs first).
    """
    cal = result.calibration
    data = {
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
        "board/corners": result.board.object_points(),
        "corners/detected": np.stack([p[0] for p in result.image_points]),
        "corners/reprojected": result.reprojected(),
        "detector": [d[0] for d in result.view_detectors],
        "marker/centroid_uv": np.stack([o.marker_uv for o in result.orders]),
        "marker/corner_uv": np.stack([_marker_corner_uv(o) for o in result.orders]),
        "views/camera": np.concatenate([[c] * len(v) for c, v in
                                        enumerate(result.view_labels)]).astype(np.int32),
        "views/label": [lab for v in result.view_labels for lab in v],
        "views/detector": [d for v in result.view_detectors for d in v],
        "views/rms_px": np.concatenate(result.view_rms_px),
    }
    if any(o.marker is not None for o in result.orders):
        outlines = [(c, chosen, np.asarray(blob.contour, dtype=np.float64).reshape(-1, 2))
                    for c, o in enumerate(result.orders) if o.marker is not None
                    for chosen, group in ((True, o.marker.blobs), (False, o.marker.ignored))
                    for blob in group]
        data.update({
            "marker/outline_camera": np.array([c for c, _, _ in outlines], dtype=np.int32),
            "marker/outline_chosen": np.array([k for _, k, _ in outlines], dtype=bool),
            "marker/outline_points": np.array([len(p) for _, _, p in outlines],
                                              dtype=np.int32),
            "marker/outline_uv": (np.concatenate([p for _, _, p in outlines]) if outlines
                                  else np.zeros((0, 2))),
        })
    return data


def calibration_attrs(result: SessionCalibration) -> dict[str, object]:
    """The root attributes of ``calibration.h5`` of a calibration (besides the common ones).

    Parameters
    ----------
    result : SessionCalibration

    Returns
    -------
    dict
        ``board`` (JSON), ``intrinsics_mode``, ``distortion_model``, ``refined``,
        ``first_square_source`` and ``plausibility`` (JSON list of the accepted
        problems, whose cameras the figures flag).
    """
    cal = result.calibration
    return {"board": result.board.to_json(), "intrinsics_mode": cal.mode,
            "distortion_model": cal.distortion, "refined": bool(result.refined),
            "first_square_source": result.first_square_source,
            "plausibility": json.dumps([p.as_dict() for p in result.problems], sort_keys=True)}


def camera_rows(result: SessionCalibration) -> list[dict]:
    """One row per camera (the columns of :data:`vessel4d.calibrate.report.CSV_COLUMNS`).

    Parameters
    ----------
    result : SessionCalibration

    Returns
    -------
    list of dict
    """
    centres = result.calibration.centers()
    rows = []
    for c, n in enumerate(result.names):
        mark = result.orders[c].marker
        rows.append({
            "camera": n, "rms_px": float(result.rms_px[c]),
            "center_x_mm": float(centres[c, 0]), "center_y_mm": float(centres[c, 1]),
            "center_z_mm": float(centres[c, 2]),
            "distance_to_board_origin_mm": float(np.linalg.norm(centres[c])),
            "corner_order": result.orders[c].order,
            "order_source": result.orders[c].source,
            "n_views": len(result.image_points[c]),
            "detector": result.view_detectors[c][0],
            "marker": "-" if mark is None else mark.status,
            "marker_distance_squares": (float("nan") if mark is None
                                        else mark.distance_squares),
            "first_square_seen": result.first_square_votes.get(n) or "-",
            "problems": ";".join(p.check for p in result.problems if n in p.cameras) or "-"})
    return rows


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
        Keywords of :func:`calibrate_session`.

    Returns
    -------
    pathlib.Path
    """
    from vessel4d.io.stills import camera_sources

    return calibrate_session(camera_sources(folder), out, **options)
