"""Finding the orientation mark: a blob of one colour beside one outer board corner.

The mark is whatever a lab draws or sticks next to one corner of the board: a round
printed dot, or an irregular blob of ink one or two squares away, possibly cut by the
image border. It is found without knowing its size, shape or offset:

1. **White balance** from the board itself: the white squares are a white reference,
   so every channel is scaled to make their median grey (real white balance turns
   white paper pink or yellow, and with it the ink's hue).
2. **Colour segmentation** in HSV (OpenCV 8-bit: hue 0..180): the hue range of the
   named colour (:data:`~vessel4d.calibrate.board.MARKER_HUES`) widened by
   ``hue_tolerance``, saturation >= ``min_saturation`` and value >= ``min_value``
   (hue is noise on dark pixels), then a 3 x 3 opening; connected components are the
   candidate blobs.
3. **Board coordinates**: each blob's outline is mapped through the inverse of the
   grid homography into *grid square units* (the squared area spans ``[0, nx + 1] x
   [0, ny + 1]`` in detection order), so perspective, distance and camera resolution
   do not matter. Its centroid and area are those of the mapped outline.
4. **Assignment**: a blob whose centroid lies on the squared area is rejected; one
   whose nearest outer corner is within ``max_distance_squares`` (and clearly nearer
   than the second nearest) is assigned to it. Blobs at the same corner (an ink blot
   in two pieces) are merged. When blobs sit at two different corners, the larger one
   wins if it is ``dominance`` times larger, and both are reported; otherwise the mark
   is ambiguous and says so.

The corner the mark sits at, in detection order, fixes the grid order: each of the
four orders of :mod:`vessel4d.calibrate.order` maps a different detected outer corner
onto the board's ``marker_corner``.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field

import cv2
import numpy as np

from vessel4d.calibrate.board import MARKER_CORNERS, MARKER_HUES, Board

__all__ = ["MarkerBlob", "MarkerFinding", "find_marker", "marker_mask", "square_means",
           "white_reference"]

log = logging.getLogger("vessel4d")

#: Default segmentation and assignment settings (see :func:`find_marker`).
HUE_TOLERANCE = 8
MIN_SATURATION = 60
MIN_VALUE = 40
MAX_DISTANCE_SQUARES = 3.0
MIN_AREA_SQUARES = 0.03
MAX_AREA_SQUARES = 9.0
DOMINANCE = 3.0
# The nearest corner must be at most this fraction of the distance to the second.
_CLEAR_NEAREST = 0.5
# Components smaller than this (px) are noise whatever the board scale.
_MIN_AREA_PX = 12


def _homography(grid: np.ndarray) -> np.ndarray:
    """Homography grid square units -> px of a detection-order grid (ny, nx, 2)."""
    ny, nx = grid.shape[:2]
    jj, ii = np.mgrid[0:ny, 0:nx]
    src = np.column_stack([ii.ravel() + 1.0, jj.ravel() + 1.0])
    H, _ = cv2.findHomography(src, np.asarray(grid, dtype=np.float64).reshape(-1, 2), 0)
    return H


def _apply(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    h = np.column_stack([xy, np.ones(len(xy))]) @ H.T
    return h[:, :2] / h[:, 2:3]


def square_means(image: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean value of every square around and between the detected corners.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        Any image (gray levels or colour channels).
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order, px.

    Returns
    -------
    ndarray, shape (ny + 1, nx + 1) or (ny + 1, nx + 1, C)
        Square ``[b, a]`` lies between grid rows ``b - 1, b`` and columns ``a - 1, a``
        (the outer ring extrapolated with the grid homography); 5 x 5 samples over
        its central half; NaN where fewer than 5 samples fall inside the image.
    """
    values = np.asarray(image, dtype=np.float64)
    ny, nx = grid.shape[:2]
    h, w = values.shape[:2]
    H = _homography(grid)
    offs = np.linspace(-0.25, 0.25, 5)
    oa, ob = np.meshgrid(offs, offs)
    bb, aa = np.mgrid[0:ny + 1, 0:nx + 1]
    # Square (a, b) spans grid units [a, a + 1] x [b, b + 1]: centre at + 0.5.
    centres = np.column_stack([aa.ravel() + 0.5, bb.ravel() + 0.5])
    pts = (centres[:, None, :] + np.stack([oa.ravel(), ob.ravel()], axis=1)[None]).reshape(-1, 2)
    uv = _apply(H, pts)
    iu, iv = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h) & np.isfinite(uv).all(axis=1)
    samples = np.full((len(uv),) + values.shape[2:], np.nan)
    samples[inside] = values[iv[inside], iu[inside]]
    samples = samples.reshape((len(centres), 25) + values.shape[2:])
    seen = inside.reshape(len(centres), 25).sum(axis=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # squares wholly outside: NaN
        means = np.nanmean(samples, axis=1)
    means[seen < 5] = np.nan
    return means.reshape((ny + 1, nx + 1) + values.shape[2:])


def white_reference(image: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """RGB of the board's white squares (median over them), shape (3,), 0..255.

    The squares of the brighter chessboard parity are the white ones, whichever
    colour the first square has.
    """
    rgb = square_means(np.asarray(image)[..., :3], grid)
    gray = rgb.mean(axis=-1)
    bb, aa = np.mgrid[0:gray.shape[0], 0:gray.shape[1]]
    even = (aa + bb) % 2 == 0
    seen = np.isfinite(gray)
    white = even if np.nanmean(gray[even & seen]) > np.nanmean(gray[~even & seen]) else ~even
    return np.nanmedian(rgb[white & seen], axis=0)


def marker_mask(
    image: np.ndarray,
    colour: str,
    *,
    white_rgb: np.ndarray | None = None,
    hue_tolerance: int = HUE_TOLERANCE,
    min_saturation: int = MIN_SATURATION,
    min_value: int = MIN_VALUE,
) -> np.ndarray:
    """Pixels of the marker colour.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB image.
    colour : str
        Key of :data:`~vessel4d.calibrate.board.MARKER_HUES`.
    white_rgb : ndarray, shape (3,), optional
        RGB of a white reference (:func:`white_reference`); the image is white-balanced
        to it first.
    hue_tolerance : int
        Widening of the colour's hue range on both sides, OpenCV hue units (2 degrees).
    min_saturation, min_value : int
        Lowest HSV saturation and value (0..255) of a marker pixel.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    rgb = np.ascontiguousarray(np.asarray(image)[..., :3])
    if white_rgb is not None and np.all(np.isfinite(white_rgb)) and np.all(white_rgb > 0):
        gain = float(np.mean(white_rgb)) / np.asarray(white_rgb, dtype=np.float64)
        rgb = np.clip(rgb * gain[None, None, :], 0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hue, sat, val = hsv[..., 0].astype(np.int64), hsv[..., 1], hsv[..., 2]
    ok = np.zeros(hue.shape, dtype=bool)
    for lo, hi in MARKER_HUES[colour]:
        lo, hi = lo - hue_tolerance, hi + hue_tolerance
        # Hue is circular (0..180): a widened range may wrap around.
        ok |= (hue - lo) % 180 <= hi - lo
    mask = (ok & (sat >= min_saturation) & (val >= min_value)).astype(np.uint8)
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)


@dataclass(frozen=True)
class MarkerBlob:
    """One colour blob next to the board.

    Attributes
    ----------
    centroid_uv : ndarray, shape (2,)
        Centroid in px (the board-coordinate centroid mapped back).
    centroid_grid : ndarray, shape (2,)
        Centroid in grid square units, detection order.
    area_px : int
    area_squares : float
        Area of the mapped outline, in squares.
    corner : (int, int)
        Detected outer corner it is nearest to, as signs ``(sa, sb)``: ``-1`` for the
        low end (grid unit 0) and ``+1`` for the high end (``nx + 1`` or ``ny + 1``).
    distance_squares : float
        Distance of the centroid from that corner, squares.
    touches_border : bool
        The blob is cut by the image border.
    contour : ndarray, shape (K, 2)
        Outline in px.
    """

    centroid_uv: np.ndarray
    centroid_grid: np.ndarray
    area_px: int
    area_squares: float
    corner: tuple
    distance_squares: float
    touches_border: bool
    contour: np.ndarray


@dataclass(frozen=True)
class MarkerFinding:
    """What :func:`find_marker` found in one view.

    Attributes
    ----------
    status : {"found", "none", "ambiguous"}
    order : str or None
        The grid order that puts the mark at the board's ``marker_corner``.
    blobs : tuple of MarkerBlob
        The blob(s) at the chosen corner (several when the mark is in pieces).
    ignored : tuple of MarkerBlob
        Blobs at other corners that lost (or tied, when ``status`` is ambiguous).
    corner_uv : ndarray, shape (2,)
        The chosen outer corner of the squared area, px (NaN when not found).
    centroid_uv : ndarray, shape (2,)
        Area-weighted centroid of :attr:`blobs`, px (NaN when not found).
    rejected : dict
        Counts of candidate blobs rejected: ``on_board``, ``far``, ``size``.
    message : str
        One line for the log.
    """

    status: str
    order: str | None
    blobs: tuple = ()
    ignored: tuple = ()
    corner_uv: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    centroid_uv: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    rejected: dict = field(default_factory=dict)
    message: str = ""

    @property
    def distance_squares(self) -> float:
        """Distance of the (merged) mark from its corner, squares (NaN: none)."""
        if not self.blobs:
            return float("nan")
        return float(min(b.distance_squares for b in self.blobs))


def _polygon(xy: np.ndarray) -> tuple[float, np.ndarray]:
    """Area and centroid of a closed polygon (shoelace); a degenerate one -> mean."""
    x, y = xy[:, 0], xy[:, 1]
    xs, ys = np.roll(x, -1), np.roll(y, -1)
    cross = x * ys - xs * y
    area = 0.5 * cross.sum()
    if abs(area) < 1e-12:
        return 0.0, xy.mean(axis=0)
    cx = ((x + xs) * cross).sum() / (6 * area)
    cy = ((y + ys) * cross).sum() / (6 * area)
    return abs(float(area)), np.array([cx, cy])


def _order_for_corner(corner: tuple, board: Board) -> str:
    """The grid order mapping detected outer corner ``corner`` onto the marker corner."""
    sa, sb = corner
    tx, ty = MARKER_CORNERS[board.marker_corner]
    flip_x, flip_y = sa != tx, sb != ty
    return {(False, False): "identity", (True, True): "rot180",
            (True, False): "flip_lr", (False, True): "flip_ud"}[(flip_x, flip_y)]


def find_marker(
    image: np.ndarray,
    grid: np.ndarray,
    board: Board,
    *,
    hue_tolerance: int = HUE_TOLERANCE,
    min_saturation: int = MIN_SATURATION,
    min_value: int = MIN_VALUE,
    max_distance_squares: float = MAX_DISTANCE_SQUARES,
    min_area_squares: float = MIN_AREA_SQUARES,
    max_area_squares: float = MAX_AREA_SQUARES,
    dominance: float = DOMINANCE,
) -> MarkerFinding:
    """Find the board's orientation mark and the grid order it implies.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB view.
    grid : ndarray, shape (ny, nx, 2)
        Detected corners in detection order, px.
    board : Board
        With a ``marker`` colour; ``marker_corner`` names the corner it marks.
    hue_tolerance, min_saturation, min_value
        Colour segmentation (:func:`marker_mask`).
    max_distance_squares : float
        Farthest a blob's centroid may be from its outer corner, in squares.
    min_area_squares, max_area_squares : float
        Accepted blob area range, in squares.
    dominance : float
        Area ratio by which the blob(s) at one corner must beat those at another.

    Returns
    -------
    MarkerFinding
    """
    if board.marker is None:
        raise ValueError("find_marker needs a board with a marker colour")
    image = np.asarray(image)
    if image.ndim != 3:
        raise ValueError("marker detection needs an RGB image")
    grid = np.asarray(grid, dtype=np.float64)
    ny, nx = grid.shape[:2]
    h, w = image.shape[:2]
    H = _homography(grid)
    Hinv = np.linalg.inv(H)
    mask = marker_mask(image, board.marker, white_rgb=white_reference(image, grid),
                       hue_tolerance=hue_tolerance, min_saturation=min_saturation,
                       min_value=min_value)
    corners = np.array([[0.0, 0.0], [nx + 1.0, 0.0], [0.0, ny + 1.0], [nx + 1.0, ny + 1.0]])
    signs = [(-1, -1), (1, -1), (-1, 1), (1, 1)]
    rejected = {"on_board": 0, "far": 0, "size": 0}
    accepted: list[MarkerBlob] = []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    for k in range(1, n):
        area_px = int(stats[k, cv2.CC_STAT_AREA])
        if area_px < _MIN_AREA_PX:
            continue
        x0, y0, bw, bh = (int(v) for v in stats[k, :4])
        patch = (labels[y0:y0 + bh, x0:x0 + bw] == k).astype(np.uint8)
        contours, _ = cv2.findContours(patch, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        outline = max(contours, key=len).reshape(-1, 2).astype(np.float64) + (x0, y0)
        area_sq, centroid = _polygon(_apply(Hinv, outline))
        if not np.all(np.isfinite(centroid)):
            continue
        if 0.0 < centroid[0] < nx + 1.0 and 0.0 < centroid[1] < ny + 1.0:
            rejected["on_board"] += 1
            continue
        if not min_area_squares <= area_sq <= max_area_squares:
            rejected["size"] += 1
            continue
        dist = np.linalg.norm(corners - centroid, axis=1)
        first, second = np.argsort(dist)[:2]
        if dist[first] > max_distance_squares or dist[first] > _CLEAR_NEAREST * dist[second]:
            rejected["far"] += 1
            continue
        border = x0 == 0 or y0 == 0 or x0 + bw == w or y0 + bh == h
        accepted.append(MarkerBlob(_apply(H, centroid)[0], centroid, area_px, area_sq,
                                   signs[first], float(dist[first]), border, outline))
    if not accepted:
        return MarkerFinding("none", None, rejected=rejected,
                             message=f"no {board.marker} blob beside an outer board corner "
                                     f"(rejected: {rejected})")
    groups: dict[tuple, list[MarkerBlob]] = {}
    for blob in accepted:
        groups.setdefault(blob.corner, []).append(blob)
    ranked = sorted(groups.items(), key=lambda kv: -sum(b.area_squares for b in kv[1]))
    best_corner, best = ranked[0]
    strength = sum(b.area_squares for b in best)
    others = tuple(b for _, blobs in ranked[1:] for b in blobs)
    if ranked[1:]:
        runner = sum(b.area_squares for b in ranked[1][1])
        where = "; ".join(f"{b.area_squares:.2f} squares at ({b.centroid_uv[0]:.0f}, "
                          f"{b.centroid_uv[1]:.0f}) px" for b in others)
        if strength < dominance * runner:
            return MarkerFinding(
                "ambiguous", None, blobs=tuple(best), ignored=others, rejected=rejected,
                message=f"{board.marker} blobs compete at two board corners: "
                        f"{strength:.2f} squares at ({best[0].centroid_uv[0]:.0f}, "
                        f"{best[0].centroid_uv[1]:.0f}) px vs {where}; the mark cannot decide")
        message = (f"{board.marker} mark found ({strength:.2f} squares); another "
                   f"{board.marker} blob beside a different corner was ignored ({where})")
    else:
        message = f"{board.marker} mark found ({strength:.2f} squares)"
    weights = np.array([b.area_squares for b in best]) + 1e-12
    centroid = np.average(np.stack([b.centroid_grid for b in best]), axis=0, weights=weights)
    corner_grid = corners[signs.index(best_corner)]
    return MarkerFinding("found", _order_for_corner(best_corner, board), blobs=tuple(best),
                         ignored=others, corner_uv=_apply(H, corner_grid)[0],
                         centroid_uv=_apply(H, centroid)[0], rejected=rejected,
                         message=message)
