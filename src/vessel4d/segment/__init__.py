"""Vessel segmentation: threshold and SAM2 backends, mask-coverage report.

The stage function :func:`segment_frames` turns ``frames.h5`` into ``masks.h5``.
The threshold backend is pure array code (:mod:`vessel4d.segment.threshold`); the
SAM2 backend (:mod:`vessel4d.segment.sam2`) is imported only when selected, so
torch is never imported otherwise.
"""

from vessel4d.segment.coverage import (DEFAULT_FLICKER_THRESHOLD, flag_flicker, mask_coverage,
                                       plot_coverage, write_coverage_csv)
from vessel4d.segment.stage import BACKENDS, segment_frames
from vessel4d.segment.threshold import UV_BENCHTOP, ThresholdParams, threshold_mask

__all__ = [
    "BACKENDS",
    "DEFAULT_FLICKER_THRESHOLD",
    "ThresholdParams",
    "UV_BENCHTOP",
    "flag_flicker",
    "mask_coverage",
    "plot_coverage",
    "segment_frames",
    "threshold_mask",
    "write_coverage_csv",
]
