"""Multi-camera chessboard calibration (``calibration.h5``).

Array-level pieces: :class:`Board`, :func:`detect_corners`, :func:`find_marker`,
:func:`resolve_order` (with :func:`apply_order`, :func:`colour_candidates`,
:func:`first_square_vote`, :func:`prior_order`), :func:`calibrate_cameras`,
:func:`refine_calibration`, :func:`rms_per_camera`, :func:`check_rig`,
:func:`calibrate_views`. File-level stage: :func:`calibrate_session` (with
:func:`calibration_datasets`, :func:`calibration_attrs`). The figures are drawn from
``calibration.h5`` by :mod:`vessel4d.calibrate.report`, which this package does not
import (it plots). See ``docs/calibration.md``.
"""

from vessel4d.lazy import lazy_exports

# Loaded on first access, so that importing one submodule does not load them all.
_LAZY_EXPORTS = {
    "Board": "vessel4d.calibrate.board",
    "Calibration": "vessel4d.calibrate.solve",
    "DETECTORS": "vessel4d.calibrate.detect",
    "DISTORTION_MODELS": "vessel4d.calibrate.solve",
    "Detection": "vessel4d.calibrate.detect",
    "ImplausibleRigError": "vessel4d.calibrate.stage",
    "MARKER_CORNERS": "vessel4d.calibrate.board",
    "MARKER_HUES": "vessel4d.calibrate.board",
    "MarkerBlob": "vessel4d.calibrate.marker",
    "MarkerFinding": "vessel4d.calibrate.marker",
    "ORDERS": "vessel4d.calibrate.order",
    "OrderResolution": "vessel4d.calibrate.order",
    "RigProblem": "vessel4d.calibrate.plausibility",
    "SessionCalibration": "vessel4d.calibrate.stage",
    "apply_order": "vessel4d.calibrate.order",
    "calibrate_cameras": "vessel4d.calibrate.solve",
    "calibrate_folder": "vessel4d.calibrate.stage",
    "calibrate_session": "vessel4d.calibrate.stage",
    "calibrate_views": "vessel4d.calibrate.stage",
    "calibration_attrs": "vessel4d.calibrate.stage",
    "calibration_datasets": "vessel4d.calibrate.stage",
    "camera_rows": "vessel4d.calibrate.stage",
    "check_rig": "vessel4d.calibrate.plausibility",
    "colour_candidates": "vessel4d.calibrate.order",
    "detect_charuco": "vessel4d.calibrate.detect",
    "detect_corners": "vessel4d.calibrate.detect",
    "find_marker": "vessel4d.calibrate.marker",
    "first_square_vote": "vessel4d.calibrate.order",
    "marker_mask": "vessel4d.calibrate.marker",
    "order_handedness": "vessel4d.calibrate.order",
    "planarity_residual": "vessel4d.calibrate.detect",
    "prior_order": "vessel4d.calibrate.order",
    "refine_calibration": "vessel4d.calibrate.solve",
    "resolve_order": "vessel4d.calibrate.order",
    "rms_per_camera": "vessel4d.calibrate.solve",
    "rms_per_view": "vessel4d.calibrate.solve",
    "subpixel_window": "vessel4d.calibrate.detect",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY_EXPORTS)
__all__ = sorted(_LAZY_EXPORTS)
