"""Multi-camera chessboard calibration (``calibration.h5``).

Array-level pieces: :class:`Board`, :func:`detect_corners`, :func:`find_marker`,
:func:`resolve_order` (with :func:`apply_order`, :func:`colour_candidates`,
:func:`first_square_vote`, :func:`prior_order`), :func:`calibrate_cameras`,
:func:`refine_calibration`, :func:`rms_per_camera`, :func:`check_rig`,
:func:`calibrate_views`. File-level stage: :func:`calibrate_session`. See
``docs/calibration.md``.
"""

from vessel4d.calibrate.board import MARKER_CORNERS, MARKER_HUES, Board
from vessel4d.calibrate.detect import (
    DETECTORS,
    Detection,
    detect_charuco,
    detect_corners,
    planarity_residual,
    subpixel_window,
)
from vessel4d.calibrate.marker import MarkerBlob, MarkerFinding, find_marker, marker_mask
from vessel4d.calibrate.order import (
    ORDERS,
    OrderResolution,
    apply_order,
    colour_candidates,
    first_square_vote,
    order_handedness,
    prior_order,
    resolve_order,
)
from vessel4d.calibrate.plausibility import RigProblem, check_rig
from vessel4d.calibrate.solve import (
    DISTORTION_MODELS,
    Calibration,
    calibrate_cameras,
    refine_calibration,
    rms_per_camera,
    rms_per_view,
)
from vessel4d.calibrate.stage import (
    ImplausibleRigError,
    SessionCalibration,
    calibrate_folder,
    calibrate_session,
    calibrate_views,
    camera_rows,
    write_report,
)

__all__ = [
    "DETECTORS",
    "DISTORTION_MODELS",
    "MARKER_CORNERS",
    "MARKER_HUES",
    "ORDERS",
    "Board",
    "Calibration",
    "Detection",
    "ImplausibleRigError",
    "MarkerBlob",
    "MarkerFinding",
    "OrderResolution",
    "RigProblem",
    "SessionCalibration",
    "apply_order",
    "calibrate_cameras",
    "calibrate_folder",
    "calibrate_session",
    "calibrate_views",
    "camera_rows",
    "check_rig",
    "colour_candidates",
    "detect_charuco",
    "detect_corners",
    "find_marker",
    "first_square_vote",
    "marker_mask",
    "order_handedness",
    "planarity_residual",
    "prior_order",
    "refine_calibration",
    "resolve_order",
    "rms_per_camera",
    "rms_per_view",
    "subpixel_window",
    "write_report",
]
