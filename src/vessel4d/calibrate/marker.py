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
   and >= ``min_value_fraction`` (0.35) of the white squares' value: hue is noise on
   dark pixels, and ink transmits its own colour, so on white paper a mark's brightest
   channel stays well above black (two thirds of the paper's or more in the real
   views, about half for a dark green marker), while a dark object of the same hue in
   front of the board is not ink. Then a 3 x 3 opening; connected components are the
   candidate blobs.
3. **Board coordinates**: each blob's outline is mapped through the inverse of the
   grid homography into *grid square units* (the squared area spans ``[0, nx + 1] x
   [0, ny + 1]`` in detection order), so perspective, distance and camera resolution
   do not matter. Its centroid and area are those of the mapped outline.
4. **Assignment**: a blob whose centroid lies on the squared area is rejected, and so
   is one not drawn on the paper (less than ``min_paper_fraction`` of the ring around
   it, inside the image, is paper: as bright as half the white squares and not of the
   marker colour); one whose nearest outer corner is within ``max_distance_squares``
   (and clearly nearer than the second nearest) is assigned to it. Blobs at the same corner (an ink blot
   in two pieces) are merged. When blobs sit at two different corners, the larger one
   wins if it is ``dominance`` times larger, and both are reported; otherwise the mark
   is ambiguous and says so - unless the square colours allow only one of the corners
   (:func:`settle_with_colours`: on a 7 x 5 board the two colour-consistent orders
   put the mark at opposite corners, so a rival at a neighbouring corner is ruled out).
5. **One mark for the rig** (:func:`agree_across_views`): the mark is one physical
   blob, so under the right orders every camera puts it at the same place on the
   board. Where most views agree on that place, every view takes its candidate blob
   nearest to it, or loses its mark if none is near.

The corner the mark sits at, in detection order, fixes the grid order: each of the
four orders of :mod:`vessel4d.calibrate.order` maps a different detected outer corner
onto the board's ``marker_corner``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from vessel4d.calibrate.board import MARKER_CORNERS, MARKER_HUES, Board
from vessel4d.calibrate.detect import grid_homography, grid_to_image, square_means

__all__ = ["MarkerBlob", "MarkerFinding", "agree_across_views", "board_position", "find_marker",
           "marker_mask", "settle_with_colours", "white_reference"]

# The four grid orders (as in vessel4d.calibrate.order, which imports this module).
ORDER_NAMES = ("identity", "rot180", "flip_lr", "flip_ud")

log = logging.getLogger("vessel4d")

#: Default segmentation and assignment settings (see :func:`find_marker`).
HUE_TOLERANCE = 8
MIN_SATURATION = 60
MIN_VALUE = 40
MIN_VALUE_FRACTION = 0.35
MIN_PAPER_FRACTION = 0.5
MAX_DISTANCE_SQUARES = 3.0
MIN_AREA_SQUARES = 0.03
MAX_AREA_SQUARES = 9.0
DOMINANCE = 3.0
CONSENSUS_SQUARES = 1.0
# The nearest corner must be at most this fraction of the distance to the second.
_CLEAR_NEAREST = 0.5
# Components smaller than this (px) are noise whatever the board scale.
_MIN_AREA_PX = 12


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
    min_value_fraction: float = MIN_VALUE_FRACTION,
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
    min_value_fraction : float
        Lowest value as a fraction of the white reference's (with ``white_rgb``).

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    rgb = np.ascontiguousarray(np.asarray(image)[..., :3])
    if white_rgb is not None and np.all(np.isfinite(white_rgb)) and np.all(white_rgb > 0):
        gain = float(np.mean(white_rgb)) / np.asarray(white_rgb, dtype=np.float64)
        rgb = np.clip(rgb * gain[None, None, :], 0, 255).astype(np.uint8)
        min_value = max(min_value, min_value_fraction * float(np.mean(white_rgb)))
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hue, sat, val = hsv[..., 0].astype(np.int64), hsv[..., 1], hsv[..., 2]
    ok = np.zeros(hue.shape, dtype=bool)
    for lo, hi in MARKER_HUES[colour]:
        lo, hi = lo - hue_tolerance, hi + hue_tolerance
        # Hue is circular (0..180): a widened range may wrap around.
        ok |= (hue - lo) % 180 <= hi - lo
    mask = (ok & (sat >= min_saturation) & (val >= min_value)).astype(np.uint8)
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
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
    groups : tuple of (str, float)
        Every corner with a blob, as the order it implies and the blobs' total area
        in squares, largest first (how an ambiguity can still be settled:
        :func:`vessel4d.calibrate.order.resolve_order` keeps the groups whose order
        the square colours allow).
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
    groups: tuple = ()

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


