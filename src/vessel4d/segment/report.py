"""Mask-coverage figure (``mask_coverage.png``): coverage per view over time, flicker marked.

:func:`coverage_figure` draws it from ``masks.h5`` in a workflow job of its own (the
``mask_coverage_figure`` rule): the segment stage writes the masks and the coverage CSV
but imports no plotting code, so editing the figure reruns no segmentation.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["coverage_figure", "plot_coverage"]


def coverage_figure(masks: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Draw the coverage figure of a ``masks`` artifact.

    Parameters
    ----------
    masks : path-like
        ``masks.h5`` (its ``coverage``, ``flicker``, ``view_names`` and ``time_s``
        are read; the masks themselves are not).
    path : path-like
        Destination PNG.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from vessel4d.io import open_artifact

    with open_artifact(masks, "masks") as art:
        view_names = [str(s) for s in art["view_names"].asstr()[()]]
        time_s = np.asarray(art["time_s"][()], dtype=np.float64)
        coverage = np.asarray(art["coverage"][()], dtype=np.float64)
        flicker = np.asarray(art["flicker"][()], dtype=bool)
        backend = art.attrs["backend"]
    return plot_coverage(path, view_names, time_s, coverage, flicker,
                         title=f"Mask coverage per view ({backend} backend)")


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
