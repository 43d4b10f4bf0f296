"""Mask-coverage report: coverage per view and frame, flicker flags and CSV.

The figure is drawn from ``masks.h5`` by :mod:`vessel4d.segment.report`, which the
segment stage does not import (it plots).

Flicker rule: frame ``t >= 1`` of a view is flagged when its coverage changes
against frame ``t - 1`` by more than ``flicker_threshold`` times the view's median
coverage over all frames, ``|c[t] - c[t-1]| > k * median(c)`` (k = 0.25). A mask
that loses or gains a quarter of the vessel from one frame to the next is what a
failing video propagation (or a lost threshold) looks like, while the real
deformation changes the silhouette slowly. Frame 0 is never flagged. A view whose
median coverage is 0 flags every frame whose coverage differs from the previous.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from vessel4d.errors import InputError

__all__ = ["DEFAULT_FLICKER_THRESHOLD", "flag_flicker", "mask_coverage", "write_coverage_csv"]

#: Relative coverage jump (fraction of the view's median coverage) flagged as flicker.
DEFAULT_FLICKER_THRESHOLD = 0.25


def mask_coverage(mask: np.ndarray) -> float:
    """Fraction of the image covered by ``mask`` (H, W) bool, in [0, 1]."""
    mask = np.asarray(mask, dtype=bool)
    return float(mask.mean()) if mask.size else 0.0


def flag_flicker(coverage: np.ndarray, *, flicker_threshold: float = DEFAULT_FLICKER_THRESHOLD
                 ) -> np.ndarray:
    """Flag sudden coverage changes (see the module docstring for the rule).

    Parameters
    ----------
    coverage : array_like, shape (view, frame)
        Mask fraction of the image, dimensionless.
    flicker_threshold : float
        ``k`` of the rule: the largest frame-to-frame change accepted, as a
        fraction of the view's median coverage.

    Returns
    -------
    flicker : ndarray of bool, shape (view, frame)
    """
    c = np.asarray(coverage, dtype=np.float64)
    if c.ndim != 2:
        raise InputError(f"coverage must be (view, frame), got shape {c.shape}")
    if not flicker_threshold > 0:
        raise InputError(f"flicker_threshold must be > 0, got {flicker_threshold!r}")
    flicker = np.zeros(c.shape, dtype=bool)
    if c.shape[1] < 2:
        return flicker
    median = np.median(c, axis=1, keepdims=True)
    jump = np.abs(np.diff(c, axis=1))
    flicker[:, 1:] = jump > flicker_threshold * median
    return flicker


def write_coverage_csv(path, view_names: Sequence[str], time_s: np.ndarray,
                       coverage: np.ndarray, flicker: np.ndarray) -> Path:
    """Write the report as CSV ``view, frame, time_s, coverage, flicker`` (atomic).

    One row per view and frame, views in file order; ``coverage`` with 8
    significant digits, ``flicker`` as 0/1.
    """
    from vessel4d.io.tables import write_rows

    path = Path(path)
    write_rows(path, ["view", "frame", "time_s", "coverage", "flicker"],
               ([name, t, f"{float(time_s[t]):.6f}", f"{float(coverage[v, t]):.8g}",
                 int(bool(flicker[v, t]))]
                for v, name in enumerate(view_names) for t in range(len(time_s))))
    return path