def _paper_around(component: np.ndarray, paper: np.ndarray, kernel: np.ndarray,
                  box: tuple, pad: int) -> float:
    """Fraction of paper pixels in the ring around a component (inside the image)."""
    x0, y0, bw, bh = box
    h, w = component.shape
    xa, ya = max(x0 - pad, 0), max(y0 - pad, 0)
    xb, yb = min(x0 + bw + pad, w), min(y0 + bh + pad, h)
    blob = component[ya:yb, xa:xb].astype(np.uint8)
    ring = cv2.dilate(blob, kernel).astype(bool) & ~blob.astype(bool)
    if not ring.any():
        return 0.0
    return float(paper[ya:yb, xa:xb][ring].mean())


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
    min_value_fraction: float = MIN_VALUE_FRACTION,
    min_paper_fraction: float = MIN_PAPER_FRACTION,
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
    hue_tolerance, min_saturation, min_value, min_value_fraction
        Colour segmentation (:func:`marker_mask`).
    min_paper_fraction : float
        Least fraction of paper in the ring around a blob.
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
    H = grid_homography(grid)
    Hinv = np.linalg.inv(H)
    white = white_reference(image, grid)
    mask = marker_mask(image, board.marker, white_rgb=white, hue_tolerance=hue_tolerance,
                       min_saturation=min_saturation, min_value=min_value,
                       min_value_fraction=min_value_fraction)
    # Paper: at least half as bright as the white squares and not of the marker colour.
    gray = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
    paper = (gray >= 0.5 * float(np.mean(white))) & ~mask
    spacing = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=-1)))
    ring_px = max(2, int(round(0.15 * spacing)))
    ring_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring_px + 1,) * 2)
    corners = np.array([[0.0, 0.0], [nx + 1.0, 0.0], [0.0, ny + 1.0], [nx + 1.0, ny + 1.0]])
    signs = [(-1, -1), (1, -1), (-1, 1), (1, 1)]
    rejected = {"on_board": 0, "far": 0, "size": 0, "off_paper": 0}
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
        area_sq, centroid = _polygon(grid_to_image(Hinv, outline))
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
        if _paper_around(labels == k, paper, ring_kernel, (x0, y0, bw, bh), ring_px) \
                < min_paper_fraction:
            rejected["off_paper"] += 1
            continue
        border = x0 == 0 or y0 == 0 or x0 + bw == w or y0 + bh == h
        accepted.append(MarkerBlob(grid_to_image(H, centroid)[0], centroid, area_px, area_sq,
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
    summary = tuple((_order_for_corner(c, board), float(sum(b.area_squares for b in blobs)))
                    for c, blobs in ranked)
    others = tuple(b for _, blobs in ranked[1:] for b in blobs)
    if ranked[1:]:
        runner = sum(b.area_squares for b in ranked[1][1])
        where = "; ".join(f"{b.area_squares:.2f} squares at ({b.centroid_uv[0]:.0f}, "
                          f"{b.centroid_uv[1]:.0f}) px" for b in others)
        if strength < dominance * runner:
            return MarkerFinding(
                "ambiguous", None, blobs=tuple(best), ignored=others, rejected=rejected,
                groups=summary, message=f"{board.marker} blobs compete at two board corners: "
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
                         ignored=others, corner_uv=grid_to_image(H, corner_grid)[0],
                         centroid_uv=grid_to_image(H, centroid)[0], rejected=rejected,
                         message=message, groups=summary)


def _choose(finding: MarkerFinding, order: str, grid: np.ndarray, board: Board,
            note: str) -> MarkerFinding:
    """``finding`` with the blobs of the corner of ``order`` chosen."""
    blobs = tuple(finding.blobs) + tuple(finding.ignored)
    keep = tuple(b for b in blobs if _order_for_corner(b.corner, board) == order)
    rest = tuple(b for b in blobs if _order_for_corner(b.corner, board) != order)
    grid = np.asarray(grid, dtype=np.float64)
    H = grid_homography(grid)
    ny, nx = grid.shape[:2]
    sa, sb = keep[0].corner
    corner_grid = np.array([0.0 if sa < 0 else nx + 1.0, 0.0 if sb < 0 else ny + 1.0])
    weights = np.array([b.area_squares for b in keep]) + 1e-12
    centroid = np.average(np.stack([b.centroid_grid for b in keep]), axis=0, weights=weights)
    return dataclasses.replace(
        finding, status="found", order=order, blobs=keep, ignored=rest,
        corner_uv=grid_to_image(H, corner_grid)[0], centroid_uv=grid_to_image(H, centroid)[0],
        message=finding.message.replace("; the mark cannot decide", "") + "; " + note)


def settle_with_colours(finding: MarkerFinding, grid: np.ndarray, board: Board,
                        allowed: tuple) -> MarkerFinding:
    """An ambiguous finding settled by the square colours, if they leave one corner.

    Parameters
    ----------
    finding : MarkerFinding
        With ``status == "ambiguous"``.
    grid : ndarray, shape (ny, nx, 2)
        Corners in detection order, px.
    board : Board
    allowed : tuple of str
        Orders the square colours allow.

    Returns
    -------
    MarkerFinding
        ``status "found"`` at the only corner whose order the colours allow, or the
        finding unchanged.
    """
    viable = [order for order, _ in finding.groups if order in allowed]
    if finding.status != "ambiguous" or len(viable) != 1 or len(allowed) == len(ORDER_NAMES):
        return finding
    return _choose(finding, viable[0], grid, board,
                   f"the square colours allow only the blob at the corner of order "
                   f"{viable[0]!r}")


def board_position(blob: MarkerBlob, order: str, inner_corners: tuple) -> np.ndarray:
    """Where a blob lies on the board if ``order`` is right, in board grid units.

    Parameters
    ----------
    blob : MarkerBlob
    order : str
        Order of the detected grid the blob was found beside.
    inner_corners : (int, int)

    Returns
    -------
    ndarray, shape (2,)
        Centroid in the board's own grid units (the squared area spans
        ``[0, nx + 1] x [0, ny + 1]`` from its (-x, -y) corner).
    """
    nx, ny = inner_corners
    a, b = blob.centroid_grid
    flip_x, flip_y = {"identity": (False, False), "rot180": (True, True),
                      "flip_lr": (True, False), "flip_ud": (False, True)}[order]
    return np.array([nx + 1 - a if flip_x else a, ny + 1 - b if flip_y else b])


def _group_position(finding: MarkerFinding, order: str, board: Board) -> np.ndarray:
    blobs = [b for b in tuple(finding.blobs) + tuple(finding.ignored)
             if _order_for_corner(b.corner, board) == order]
    weights = np.array([b.area_squares for b in blobs]) + 1e-12
    return np.average([board_position(b, order, board.inner_corners) for b in blobs],
                      axis=0, weights=weights)


def agree_across_views(findings: dict, grids: dict, board: Board, *,
                       tolerance_squares: float = CONSENSUS_SQUARES) -> dict:
    """Make every view's mark the one the rest of the rig sees at the same place.

    The mark is one physical blob: under the right orders, all cameras put it at the
    same place on the board. Where most views that found a mark agree on its place
    (within ``tolerance_squares``), every view takes its candidate blob nearest to that
    place (a dark object beside another corner may have won in one view: under that
    corner's order it also lands beside the marked corner, but farther from where the
    others see the mark), an ambiguous view included; a view with no candidate within
    ``tolerance_squares`` of the place loses its mark (``status "ambiguous"``).

    Parameters
    ----------
    findings : dict camera -> MarkerFinding or None
    grids : dict camera -> ndarray, shape (ny, nx, 2)
        Detection-order corners of each view.
    board : Board
    tolerance_squares : float
        Farthest two views' marks may be apart and agree, in squares.

    Returns
    -------
    dict camera -> MarkerFinding or None
    """
    places = {n: _group_position(f, f.order, board) for n, f in findings.items()
              if f is not None and f.status == "found"}
    if len(places) < 2:
        return dict(findings)
    names = list(places)
    pts = np.array([places[n] for n in names])
    near = np.linalg.norm(pts[:, None] - pts[None], axis=2) <= tolerance_squares
    best = int(np.argmax(near.sum(axis=1)))
    members = np.flatnonzero(near[best])
    if len(members) < 2 or 2 * len(members) <= len(names):
        return dict(findings)  # no majority place: nothing to correct against
    consensus = np.median(pts[members], axis=0)
    out = dict(findings)
    for name, finding in findings.items():
        if finding is None or finding.status == "none":
            continue
        orders = [o for o, _ in finding.groups]
        gaps = [float(np.linalg.norm(_group_position(finding, o, board) - consensus))
                for o in orders]
        nearest = orders[int(np.argmin(gaps))]
        if min(gaps) <= tolerance_squares:
            if nearest != finding.order:
                out[name] = _choose(finding, nearest, grids[name], board,
                                    f"the blob nearest to where {len(members)} views see the "
                                    f"mark on the board was chosen")
        elif finding.status == "found":
            out[name] = dataclasses.replace(
                finding, status="ambiguous", order=None,
                message=f"{finding.message}; but the {len(members)} views that agree put the "
                        f"mark elsewhere on the board, and no blob of this view is there")
    return out
