"""Resolving the order of a detected corner grid against the board.

A detector returns the ``(ny, nx)`` corner grid in one of four orders relative to
the board's own numbering (:meth:`Board.object_points`): ``identity``,
``rot180`` (both axes reversed), ``flip_lr`` (columns reversed) or ``flip_ud``
(rows reversed). The two flips arise for a translucent board seen from behind
(mirrored), ``rot180`` from the board's 180-degree symmetry. Each order gives a
perfect reprojection error but a different camera pose, so it must be resolved:

1. ``override``: an explicit order per camera, applied as given;
2. ``marker``: a blob of the marker colour beside one outer corner
   (:func:`vessel4d.calibrate.marker.find_marker`); the order that maps that corner
   onto the board's ``marker_corner`` wins;
3. ``unique``: the square colours leave one order (they never do for a rectangular
   chessboard on their own, but the path keeps the logic general);
4. ``prior`` (guessed, with a warning): among the colour-consistent orders, the one
   whose board x axis points most to the right in the image.

Square colours: with the colour of square (0, 0) known (given, or inferred from the
marked views of the rig: :func:`first_square_vote`), the observed black/white
pattern rules out the orders that would swap the colours. Reversing the columns
changes the parity of a square's index by ``nx`` (the number of inner corners along
x, i.e. squares - 1), so a flip along an axis with an odd number of inner corners
swaps the colours. For the paper's 7 x 5 inner corners both flips swap them and
``rot180`` keeps them: the colours separate {identity, rot180} from {flip_lr,
flip_ud}.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from vessel4d.calibrate.board import Board
from vessel4d.calibrate.marker import (
    ORDER_NAMES,
    MarkerFinding,
    find_marker,
    settle_with_colours,
    square_means,
)
from vessel4d.errors import InputError

__all__ = [
    "ORDERS",
    "OrderResolution",
    "apply_order",
    "colour_candidates",
    "first_square_vote",
    "order_handedness",
    "prior_order",
    "resolve_order",
]

log = logging.getLogger("vessel4d")

#: The four grid orders, in the order used to break ties.
ORDERS = ORDER_NAMES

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


def order_handedness(grid: np.ndarray, order: str) -> int:
    """Which side of the board a pinhole camera seeing ``grid`` in ``order`` is on.

    Parameters
    ----------
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order, px.
    order : str

    Returns
    -------
    int
        ``+1`` when the ordered grid's board x and y axes appear clockwise in the
        image (pixel y down) - the camera is on the board's +z side, seeing the
        board model unmirrored -, ``-1`` when counter-clockwise (the -z side, a
        mirrored view through a translucent board).
    """
    g = apply_order(np.asarray(grid, dtype=np.float64), order)
    ex = g[:, -1].mean(axis=0) - g[:, 0].mean(axis=0)
    ey = g[-1, :].mean(axis=0) - g[0, :].mean(axis=0)
    # Camera at +z looking down: board x -> image right, board y -> image up.
    return 1 if ex[0] * ey[1] - ex[1] * ey[0] < 0 else -1


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    return image if image.ndim == 2 else cv2.cvtColor(
        np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)


def _board_square_index(order: str, a: np.ndarray, b: np.ndarray, nx: int, ny: int):
    """Board square indices (i along x, j along y) of detection squares (a, b)."""
    if order == "identity":
        return a, b
    if order == "rot180":
        return nx - a, ny - b
    if order == "flip_lr":
        return nx - a, b
    return a, ny - b


def _contrasts(image: np.ndarray, grid: np.ndarray, board: Board, first_square: str):
    """Per order: mean level of predicted-white minus predicted-black squares."""
    nx, ny = board.inner_corners
    levels = square_means(_gray(image), grid)
    bb, aa = np.mgrid[0:ny + 1, 0:nx + 1]
    seen = np.isfinite(levels)
    out = {}
    for order in ORDERS:
        i, j = _board_square_index(order, aa, bb, nx, ny)
        black = board.square_is_first_colour(i, j)
        if first_square == "white":
            black = ~black
        out[order] = float(levels[seen & ~black].mean() - levels[seen & black].mean())
    return out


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
    contrasts = _contrasts(image, grid, board, board.first_square)
    if abs(contrasts["identity"]) < _MIN_CONTRAST:
        return ORDERS, contrasts["identity"]
    return tuple(o for o in ORDERS if contrasts[o] > 0), contrasts["identity"]


def first_square_vote(image: np.ndarray, grid: np.ndarray, order: str, board: Board
                      ) -> str | None:
    """The colour board square (0, 0) has in this view, if ``order`` is right.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order.
    order : str
        The view's order (from its marker or an override).
    board : Board

    Returns
    -------
    {"black", "white"} or None
        None when the black/white contrast is too low to read.
    """
    contrast = _contrasts(image, grid, board, "black")[order]
    if abs(contrast) < _MIN_CONTRAST:
        return None
    return "black" if contrast > 0 else "white"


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
    marker : MarkerFinding or None
        What the marker search found (None without a marker).
    """

    order: str
    source: str
    candidates: tuple[str, ...]
    contrast: float
    marker: MarkerFinding | None = None

    @property
    def colour_conflict(self) -> bool:
        """Whether the applied order contradicts the square colours."""
        return self.order not in self.candidates

    @property
    def marker_uv(self) -> np.ndarray:
        """Centroid of the mark found, px, shape (2,) (NaN: none)."""
        return np.full(2, np.nan) if self.marker is None else self.marker.centroid_uv


def resolve_order(
    image: np.ndarray,
    grid: np.ndarray,
    board: Board,
    *,
    override: str | None = None,
    marker: MarkerFinding | None = None,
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
    marker : MarkerFinding, optional
        A marker search already done on this view; by default
        :func:`~vessel4d.calibrate.marker.find_marker` runs when the board has a
        marker colour.
    camera : str
        Camera name used in log messages.

    Returns
    -------
    OrderResolution
    """
    grid = np.asarray(grid, dtype=np.float64)
    candidates, contrast = colour_candidates(image, grid, board)
    if marker is None and board.marker is not None and np.asarray(image).ndim == 3:
        marker = find_marker(image, grid, board)
    if marker is not None and marker.status == "ambiguous":
        marker = settle_with_colours(marker, grid, board, candidates)

    def result(order, source):
        return OrderResolution(order, source, candidates, contrast, marker)

    if override is not None:
        if override not in ORDERS:
            raise InputError(f"camera {camera}: corner order override must be one of "
                             f"{ORDERS}, got {override!r}")
        if override not in candidates:
            log.warning("camera %s: order override %r contradicts the square colours "
                        "(they allow %s); applying the override", camera, override,
                        list(candidates))
        return result(override, "override")

    if marker is not None and marker.order is not None:
        if marker.order not in candidates:
            log.warning("camera %s: the %s mark gives order %r, which the square colours "
                        "rule out (they allow %s with square (0, 0) %s); trusting the mark",
                        camera, board.marker, marker.order, list(candidates),
                        board.first_square)
        return result(marker.order, "marker")
    if marker is not None:
        log.warning("camera %s: %s", camera, marker.message)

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
