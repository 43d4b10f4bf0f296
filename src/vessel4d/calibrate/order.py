"""Resolving the order of a detected corner grid against the board.

A detector returns the ``(ny, nx)`` corner grid in one of four orders relative to
the board's own numbering (:meth:`Board.object_points`): ``identity``,
``rot180`` (both axes reversed), ``flip_lr`` (columns reversed) or ``flip_ud``
(rows reversed). The two flips arise for a translucent board seen from behind
(mirrored), ``rot180`` from the board's 180-degree symmetry. Each order gives a
perfect reprojection error but a different camera pose, so it must be resolved:

1. ``override``: an explicit order per camera, applied as given;
2. ``marker``: a coloured dot beyond one outer corner is looked for where each of
   the four orders predicts it; the order whose prediction lands on the dot wins;
3. ``unique``: the square colours leave one order (they never do for a rectangular
   chessboard on their own, but the path keeps the logic general);
4. ``prior`` (guessed, with a warning): among the colour-consistent orders, the one
   whose board x axis points most to the right in the image.

Square colours: with the colour of square (0, 0) known, the observed black/white
pattern rules out the orders that would swap the colours. Reversing the columns
changes the parity of a square's index by ``nx`` (the number of inner corners along
x, i.e. squares - 1), so a flip along an axis with an odd number of inner corners
swaps the colours. For the paper's 7 x 5 inner corners both flips swap them and
``rot180`` keeps them: the colours separate {identity, rot180} from {flip_lr,
flip_ud}.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from vessel4d.calibrate.board import MARKER_HUES, Board
from vessel4d.errors import InputError

__all__ = [
    "ORDERS",
    "OrderResolution",
    "apply_order",
    "board_homography",
    "colour_candidates",
    "marker_scores",
    "prior_order",
    "resolve_order",
]

log = logging.getLogger("vessel4d")

#: The four grid orders, in the order used to break ties.
ORDERS = ("identity", "rot180", "flip_lr", "flip_ud")

# Marker colour test in HSV (OpenCV 8-bit): saturated and not too dark, so that the
# noise on dark background pixels (hue is random there) does not count.
_MIN_SATURATION = 80
_MIN_VALUE = 50
# Dot samples within this fraction of the radius (keeps clear of the anti-aliased rim).
_DOT_SAMPLE_FRACTION = 0.7
# A marker prediction needs at least this share of its samples inside the image.
_MIN_VISIBLE = 0.15
# The best order's share of marker-coloured samples must reach this, and the
# runner-up must stay below half of it.
_MIN_MARKER_SCORE = 0.5
# |contrast| between predicted white and black squares below this (0..255 units)
# leaves the colour test undecided.
_MIN_CONTRAST = 20.0


def apply_order(grid: np.ndarray, order: str) -> np.ndarray:
    """Reorder a detected grid (self-inverse).

    Parameters
    ----------
    grid : ndarray, shape (ny, nx, ...)
        Corner grid in detection order.
    order : str
        One of :data:`ORDERS`.

    Returns
    -------
    ndarray, shape (ny, nx, ...)
        The grid in board order if ``order`` is the detection's true order.
    """
    grid = np.asarray(grid)
    if order == "identity":
        return grid.copy()
    if order == "rot180":
        return grid[::-1, ::-1].copy()
    if order == "flip_lr":
        return grid[:, ::-1].copy()
    if order == "flip_ud":
        return grid[::-1, :].copy()
    raise InputError(f"corner order must be one of {ORDERS}, got {order!r}")


def board_homography(board: Board, grid: np.ndarray) -> np.ndarray:
    """Homography board xy (mm) -> image px of a grid in board order.

    Parameters
    ----------
    board : Board
    grid : ndarray, shape (ny, nx, 2)
        Corners in board order, px.

    Returns
    -------
    H : ndarray, shape (3, 3)
        Least-squares (DLT over all corners) homography, ``[u, v, 1] ~ H [x, y, 1]``.
    """
    obj = board.object_points()[:, :2]
    H, _ = cv2.findHomography(obj, np.asarray(grid, dtype=np.float64).reshape(-1, 2), 0)
    return H


def _apply_h(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    h = np.column_stack([xy, np.ones(len(xy))]) @ H.T
    return h[:, :2] / h[:, 2:3]


def _sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest-pixel values at ``uv`` (M, 2); NaN rows outside the image."""
    h, w = image.shape[:2]
    iu = np.rint(uv[:, 0]).astype(np.int64)
    iv = np.rint(uv[:, 1]).astype(np.int64)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h) & np.isfinite(uv).all(axis=1)
    out = np.full((len(uv),) + image.shape[2:], np.nan)
    out[inside] = image[iv[inside], iu[inside]]
    return out


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    return image if image.ndim == 2 else cv2.cvtColor(
        np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)


