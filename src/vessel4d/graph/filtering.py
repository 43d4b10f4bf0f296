"""Primitive filtering before clustering (paper supplement S1.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vessel4d.settings import setting


@dataclass(frozen=True)
class FilterSettings:
    """Primitive filters before clustering (config section ``filter``)."""

    min_radius_mm: float = setting(0.07, "drop primitives whose largest 1-sigma axis is "
                                         "below this (mm)")
    min_opacity: float = setting(0.05, "drop primitives with opacity below this")
    min_rgb_std: float = setting(0.05, "drop near-grey primitives (std of R, G, B below this)")
    min_visibility: float = setting(0.01, "drop primitives whose largest compositing weight "
                                         "alpha T over the training pixels is below this "
                                         "(needs the trajectories' visibility; 0: off)")
    per_frame_filter: bool = setting(False, "also drop primitives per frame where scales "
                                            "vary over time")


def filter_primitives(
    scales_mm: np.ndarray | None,
    opacity: np.ndarray | None,
    colors: np.ndarray | None,
    *,
    min_radius_mm: float = FilterSettings.min_radius_mm,
    min_opacity: float = FilterSettings.min_opacity,
    min_rgb_std: float = FilterSettings.min_rgb_std,
    visibility: np.ndarray | None = None,
    min_visibility: float = FilterSettings.min_visibility,
) -> np.ndarray:
    """Keep primitives that are large enough, opaque enough and coloured.

    A primitive is kept where ``max(scales) >= min_radius_mm``, ``opacity >=
    min_opacity`` and the population standard deviation of its three RGB channels
    is ``>= min_rgb_std`` (near-grey, background-like primitives have std ~ 0); with a
    ``visibility``, also where it is ``>= min_visibility`` (not in the paper: the fit of
    an opaque tube fills its volume with primitives that no training pixel sees, and
    their cluster centroids sit inside the wall; docs/method.md). Non-finite values
    fail every test.

    Parameters
    ----------
    scales_mm : ndarray, shape (N, 3) or (T, N, 3), or None
        1-sigma axis lengths in mm. ``None`` skips the radius test.
    opacity : ndarray, shape (N,) or (T, N), or None
        Opacity in [0, 1]. ``None`` skips the opacity test.
    colors : ndarray, shape (N, 3) or (T, N, 3), or None
        RGB in [0, 1]. ``None`` skips the colour test.
    min_radius_mm, min_opacity, min_rgb_std : float
        Thresholds (paper: 0.07 mm, 0.05, 0.05).
    visibility : ndarray, shape (N,), or None, keyword-only
        Largest compositing weight ``alpha T`` of each primitive over the training
        pixels, in [0, 1]. ``None`` skips the visibility test.
    min_visibility : float, keyword-only
        Its threshold.

    Returns
    -------
    keep : ndarray of bool, shape (N,) or (T, N)
        Per frame when any input is per frame.

    Raises
    ------
    ValueError
        If every input is None or the shapes disagree.
    """
    tests = []
    if scales_mm is not None:
        scales = np.asarray(scales_mm, dtype=float)
        if scales.ndim not in (2, 3) or scales.shape[-1] != 3:
            raise ValueError(f"scales_mm must be (N, 3) or (T, N, 3), got {scales.shape}")
        tests.append(np.isfinite(scales).all(axis=-1) & (np.max(scales, axis=-1) >= min_radius_mm))
    if opacity is not None:
        opacity = np.asarray(opacity, dtype=float)
        if opacity.ndim not in (1, 2):
            raise ValueError(f"opacity must be (N,) or (T, N), got {opacity.shape}")
        tests.append(np.isfinite(opacity) & (opacity >= min_opacity))
    if colors is not None:
        colors = np.asarray(colors, dtype=float)
        if colors.ndim not in (2, 3) or colors.shape[-1] != 3:
            raise ValueError(f"colors must be (N, 3) or (T, N, 3), got {colors.shape}")
        tests.append(np.isfinite(colors).all(axis=-1) & (np.std(colors, axis=-1) >= min_rgb_std))
    if visibility is not None:
        visibility = np.asarray(visibility, dtype=float)
        if visibility.ndim != 1:
            raise ValueError(f"visibility must be (N,), got {visibility.shape}")
        tests.append(np.isfinite(visibility) & (visibility >= min_visibility))
    if not tests:
        raise ValueError("filter_primitives needs at least one of scales_mm, opacity, colors, "
                         "visibility")
    n = {t.shape[-1] for t in tests}
    if len(n) != 1:
        raise ValueError(f"inputs disagree on the number of primitives: {sorted(n)}")
    try:
        keep = np.logical_and.reduce(np.broadcast_arrays(*tests))
    except ValueError:
        raise ValueError("per-frame inputs disagree on the number of frames") from None
    return np.asarray(keep, dtype=bool)
