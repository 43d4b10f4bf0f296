"""Chessboard corner detection with fallbacks and sub-pixel refinement.

The detector tries, in order, until one returns a planar grid (each for both
pattern orientations, ``(nx, ny)`` then ``(ny, nx)``):

1. ``sb``: ``cv2.findChessboardCornersSB`` with ``CALIB_CB_NORMALIZE_IMAGE`` (fast,
   robust to blur and uneven light; finds every synthetic render);
2. ``classic``: the classic ``cv2.findChessboardCorners`` with no flags (one global
   threshold). On the real photographs of the paper's rig (1360 px tiles, squares of
   ~100 px, paper texture and glare) it is the detector that finds all three boards,
   in 0.1 s each, where the SB search finds none of them;
3. ``classic-adaptive``: the classic detector with ``CALIB_CB_ADAPTIVE_THRESH``
   (locally uneven light, glare on part of the board);
4. ``classic-default``: with ``CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE``,
   OpenCV's default flags;
5. ``sb-half``, ``classic-half``, ``sb-quarter``, ``classic-quarter``: SB and classic
   on the image downscaled by 2, then 4 (``cv2.INTER_AREA``), the corners mapped back
   to full resolution (``u = (u_s + 0.5) / s - 0.5``) and refined there. Both detectors
   are tuned for squares of tens of pixels; large, softly focused squares of a
   high-resolution camera are found after downscaling;
6. ``classic-double``: the classic detector on the image upscaled by 2 (cubic), for
   small boards (squares of 10-20 px);
7. ``sb-exhaustive``: SB with ``CALIB_CB_EXHAUSTIVE`` (slower, finds boards near the
   image edge and strongly foreshortened ones);
8. ``sb-accurate``: the same with ``CALIB_CB_ACCURACY`` added (slower still; its
   corners survive very oblique views where the plain exhaustive search returns
   corners pixels off);
9. ``sb-clahe``: the exhaustive search on a CLAHE-equalised image (dim translucent
   boards seen from below).

A found grid must alternate dark and light: every square between its corners must
differ from each neighbour by a quarter of the median contrast, in the direction of
its colour (:func:`checker_consistent`; a grid found on the board's outer edges, which
SB returned on small boards, spans squares of both colours and fails), else the next
detector is tried.

Every found grid is checked for planarity: a board is a plane, so its corners obey
one homography (up to lens distortion). A grid whose largest residual from the
least-squares homography exceeds 10 % of its median corner spacing is rejected and
the next detector tried (on a 20-degree-tilted board seen at grazing angle the
exhaustive SB search returned corners 6 px off, spacing 25 px); if every detector's
grid fails, the most planar one is returned with a warning.

Why ``cornerSubPix`` after every detector, although SB corners are already
sub-pixel: on anti-aliased renders of the paper's rig the SB corners are off the
true corners by 0.15 px RMS (0.10 px with ``CALIB_CB_ACCURACY``, at 5x the time);
the gradient-orthogonality refinement of ``cornerSubPix`` with a window of about a
quarter of the corner spacing brings this to 0.02-0.03 px (measured against the
analytic corners; see ``docs/calibration.md``). The same refinement, at full
resolution, follows every detector, so that all cameras get the same corner
estimator.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["DETECTORS", "Detection", "checker_consistent", "detect_charuco", "detect_corners",
           "grid_homography", "grid_to_image", "planarity_residual", "square_means",
           "subpixel_window"]

# cornerSubPix stops after this many iterations or when a corner moves < eps px.
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
# The refinement window (half size) as a fraction of the smallest corner spacing:
# it must stay well inside the four squares around a corner.
_WINDOW_FRACTION = 0.25
_WINDOW_MIN, _WINDOW_MAX = 2, 15
# ChArUco: the markers' edges start 0.125 of a square from each corner.
_CHARUCO_WINDOW_FRACTION = 0.1
# Largest homography residual accepted, as a fraction of the median corner spacing.
_MAX_PLANAR_RESIDUAL = 0.1
# A rescaled detection needs at least this many pixels along the image's short side,
# and upscaling stops at this many along the long side.
_MIN_RESCALED_PX = 160
_MAX_RESCALED_PX = 2000

log = logging.getLogger("vessel4d")


@dataclass(frozen=True)
class Detection:
    """Corners of one chessboard view in detection order.

    Attributes
    ----------
    grid : ndarray, shape (ny, nx, 2), float64
        Corner pixel coordinates (u, v), pixel centres at integers. Adjacent
        indices are adjacent board corners, but which board corner is ``[0, 0]``
        is up to the detector (see :mod:`vessel4d.calibrate.order`).
    method : str
        The detector that succeeded (one of :data:`DETECTORS`, e.g. ``"sb"``,
        ``"classic"``, ``"sb-half"``), with ``"+transposed"`` when the board was
        found with the swapped pattern size.
    subpix_window : int
        Half window of the ``cornerSubPix`` refinement in px (0: not refined).
    """

    grid: np.ndarray
    method: str
    subpix_window: int

    @property
    def corners(self) -> np.ndarray:
        """Row-major corners, shape (ny * nx, 2)."""
        return self.grid.reshape(-1, 2)


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        gray = image
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        gray = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
    else:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {image.shape}")
    if gray.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {gray.dtype}")
    return np.ascontiguousarray(gray)


def _rescaled(find, scale: float):
    """``find`` on the image resized by ``scale``, corners mapped back to full size."""
    def run(gray, pattern):
        h, w = gray.shape
        size = (int(round(w * scale)), int(round(h * scale)))
        if min(size) < _MIN_RESCALED_PX or max(size) > _MAX_RESCALED_PX:
            return False, None
        interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
        found, corners = find(cv2.resize(gray, size, interpolation=interpolation), pattern)
        if not found or corners is None:
            return False, None
        # Pixel centres at integers in both images: u + 0.5 = (u_s + 0.5) w / w_s.
        corners = corners.astype(np.float64)
        corners[..., 0] = (corners[..., 0] + 0.5) * (w / size[0]) - 0.5
        corners[..., 1] = (corners[..., 1] + 0.5) * (h / size[1]) - 0.5
        return True, corners
    return run


def _detectors():
    """(name, find(gray, pattern) -> (found, corners)) in the order they are tried."""
    sb = cv2.CALIB_CB_NORMALIZE_IMAGE
    adaptive = cv2.CALIB_CB_ADAPTIVE_THRESH
    clahe = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8))

    def find_sb(g, p):
        return cv2.findChessboardCornersSB(g, p, flags=sb)

    def find_classic(g, p):
        return cv2.findChessboardCorners(g, p, flags=0)

    return (
        ("sb", find_sb),
        ("classic", find_classic),
        ("classic-adaptive", lambda g, p: cv2.findChessboardCorners(g, p, flags=adaptive)),
        ("classic-default", lambda g, p: cv2.findChessboardCorners(
            g, p, flags=adaptive | cv2.CALIB_CB_NORMALIZE_IMAGE)),
        ("sb-half", _rescaled(find_sb, 0.5)),
        ("classic-half", _rescaled(find_classic, 0.5)),
        ("sb-quarter", _rescaled(find_sb, 0.25)),
        ("classic-quarter", _rescaled(find_classic, 0.25)),
        ("classic-double", _rescaled(find_classic, 2.0)),
        ("sb-exhaustive",
         lambda g, p: cv2.findChessboardCornersSB(g, p, flags=sb | cv2.CALIB_CB_EXHAUSTIVE)),
        ("sb-accurate",
         lambda g, p: cv2.findChessboardCornersSB(
             g, p, flags=sb | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)),
        ("sb-clahe",
         lambda g, p: cv2.findChessboardCornersSB(clahe.apply(g), p,
                                                  flags=sb | cv2.CALIB_CB_EXHAUSTIVE)),
    )


#: Detector names in the order :func:`detect_corners` tries them.
DETECTORS = tuple(name for name, _ in _detectors())


def grid_homography(grid: np.ndarray) -> np.ndarray:
    """Homography from grid square units to px of a detection-order grid.

    Parameters
    ----------
    grid : ndarray, shape (ny, nx, 2)
        Corners, px; corner ``[j, i]`` is at grid units ``(i + 1, j + 1)``, so the
        squared area spans ``[0, nx + 1] x [0, ny + 1]``.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    ny, nx = grid.shape[:2]
    jj, ii = np.mgrid[0:ny, 0:nx]
    src = np.column_stack([ii.ravel() + 1.0, jj.ravel() + 1.0])
    H, _ = cv2.findHomography(src, np.asarray(grid, dtype=np.float64).reshape(-1, 2), 0)
    return H


