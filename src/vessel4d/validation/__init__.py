"""Synthetic-validation metrics of Nguyen et al. (2026), on arrays only.

:mod:`vessel4d.validation.geometry` compares reconstructed point sets with the
ground truth (Chamfer distance, precision / recall / F-score, temporal Chamfer
disagreement); :mod:`vessel4d.validation.agreement` compares paired ROI
summaries (OLS regression, Bland-Altman). Point sets are ``(N, 3)`` arrays in
mm. Nothing here reads or writes files.
"""

from vessel4d.lazy import lazy_exports

# Loaded on first access, so that importing one submodule does not load them all.
_LAZY_EXPORTS = {
    "bland_altman": "vessel4d.validation.agreement",
    "chamfer": "vessel4d.validation.geometry",
    "directed_distances": "vessel4d.validation.geometry",
    "frame_to_frame_cd": "vessel4d.validation.geometry",
    "linear_agreement": "vessel4d.validation.agreement",
    "median_spacing": "vessel4d.validation.geometry",
    "precision_recall_fscore": "vessel4d.validation.geometry",
    "temporal_cd_disagreement": "vessel4d.validation.geometry",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY_EXPORTS)
__all__ = sorted(_LAZY_EXPORTS)
