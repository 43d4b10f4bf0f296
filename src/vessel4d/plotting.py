"""Plotting base shared by every PNG vessel4d writes: pyplot setup, atomic PNG output,
titles and 2-D projection axes.

The diagnostics (calibration, mask coverage, reconstruction preview, synthetic
previews) and the paper figures (:mod:`vessel4d.figures`) import this module and
nothing of each other, so a change to a paper figure reruns no upstream stage
(:mod:`vessel4d.provenance`). Output is deterministic: the same inputs give a
byte-identical PNG (no timestamp or software tag).
"""

from __future__ import annotations

import numpy as np

from vessel4d.errors import InputError

#: Default resolution of the PNGs (dots per inch); figure sizes are in inches.
DPI = 300

# Font sizes in points; the smallest (8 pt) is the floor for a printed figure.
RC_PARAMS = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "legend.fontsize": 8,
    "figure.titlesize": 10,
    "axes.unicode_minus": True,
}

#: Names of the world axes 0, 1, 2 on plot labels.
AXIS_NAMES = ("x", "y", "z")


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path, dpi: int) -> None:
    """Write ``fig`` as PNG atomically, without the (version-bearing) Software tag."""
    from vessel4d.io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, metadata={"Software": None})


def title(text: str, synthetic: bool, *, width: int = 70) -> str:
    """``text`` wrapped at ``width`` characters, prefixed ``SYNTHETIC: `` for synthetic data.

    A title that already says so is not prefixed twice; long titles wrap rather than
    run off the figure.
    """
    import textwrap

    if synthetic and not str(text).upper().startswith("SYNTHETIC"):
        text = f"SYNTHETIC: {text}"
    return "\n".join(textwrap.wrap(str(text), width))


def plane_axes(points) -> tuple[int, int]:
    """The two world axes whose plane lies nearest the points' best-fit plane.

    The plane's normal is the direction of least variance (the last right-singular
    vector of the centred (N, 3) points, in mm); the world axis most aligned with it is
    the one dropped, so a vessel lying on the board shows (x, y) and one standing
    upright (x, z) or (y, z). Fewer than 3 points give (0, 1).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 3:
        return 0, 1
    normal = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][-1]
    drop = int(np.argmax(np.abs(normal)))
    a, b = (k for k in range(3) if k != drop)
    return a, b


def projection_axes(axes, points=None) -> tuple[int, int]:
    """Validate a pair of distinct world axes (0, 1, 2) for a 2-D projection; ``"auto"``
    picks them from ``points`` (:func:`plane_axes`)."""
    if isinstance(axes, str) and axes == "auto":
        if points is None:
            raise InputError("axes 'auto' needs the points to project")
        return plane_axes(points)
    try:
        a, b = (int(k) for k in axes)
    except (TypeError, ValueError):
        raise InputError(f"axes must be two world axes out of 0, 1, 2, got {axes!r}") from None
    if a == b or not {a, b} <= {0, 1, 2}:
        raise InputError(f"axes must be two distinct world axes out of 0, 1, 2, got {axes!r}")
    return a, b
