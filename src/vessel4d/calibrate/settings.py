"""Tuning parameters of the rig calibration (config section ``calibration``).

The board fields default to the paper's board (:class:`vessel4d.calibrate.board.Board`);
the session-specific ones (the marker colour, per-camera order overrides, and an
``accept_implausible`` override) are columns of the session sheet, not fields here.
"""

from __future__ import annotations

from dataclasses import dataclass

from vessel4d.calibrate.board import MARKER_CORNERS, Board
from vessel4d.settings import setting

__all__ = ["CalibrationSettings", "inner_corners_argument"]


def inner_corners_argument(text: str) -> tuple[int, int]:
    """``"7x5"`` -> ``(7, 5)``: inner corners along x and y (CLI form)."""
    import argparse

    try:
        cols, rows = (int(part) for part in str(text).lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--board must be INNERxINNER corners such as 7x5, got {text!r}") from None
    return cols, rows


@dataclass(frozen=True)
class CalibrationSettings:
    """Keywords of :func:`vessel4d.calibrate.calibrate_session` that a study sets once."""

    inner_corners: tuple[int, int] = setting(
        Board.inner_corners, "inner corners along x and y, e.g. 7x5 (8 x 6 squares)",
        flag="--board", parse=inner_corners_argument)
    square_mm: float = setting(Board.square_mm,
                               "square side, mm: the metric scale of the calibration")
    first_square: str = setting(
        "auto", "colour of the square at the board's (-x, -y) corner (auto: read from the "
        "marked views)", choices=("auto", "black", "white"))
    board_type: str = setting(Board.kind, "plain chessboard or OpenCV ChArUco board",
                              choices=("chessboard", "charuco"))
    aruco_dictionary: str = setting(Board.aruco_dictionary,
                                    "cv2.aruco dictionary of a ChArUco board")
    aruco_marker_mm: float | None = setting(
        None, "ArUco marker side of a ChArUco board, mm (none: 0.75 of the square)",
        parse=float)
    marker_corner: str = setting(Board.marker_corner,
                                 "outer corner the orientation dot sits beyond",
                                 choices=tuple(MARKER_CORNERS))
    fix_aspect_ratio: bool = setting(
        True, "square pixels (fx = fy): needed for accurate single-view calibrations")
    video_stride: int = setting(20, "video inputs: every n-th frame is a board view")
    intrinsics: str = setting(
        "auto", "auto: shared when every camera sees one pose, else per camera",
        choices=("auto", "shared", "per-camera"))
    distortion: str = setting("plain5", "lens distortion model (plain5: k1 k2 p1 p2 k3)",
                              choices=("none", "radial1", "radial2", "plain5", "rational8"))
    refine: bool = setting(False, "joint least-squares refinement of all cameras")
    accept_implausible: bool = setting(
        False, "keep a rig that fails the plausibility checks (two cameras in one place, a "
        "camera on the wrong side of the board, a view far off the shared model) instead "
        "of stopping with an error")
    min_camera_separation_mm: float = setting(
        5.0, "closest two camera centres may be, mm")