def square_intensities(image: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean gray level of every square around and between the detected corners.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order.

    Returns
    -------
    ndarray, shape (ny + 1, nx + 1)
        Square ``[b, a]`` lies between grid rows ``b - 1, b`` and columns ``a - 1, a``
        (the outer ring of squares extrapolated with the grid homography); NaN where
        the square's centre region is outside the image.
    """
    gray = _gray(image).astype(np.float64)
    ny, nx = grid.shape[:2]
    jj, ii = np.mgrid[0:ny, 0:nx]
    H, _ = cv2.findHomography(np.column_stack([ii.ravel(), jj.ravel()]).astype(np.float64),
                              grid.reshape(-1, 2).astype(np.float64), 0)
    # 5 x 5 samples over the central half of each square average out noise.
    offs = np.linspace(-0.25, 0.25, 5)
    oa, ob = np.meshgrid(offs, offs)
    out = np.empty((ny + 1, nx + 1))
    for b in range(ny + 1):
        for a in range(nx + 1):
            pts = np.column_stack([(a - 0.5) + oa.ravel(), (b - 0.5) + ob.ravel()])
            vals = _sample(gray, _apply_h(H, pts))
            out[b, a] = np.nanmean(vals) if np.isfinite(vals).sum() >= 5 else np.nan
    return out


def _board_square_index(order: str, a: np.ndarray, b: np.ndarray, nx: int, ny: int):
    """Board square indices (i along x, j along y) of detection squares (a, b)."""
    if order == "identity":
        return a, b
    if order == "rot180":
        return nx - a, ny - b
    if order == "flip_lr":
        return nx - a, b
    return a, ny - b


def colour_candidates(image: np.ndarray, grid: np.ndarray, board: Board
                      ) -> tuple[tuple[str, ...], float]:
    """Orders consistent with the observed square colours.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order.
    board : Board

    Returns
    -------
    candidates : tuple of str
        Subset of :data:`ORDERS` (all four when the colours decide nothing or the
        contrast is too low to read them).
    contrast : float
        Mean gray level of the squares the identity order predicts white minus
        those it predicts black (0..255 units); its sign is what the test reads.
    """
    nx, ny = board.inner_corners
    levels = square_intensities(image, grid)
    bb, aa = np.mgrid[0:ny + 1, 0:nx + 1]
    seen = np.isfinite(levels)

    def contrast_of(order):
        i, j = _board_square_index(order, aa, bb, nx, ny)
        black = board.square_is_black(i, j)
        return float(levels[seen & ~black].mean() - levels[seen & black].mean())

    contrasts = {o: contrast_of(o) for o in ORDERS}
    if abs(contrasts["identity"]) < _MIN_CONTRAST:
        return ORDERS, contrasts["identity"]
    return tuple(o for o in ORDERS if contrasts[o] > 0), contrasts["identity"]


def _marker_mask(image: np.ndarray, colour: str) -> np.ndarray:
    hsv = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2HSV)
    hue, sat, val = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    hue_ok = np.zeros(hue.shape, dtype=bool)
    for lo, hi in MARKER_HUES[colour]:
        hue_ok |= (hue >= lo) & (hue <= hi)
    return hue_ok & (sat >= _MIN_SATURATION) & (val >= _MIN_VALUE)


def marker_scores(image: np.ndarray, grid: np.ndarray, board: Board
                  ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """How well each order's predicted marker position matches the marker colour.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB image.
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order.
    board : Board
        Must have a ``marker`` colour.

    Returns
    -------
    scores : dict str -> float
        Per order, the fraction of the in-image samples of the predicted dot
        (within 0.7 of its radius) that have the marker colour; NaN when less than
        15 % of the dot would be inside the image.
    centres : dict str -> ndarray, shape (2,)
        Predicted dot centre in px per order (may lie outside the image).
    """
    if board.marker is None:
        raise ValueError("marker_scores needs a board with a marker colour")
    image = np.asarray(image)
    if image.ndim != 3:
        raise ValueError("marker detection needs an RGB image")
    mask = _marker_mask(image, board.marker).astype(np.float64)
    centre = board.marker_xy_mm()
    # Concentric rings of samples covering the dot's disc evenly.
    rad, ang = np.meshgrid(np.linspace(0.0, 1.0, 6)[1:] * _DOT_SAMPLE_FRACTION,
                           np.linspace(0.0, 2 * np.pi, 24, endpoint=False))
    disc = centre + board.marker_radius_mm * np.column_stack(
        [(rad * np.cos(ang)).ravel(), (rad * np.sin(ang)).ravel()])
    disc = np.vstack([centre, disc])
    scores, centres = {}, {}
    for order in ORDERS:
        H = board_homography(board, apply_order(grid, order))
        vals = _sample(mask, _apply_h(H, disc))
        visible = np.isfinite(vals)
        centres[order] = _apply_h(H, centre)[0]
        scores[order] = (float(vals[visible].mean()) if visible.mean() >= _MIN_VISIBLE
                         else float("nan"))
    return scores, centres


def prior_order(grid: np.ndarray, candidates: tuple[str, ...]) -> str:
    """The candidate whose board x axis points most to the right in the image.

    Parameters
    ----------
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order.
    candidates : tuple of str
        Orders to choose from (ties go to the earlier one in :data:`ORDERS`).

    Returns
    -------
    str
    """
    def rightwards(order):
        g = apply_order(grid, order)
        return float(np.mean(g[:, -1, 0] - g[:, 0, 0]))

    return max(sorted(candidates, key=ORDERS.index), key=rightwards)


@dataclass(frozen=True)
class OrderResolution:
    """Outcome of :func:`resolve_order` for one camera.

    Attributes
    ----------
    order : str
        Order to apply to the detected grid (:func:`apply_order`).
    source : str
        ``"override"``, ``"marker"``, ``"unique"`` or ``"prior"`` (guessed).
    candidates : tuple of str
        Orders consistent with the square colours.
    contrast : float
        Colour-test contrast (see :func:`colour_candidates`).
    marker_scores : dict
        Per-order marker scores (empty without a marker).
    marker_uv : ndarray, shape (2,)
        Predicted marker centre under the chosen order (NaN without a marker).
    """

    order: str
    source: str
    candidates: tuple[str, ...]
    contrast: float
    marker_scores: dict = field(default_factory=dict)
    marker_uv: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))


def resolve_order(
    image: np.ndarray,
    grid: np.ndarray,
    board: Board,
    *,
    override: str | None = None,
    camera: str = "camera",
) -> OrderResolution:
    """Decide which of the four orders maps a detected grid onto the board.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The view the grid was detected in.
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order.
    board : Board
    override : str, optional
        Explicit order (one of :data:`ORDERS`); wins over everything else. A
        disagreement with the square colours is logged as a warning.
    camera : str
        Camera name used in log messages.

    Returns
    -------
    OrderResolution
    """
    grid = np.asarray(grid, dtype=np.float64)
    candidates, contrast = colour_candidates(image, grid, board)
    scores: dict[str, float] = {}
    centres: dict[str, np.ndarray] = {}
    if board.marker is not None and np.asarray(image).ndim == 3:
        scores, centres = marker_scores(image, grid, board)

    def result(order, source):
        uv = centres.get(order, np.full(2, np.nan))
        return OrderResolution(order, source, candidates, contrast, scores, uv)

    if override is not None:
        if override not in ORDERS:
            raise InputError(f"camera {camera}: corner order override must be one of "
                             f"{ORDERS}, got {override!r}")
        if override not in candidates:
            log.warning("camera %s: order override %r contradicts the square colours "
                        "(they allow %s); applying the override", camera, override,
                        list(candidates))
        return result(override, "override")

    if scores:
        ranked = sorted((s, -ORDERS.index(o), o) for o, s in scores.items() if np.isfinite(s))
        if ranked:
            best, _, order = ranked[-1]
            second = ranked[-2][0] if len(ranked) > 1 else 0.0
            if best >= _MIN_MARKER_SCORE and second < 0.5 * best:
                if order not in candidates:
                    log.warning("camera %s: the %s marker gives order %r, which the square "
                                "colours rule out (they allow %s); check the board's "
                                "first_square; trusting the marker", camera, board.marker,
                                order, list(candidates))
                return result(order, "marker")
        log.warning("camera %s: %s marker not found near any outer board corner "
                    "(scores %s)", camera, board.marker,
                    {o: round(s, 2) for o, s in scores.items()})

    if len(candidates) == 1:
        return result(candidates[0], "unique")
    order = prior_order(grid, candidates)
    log.warning(
        "camera %s: corner order GUESSED as %r by the prior 'the board x axis points "
        "rightwards in the image' (the square colours allow %s); if this camera ends up "
        "in the wrong place, put a coloured dot on the board (marker=...) or set "
        "order_overrides={%r: '<one of %s>'}", camera, order, list(candidates), camera,
        "|".join(ORDERS))
    return result(order, "prior")
