"""Multi-camera chessboard calibration (``calibration.h5``).

Array-level pieces: :class:`Board`, :func:`detect_corners`, :func:`resolve_order`
(with :func:`apply_order`, :func:`colour_candidates`, :func:`marker_scores`,
:func:`prior_order`), :func:`calibrate_cameras`, :func:`refine_calibration`,
:func:`rms_per_camera`, :func:`calibrate_views`. File-level stage:
:func:`calibrate_session`. See ``docs/calibration.md``.
"""

from vessel4d.calibrate.board import MARKER_CORNERS, MARKER_HUES, Board
from vessel4d.calibrate.detect import (
    Detection,
    detect_charuco,
    detect_corners,
    planarity_residual,
    subpixel_window,
)
from vessel4d.calibrate.order import (
    ORDERS,
    OrderResolution,
    apply_order,
    board_homography,
    colour_candidates,
    marker_scores,
    prior_order,
    resolve_order,
)
from vessel4d.calibrate.solve import (
    DISTORTION_MODELS,
    Calibration,
    calibrate_cameras,
    refine_calibration,
    rms_per_camera,
)
from vessel4d.calibrate.stage import (
    SessionCalibration,
    calibrate_folder,
    calibrate_session,
    calibrate_views,
    write_report,
)

__all__ = [
    "DISTORTION_MODELS",
    "MARKER_CORNERS",
    "MARKER_HUES",
    "ORDERS",
    "Board",
    "Calibration",
    "Detection",
    "OrderResolution",
    "SessionCalibration",
    "apply_order",
    "board_homography",
    "calibrate_cameras",
    "calibrate_folder",
    "calibrate_session",
    "calibrate_views",
    "colour_candidates",
    "detect_charuco",
    "detect_corners",
    "marker_scores",
    "planarity_residual",
    "prior_order",
    "refine_calibration",
    "resolve_order",
    "rms_per_camera",
    "subpixel_window",
    "write_report",
]
