"""Threshold segmentation of one RGB image (synthetic renders, UV-lit footage).

The vessel is found on a scalar *score* image ``s = w . rgb`` (a brightness or
colour-contrast projection), taken relative to a background level ``b``. A pixel
that a vessel edge covers to a fraction ``c`` has ``s - b ~ c L`` where ``L`` is
the contrast of the vessel surface it sees; at the silhouette that surface is
seen at a grazing angle and is the darkest part of the vessel. The mask boundary
is therefore put at ``fraction`` (0.5) of a *rim level*: a low percentile of the
contrast over confidently covered pixels (a seed region eroded by one pixel).
That places the boundary near 50 % coverage, where a naive ``> 0`` threshold
would include every anti-aliased fringe pixel. Morphological cleanup and the
selection of the large connected components follow.

Everything here is pure array code (numpy, OpenCV); no file is touched.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

import cv2
import numpy as np

from vessel4d.errors import InputError

__all__ = ["THRESHOLD_PRESETS", "ThresholdParams", "UV_BENCHTOP", "occluder_mask",
           "threshold_mask", "threshold_masks"]


@dataclass(frozen=True)
class ThresholdParams:
    """Parameters of :func:`threshold_mask` (defaults: black-background renders).

    Attributes
    ----------
    weights : tuple of 3 float
        RGB weights of the score ``s = w . rgb`` (0..255 units). Default: mean
        brightness, for a vessel brighter than a black (alpha) background.
    background_level : float
        Score of the background (0 for a black background).
    blur_sigma_px : float
        Gaussian smoothing of the score before thresholding (px; 0 = off). Use
        about 0.7 px on noisy footage.
    seed_contrast : float
        Score above ``background_level`` that only vessel pixels reach; defines
        the confident region whose contrast sets the rim level.
    rim_percentile : float
        Percentile (0..100) of the contrast over the confident region, eroded by
        one pixel, taken as the contrast of the vessel at its silhouette.
    fraction : float
        Mask boundary at this fraction of the rim level (0.5: 50 % coverage).
    open_radius_px, close_radius_px : int
        Radii of the elliptical morphological opening (removes specks) and then
        closing (fills pinholes); 0 = off.
    min_component_fraction : float
        Keep every 8-connected component whose area is at least this fraction of
        the largest one (occluders can split the vessel into several pieces);
        1.0 keeps only the largest.
    occluder_contrast : float or None
        Score *below* ``background_level`` by more than this marks an occluder
        (a support strut, a tool) that may hide the vessel: those pixels are
        unknown, neither vessel nor background (:func:`occluder_mask`). None
        (default): no occluder mask. Only :func:`occluder_mask` uses it and the two
        below; :func:`threshold_mask` takes the others (:meth:`mask_kwargs`).
    occluder_open_px : int
        Radius of the opening that removes noise specks from the occluder mask (px).
    occluder_dilate_px : int
        Radius by which the occluder mask grows (px), so that the anti-aliased rim
        of an occluder, which hides part of a vessel pixel, is unknown too.
    """

    weights: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)
    background_level: float = 0.0
    blur_sigma_px: float = 0.0
    seed_contrast: float = 8.0
    rim_percentile: float = 1.0
    fraction: float = 0.5
    open_radius_px: int = 0
    close_radius_px: int = 0
    min_component_fraction: float = 0.1
    occluder_contrast: float | None = None
    occluder_open_px: int = 1
    occluder_dilate_px: int = 2

    def __post_init__(self) -> None:
        w = tuple(float(x) for x in np.asarray(self.weights, dtype=np.float64).ravel())
        if len(w) != 3:
            raise InputError(f"threshold parameter 'weights' must be 3 RGB weights, got {self.weights!r}")
        object.__setattr__(self, "weights", w)
        checks = {
            "blur_sigma_px": self.blur_sigma_px >= 0,
            "seed_contrast": self.seed_contrast > 0,
            "rim_percentile": 0 <= self.rim_percentile <= 100,
            "fraction": 0 < self.fraction <= 1,
            "open_radius_px": int(self.open_radius_px) == self.open_radius_px >= 0,
            "close_radius_px": int(self.close_radius_px) == self.close_radius_px >= 0,
            "min_component_fraction": 0 < self.min_component_fraction <= 1,
            "occluder_contrast": self.occluder_contrast is None or (
                not isinstance(self.occluder_contrast, bool)
                and isinstance(self.occluder_contrast, (int, float))
                and np.isfinite(self.occluder_contrast) and self.occluder_contrast > 0),
            "occluder_open_px": int(self.occluder_open_px) == self.occluder_open_px >= 0,
            "occluder_dilate_px": int(self.occluder_dilate_px) == self.occluder_dilate_px >= 0,
        }
        expected = {
            "blur_sigma_px": ">= 0", "seed_contrast": "> 0", "rim_percentile": "in [0, 100]",
            "fraction": "in (0, 1]", "open_radius_px": "an integer >= 0",
            "close_radius_px": "an integer >= 0", "min_component_fraction": "in (0, 1]",
            "occluder_contrast": "None or a finite number > 0",
            "occluder_open_px": "an integer >= 0", "occluder_dilate_px": "an integer >= 0",
        }
        for name, ok in checks.items():
            if not ok:
                raise InputError(f"threshold parameter {name!r} must be {expected[name]}, "
                                 f"got {getattr(self, name)!r}")

    @classmethod
    def from_mapping(cls, values: "ThresholdParams | Mapping[str, Any] | None",
                     source: str = "threshold parameters", *,
                     base: "ThresholdParams | None" = None) -> "ThresholdParams":
        """Build from a config mapping over ``base`` (default: the defaults).

        Unknown keys -> :class:`InputError`.
        """
        base = cls() if base is None else base
        if values is None:
            return base
        if isinstance(values, cls):
            return values
        if not isinstance(values, Mapping):
            raise InputError(f"{source}: expected a mapping of threshold parameters, "
                             f"got {type(values).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InputError(f"{source}: unknown threshold parameters {unknown}; "
                             f"expected some of {sorted(known)}")
        return cls(**{**asdict(base), **dict(values)})

    def mask_kwargs(self) -> dict:
        """The keyword arguments of :func:`threshold_mask` (every field but the occluder's)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if not f.name.startswith("occluder_")}

    def as_dict(self) -> dict:
        """Plain JSON-able dict of every parameter (recorded in ``masks.h5``)."""
        values = asdict(self)
        values["weights"] = list(self.weights)
        return values


#: Preset for UV-lit benchtop footage (and the synthetic ``benchtop`` variant): the
#: dark silicone with red beads is warmer than the blue-purple background and the
#: bluish struts, so the score is R - B; the background sits near -14 on it and the
#: struts 20-45 below it, hence an occluder mask at 12 below the background.
UV_BENCHTOP = ThresholdParams(weights=(1.0, 0.0, -1.0), background_level=-14.0,
                              blur_sigma_px=0.7, seed_contrast=8.0, rim_percentile=25.0,
                              occluder_contrast=12.0)


#: Named starting points of the threshold parameters (config ``threshold_preset``).
THRESHOLD_PRESETS = {"black-background": ThresholdParams(), "uv-benchtop": UV_BENCHTOP}


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def threshold_mask(image: np.ndarray, *, weights=ThresholdParams.weights,
                   background_level: float = ThresholdParams.background_level,
                   blur_sigma_px: float = ThresholdParams.blur_sigma_px,
                   seed_contrast: float = ThresholdParams.seed_contrast,
                   rim_percentile: float = ThresholdParams.rim_percentile,
                   fraction: float = ThresholdParams.fraction,
                   open_radius_px: int = ThresholdParams.open_radius_px,
                   close_radius_px: int = ThresholdParams.close_radius_px,
                   min_component_fraction: float = ThresholdParams.min_component_fraction,
                   ) -> np.ndarray:
    """Vessel mask of one RGB image by a rim-relative score threshold.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB image.
    weights, background_level, blur_sigma_px, seed_contrast, rim_percentile, fraction, \
open_radius_px, close_radius_px, min_component_fraction
        See :class:`ThresholdParams` (same names and defaults).

    Returns
    -------
    mask : ndarray, shape (H, W), bool
        True on vessel pixels; all False when no pixel reaches ``seed_contrast``.
    """
    p = ThresholdParams(weights=weights, background_level=background_level,
                        blur_sigma_px=blur_sigma_px, seed_contrast=seed_contrast,
                        rim_percentile=rim_percentile, fraction=fraction,
                        open_radius_px=open_radius_px, close_radius_px=close_radius_px,
                        min_component_fraction=min_component_fraction)
    return _vessel_from_contrast(_contrast(image, p), p)


def occluder_mask(image: np.ndarray, vessel: np.ndarray, params: ThresholdParams) -> np.ndarray:
    """Pixels where an occluder may hide the vessel (unknown, not background).

    An occluder (a support strut, a tool) is what lies on the far side of the
    background from the vessel on the score: ``contrast < -occluder_contrast``.
    The mask is opened by ``occluder_open_px`` (noise specks), grown by
    ``occluder_dilate_px`` (the occluder's anti-aliased rim over the vessel) and
    never covers a vessel pixel (the vessel mask wins where both claim a pixel).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB image.
    vessel : ndarray, shape (H, W), bool
        Its vessel mask (:func:`threshold_mask` with the same ``params``).
    params : ThresholdParams
        With ``occluder_contrast`` set.

    Returns
    -------
    occluded : ndarray, shape (H, W), bool
    """
    if params.occluder_contrast is None:
        raise InputError("occluder_mask needs the threshold parameter 'occluder_contrast' "
                         "(None disables the occluder mask)")
    return _occluded_from_contrast(_contrast(image, params), vessel, params)


def threshold_masks(image: np.ndarray, params: ThresholdParams
                    ) -> tuple[np.ndarray, np.ndarray | None]:
    """Vessel mask and, when ``params.occluder_contrast`` is set, occluder mask of one image.

    The same as :func:`threshold_mask` (``**params.mask_kwargs()``) and
    :func:`occluder_mask`, with the blurred score computed once for both.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB image.
    params : ThresholdParams

    Returns
    -------
    vessel : ndarray, shape (H, W), bool
    occluded : ndarray, shape (H, W), bool, or None
        None when ``params.occluder_contrast`` is None.
    """
    contrast = _contrast(image, params)
    vessel = _vessel_from_contrast(contrast, params)
    if params.occluder_contrast is None:
        return vessel, None
    return vessel, _occluded_from_contrast(contrast, vessel, params)


def _vessel_from_contrast(contrast: np.ndarray, p: ThresholdParams) -> np.ndarray:
    """:func:`threshold_mask` on a precomputed :func:`_contrast` (H, W)."""
    seed = contrast > p.seed_contrast
    if not seed.any():
        return np.zeros(contrast.shape, dtype=bool)
    # Eroding drops the seed's own fringe, whose partial coverage would bias the
    # rim level low; a seed too thin to survive erosion is used as it is.
    core = cv2.erode(seed.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if not core.any():
        core = seed
    rim_level = float(np.percentile(contrast[core], p.rim_percentile))
    mask = (contrast >= p.fraction * rim_level).astype(np.uint8)
    if p.open_radius_px:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _disk(int(p.open_radius_px)))
    if p.close_radius_px:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _disk(int(p.close_radius_px)))
    return _large_components(mask, p.min_component_fraction)