def grid_to_image(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Apply homography ``H`` to points ``xy`` (M, 2); returns (M, 2)."""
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
    H = grid_homography(grid)
    offs = np.linspace(-0.25, 0.25, 5)
    oa, ob = np.meshgrid(offs, offs)
    bb, aa = np.mgrid[0:ny + 1, 0:nx + 1]
    # Square (a, b) spans grid units [a, a + 1] x [b, b + 1]: centre at + 0.5.
    centres = np.column_stack([aa.ravel() + 0.5, bb.ravel() + 0.5])
    pts = (centres[:, None, :] + np.stack([oa.ravel(), ob.ravel()], axis=1)[None]).reshape(-1, 2)
    uv = grid_to_image(H, pts)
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


def checker_consistent(gray: np.ndarray, grid: np.ndarray, *, min_contrast: float = 15.0,
                       min_step: float = 0.25) -> bool:
    """Whether the squares between the detected corners alternate dark and light.

    A grid found on the board's outer edges, or shifted by a row, spans squares of
    both colours between its corners: those squares are neither dark nor light. The
    test is local, so that glare or a light gradient across the board (a black square
    under glare brighter than a white one in the shade) does not fail it.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    grid : ndarray, shape (ny, nx, 2)
        Corners, px.
    min_contrast : float
        Least difference of the two colours' median levels (0..255).
    min_step : float
        Least step from every interior square to each neighbour, as a fraction of
        that difference, in the direction of the square's colour.

    Returns
    -------
    bool
    """
    levels = square_means(gray, grid)[1:-1, 1:-1]
    if levels.size < 2 or not np.isfinite(levels).all():
        return True  # too small to judge (or partly outside): planarity decides
    bb, aa = np.mgrid[0:levels.shape[0], 0:levels.shape[1]]
    even = (aa + bb) % 2 == 0
    light = even if np.median(levels[even]) > np.median(levels[~even]) else ~even
    contrast = float(np.median(levels[light]) - np.median(levels[~light]))
    if contrast < min_contrast:
        return False
    # Light-minus-dark difference of every pair of edge-adjacent squares.
    steps = np.concatenate([
        np.where(light[:, :-1], levels[:, :-1] - levels[:, 1:],
                 levels[:, 1:] - levels[:, :-1]).ravel(),
        np.where(light[:-1, :], levels[:-1, :] - levels[1:, :],
                 levels[1:, :] - levels[:-1, :]).ravel()])
    return bool(np.all(steps >= min_step * contrast))


def subpixel_window(grid: np.ndarray, *, fraction: float = _WINDOW_FRACTION) -> int:
    """Half window of the sub-pixel refinement for a detected grid.

    Parameters
    ----------
    grid : ndarray, shape (ny, nx, 2)
        Corner pixels.

    Returns
    -------
    int
        ``clip(round(fraction * s), 2, 15)`` px with ``s`` the smallest distance
        between grid neighbours, so the window never reaches the next corner.
    """
    grid = np.asarray(grid, dtype=np.float64)
    dx = np.linalg.norm(np.diff(grid, axis=1), axis=-1)
    dy = np.linalg.norm(np.diff(grid, axis=0), axis=-1)
    spacing = float(min(dx.min(), dy.min()))
    return int(np.clip(round(fraction * spacing), _WINDOW_MIN, _WINDOW_MAX))


def planarity_residual(grid: np.ndarray) -> float:
    """Largest distance of a grid's corners from their best homography, in spacings.

    Parameters
    ----------
    grid : ndarray, shape (ny, nx, 2)
        Corner pixels.

    Returns
    -------
    float
        ``max |uv - H(i, j)| / median neighbour spacing`` with ``H`` the
        least-squares homography from the grid indices to the pixels.
    """
    grid = np.asarray(grid, dtype=np.float64)
    ny, nx = grid.shape[:2]
    jj, ii = np.mgrid[0:ny, 0:nx]
    idx = np.column_stack([ii.ravel(), jj.ravel()]).astype(np.float64)
    uv = grid.reshape(-1, 2)
    H, _ = cv2.findHomography(idx, uv, 0)
    if H is None:
        return float("inf")
    h = np.column_stack([idx, np.ones(len(idx))]) @ H.T
    residual = np.linalg.norm(h[:, :2] / h[:, 2:3] - uv, axis=1).max()
    spacing = np.median(np.concatenate([
        np.linalg.norm(np.diff(grid, axis=1), axis=-1).ravel(),
        np.linalg.norm(np.diff(grid, axis=0), axis=-1).ravel()]))
    return float(residual / spacing)


def detect_corners(
    image: np.ndarray,
    inner_corners: tuple[int, int] = (7, 5),
    *,
    subpix: bool = True,
    subpix_window: int | None = None,
) -> Detection | None:
    """Find the inner corners of a chessboard in one image.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
        RGB (or gray) image.
    inner_corners : (int, int)
        Inner corners along the board's x and y (``(7, 5)`` for 8 x 6 squares).
    subpix : bool
        Refine every corner with ``cv2.cornerSubPix`` (see the module docstring).
    subpix_window : int, optional
        Half window of the refinement in px; default :func:`subpixel_window`.

    Returns
    -------
    Detection or None
        None when no detector finds the full grid.
    """
    gray = _gray(image)
    nx, ny = (int(n) for n in inner_corners)
    best: tuple[float, Detection] | None = None
    for name, find in _detectors():
        for pattern, transposed in (((nx, ny), False), ((ny, nx), True)):
            found, corners = find(gray, pattern)
            if not found or corners is None or len(corners) != nx * ny:
                continue
            # OpenCV returns pattern[1] rows of pattern[0] corners.
            grid = corners.reshape(pattern[1], pattern[0], 2).astype(np.float64)
            if transposed:
                grid = grid.transpose(1, 0, 2)
            window = 0
            if subpix:
                window = int(subpix_window) if subpix_window else subpixel_window(grid)
                refined = cv2.cornerSubPix(
                    gray, grid.reshape(-1, 1, 2).astype(np.float32), (window, window),
                    (-1, -1), _SUBPIX_CRITERIA)
                grid = refined.reshape(ny, nx, 2).astype(np.float64)
            method = name + ("+transposed" if transposed else "")
            detection = Detection(grid=np.ascontiguousarray(grid), method=method,
                                  subpix_window=window)
            if not checker_consistent(gray, grid):
                log.debug("%s: corners found but the squares between them do not alternate "
                          "dark and light; trying the next detector", method)
                break
            residual = planarity_residual(grid)
            if residual <= _MAX_PLANAR_RESIDUAL:
                return detection
            if best is None or residual < best[0]:
                best = (residual, detection)
            break  # the swapped pattern finds the same grid; try the next detector
    if best is not None:
        log.warning("chessboard corners found (%s) but off a plane by %.2f corner spacings "
                    "(limit %.2f); using them anyway", best[1].method, best[0],
                    _MAX_PLANAR_RESIDUAL)
        return best[1]
    return None


def detect_charuco(
    image: np.ndarray,
    board,
    *,
    subpix: bool = True,
    subpix_window: int | None = None,
) -> Detection | None:
    """Find all inner corners of a ChArUco board, in board order.

    ``cv2.aruco.CharucoDetector`` identifies every corner by its id, so the grid
    comes out in the board's own order (no ambiguity). A translucent board seen
    from behind shows mirrored ArUco markers, which the detector does not accept;
    the mirrored image is tried second and the corners mapped back. The
    ``cornerSubPix`` window is 0.1 of the corner spacing (not 0.25): the ArUco
    markers start 0.125 of a square from each corner and their edges would pull a
    larger window off the saddle point (measured: 0.7-1.2 px errors with 0.25,
    0.16-0.24 px with 0.1, on cv2's own board image warped into the paper rig).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
    board : vessel4d.calibrate.Board
        With ``kind="charuco"``.
    subpix, subpix_window
        As in :func:`detect_corners`.

    Returns
    -------
    Detection or None
        ``grid`` in board order (corner id ``k`` = object point ``k``); None unless
        every corner was found.
    """
    gray = _gray(image)
    nx, ny = board.inner_corners
    detector = cv2.aruco.CharucoDetector(board.charuco_board())
    w = gray.shape[1]
    for mirrored in (False, True):
        view = cv2.flip(gray, 1) if mirrored else gray
        corners, ids, _, _ = detector.detectBoard(view)
        if ids is None or len(ids) != nx * ny:
            continue
        uv = np.empty((nx * ny, 2))
        uv[ids.ravel()] = corners.reshape(-1, 2)
        if mirrored:
            uv[:, 0] = (w - 1) - uv[:, 0]
        grid = uv.reshape(ny, nx, 2)
        window = 0
        if subpix:
            window = (int(subpix_window) if subpix_window
                      else subpixel_window(grid, fraction=_CHARUCO_WINDOW_FRACTION))
            grid = cv2.cornerSubPix(gray, grid.reshape(-1, 1, 2).astype(np.float32),
                                    (window, window), (-1, -1), _SUBPIX_CRITERIA)
            grid = grid.reshape(ny, nx, 2).astype(np.float64)
        return Detection(grid=np.ascontiguousarray(grid),
                         method="charuco" + ("+mirrored" if mirrored else ""),
                         subpix_window=window)
    return None
