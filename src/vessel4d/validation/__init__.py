"""Synthetic-validation metrics of Nguyen et al. (2026), on arrays only.

:mod:`vessel4d.validation.geometry` compares reconstructed point sets with the
ground truth (Chamfer distance, precision / recall / F-score, temporal Chamfer
disagreement); :mod:`vessel4d.validation.agreement` compares paired ROI
summaries (OLS regression, Bland-Altman). Point sets are ``(N, 3)`` arrays in
mm. Nothing here reads or writes files.
"""

from vessel4d.validation.agreement import bland_altman, linear_agreement
from vessel4d.validation.geometry import (
    chamfer,
    directed_distances,
    frame_to_frame_cd,
    median_spacing,
    precision_recall_fscore,
    temporal_cd_disagreement,
)

__all__ = [
    "bland_altman",
    "chamfer",
    "directed_distances",
    "frame_to_frame_cd",
    "linear_agreement",
    "median_spacing",
    "precision_recall_fscore",
    "temporal_cd_disagreement",
]
