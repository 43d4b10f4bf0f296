"""Vessel segmentation: threshold and SAM2 backends, mask-coverage report.

The stage function :func:`segment_frames` turns ``frames.h5`` into ``masks.h5``.
The threshold backend is pure array code (:mod:`vessel4d.segment.threshold`); the
SAM2 backend (:mod:`vessel4d.segment.sam2`) is imported only when selected, so
torch is never imported otherwise. The coverage figure lives in
:mod:`vessel4d.segment.report`, which this package does not import (it plots).
"""

from vessel4d.lazy import lazy_exports

# Loaded on first access, so that importing one submodule does not load them all.
_LAZY_EXPORTS = {
    "BACKENDS": "vessel4d.segment.stage",
    "DEFAULT_FLICKER_THRESHOLD": "vessel4d.segment.coverage",
    "ThresholdParams": "vessel4d.segment.threshold",
    "UV_BENCHTOP": "vessel4d.segment.threshold",
    "flag_flicker": "vessel4d.segment.coverage",
    "mask_coverage": "vessel4d.segment.coverage",
    "occluder_mask": "vessel4d.segment.threshold",
    "segment_frames": "vessel4d.segment.stage",
    "threshold_mask": "vessel4d.segment.threshold",
    "threshold_masks": "vessel4d.segment.threshold",
    "write_coverage_csv": "vessel4d.segment.coverage",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY_EXPORTS)
__all__ = sorted(_LAZY_EXPORTS)
