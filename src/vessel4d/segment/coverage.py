"""Mask-coverage report: coverage per view and frame, flicker flags, CSV and figure.

Flicker rule: frame ``t >= 1`` of a view is flagged when its coverage changes
against frame ``t - 1`` by more than ``flicker_threshold`` times the view's median
coverage over all frames, ``|c[t] - c[t-1]| > k * median(c)`` (k = 0.25). A mask
that loses or gains a quarter of the vessel from one frame to the next is what a
failing video propagation (or a lost threshold) looks like, while the real
deformation changes the silhouette slowly. Frame 0 is never flagged. A view whose
median coverage is 0 flags every frame whose coverage differs from the previous.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Sequence

import numpy as np

from vessel4d.errors import InputError

__all__ = ["DEFAULT_FLICKER_THRESHOLD", "flag_flicker", "mask_coverage", "plot_coverage",
           "write_coverage_csv"]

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
    from vessel4d.io import atomic_path

    buf = io.StringIO(newline="")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["view", "frame", "time_s", "coverage", "flicker"])
    for v, name in enumerate(view_names):
        for t in range(len(time_s)):
            writer.writerow([name, t, f"{float(time_s[t]):.6f}", f"{float(coverage[v, t]):.8g}",
                             int(bool(flicker[v, t]))])
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(buf.getvalue(), encoding="utf-8")
    return path


def plot_coverage(path, view_names: Sequence[str], time_s: np.ndarray, coverage: np.ndarray,
                  flicker: np.ndarray, *, title: str = "Mask coverage per view",
                  dpi: int = 150) -> Path:
    """PNG of coverage (percent of the image) over time, one line per view.

    Flicker frames are marked with a red cross on their view's line.
    """
    from vessel4d.plotting import pyplot, save_png

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.2, 3.6))
    try:
        time_s = np.asarray(time_s, dtype=np.float64)
        for v, name in enumerate(view_names):
            pct = 100.0 * np.asarray(coverage[v], dtype=np.float64)
            (line,) = ax.plot(time_s, pct, lw=1.2, marker=".", ms=3, label=str(name))
            flag = np.asarray(flicker[v], dtype=bool)
            if flag.any():
                ax.plot(time_s[flag], pct[flag], ls="none", marker="x", ms=7, mew=1.5,
                        color="tab:red", zorder=5)
        if np.asarray(flicker, dtype=bool).any():
            ax.plot([], [], ls="none", marker="x", color="tab:red", label="flicker")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("mask coverage (% of image)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
        fig.tight_layout()
        save_png(fig, path, dpi)
    finally:
        plt.close(fig)
    return Path(path)