def _occluded_from_contrast(contrast: np.ndarray, vessel: np.ndarray,
                            params: ThresholdParams) -> np.ndarray:
    """:func:`occluder_mask` on a precomputed :func:`_contrast` (H, W)."""
    vessel = np.asarray(vessel, dtype=bool)
    if vessel.shape != contrast.shape:
        raise InputError(f"occluder_mask: vessel mask of shape {vessel.shape} for an image of "
                         f"{contrast.shape}")
    occluded = (contrast < -float(params.occluder_contrast)).astype(np.uint8)
    if params.occluder_open_px:
        occluded = cv2.morphologyEx(occluded, cv2.MORPH_OPEN, _disk(int(params.occluder_open_px)))
    if params.occluder_dilate_px:
        occluded = cv2.dilate(occluded, _disk(int(params.occluder_dilate_px)))
    return occluded.astype(bool) & ~vessel


def _contrast(image: np.ndarray, p: ThresholdParams) -> np.ndarray:
    """Score ``w . rgb`` (blurred) minus the background level, (H, W) float32."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise InputError(f"image must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    score = img.astype(np.float32) @ np.asarray(p.weights, dtype=np.float32)
    if p.blur_sigma_px > 0:
        score = cv2.GaussianBlur(score, (0, 0), p.blur_sigma_px)
    return score - np.float32(p.background_level)


def _large_components(mask: np.ndarray, min_fraction: float) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return mask.astype(bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(n, dtype=bool)
    keep[1:] = areas >= min_fraction * areas.max()
    return keep[labels]
