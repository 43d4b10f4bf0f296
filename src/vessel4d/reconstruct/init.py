"""Initial Gaussian centres without COLMAP: visual hull of the frame-0 masks, or random.

The reference 4DGaussians implementation starts from a COLMAP point cloud (or, for
D-NeRF scenes, 2,000 uniform random points). Our views are calibrated and masked, so
the visual hull of the first frame is a far better start: every Gaussian begins on
(or within a voxel of) the vessel instead of in empty space.

Visual hull (Laurentini 1994) by voxel carving: a voxel survives when it projects
inside the silhouette of every view (or of at least ``min_views`` of them; a view
that does not see the voxel counts against it). Carving runs coarse to fine (about
16 cells per axis first, surviving voxels split 2 x 2 x 2 per level), so the work
follows the hull's surface, not the box volume. The test is made *conservative* so that the hull contains the
true surface at the chosen voxel size: a voxel is a sphere of radius
``voxel_mm * sqrt(3) / 2`` around its centre, and it is kept in a view when that
sphere's image (radius ``f r / depth`` px) comes within ``margin_px`` of a mask
pixel centre. The distance to the mask is one lookup in the view's Euclidean
distance transform (:func:`cv2.distanceTransform`), so carving is a vectorised
projection of all voxel centres per view.

The vessel is a thin-walled tube seen from outside, so points are drawn from the
*surface* voxels of the hull (kept voxels with a carved 6-neighbour), with a uniform
jitter inside the voxel so that the Gaussians do not start on a lattice.

Everything here is pure numpy/OpenCV on arrays, except :func:`hull_points_from_views`,
which reads a ``views`` artifact through :mod:`vessel4d.io`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from vessel4d.errors import InputError

log = logging.getLogger("vessel4d")

__all__ = [
    "VisualHull",
    "carve_visual_hull",
    "hull_points_from_views",
    "random_volume_points",
    "view_frustum_bounds",
    "visual_hull_points",
]

#: Grey of points whose colour is unknown (random init, and hull points no mask covers).
GREY = 0.5
# Voxel centres are projected in blocks of this many to bound memory (~100 MB peak).
_BLOCK = 1 << 20
# Cells per axis of the coarse grid that locates the common field of view.
_FRUSTUM_GRID = 48
# Carving is coarse to fine: the first level has about this many cells per axis, and
# each level splits the surviving voxels in 2 x 2 x 2.
_COARSE_CELLS = 16
_CHILDREN = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), axis=-1).reshape(8, 3)
# Safety of the coarse levels (see _carve): sphere-image stretch and extra rounding (px).
_COARSE_STRETCH = 1.15
_COARSE_EXTRA_PX = 1.0


def _check_cameras(K, R, t, image_size, n_views=None):
    K = np.asarray(K, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    size = np.asarray(image_size)
    n = len(K) if n_views is None else n_views
    for name, arr, shape in (("K", K, (n, 3, 3)), ("R", R, (n, 3, 3)), ("t", t, (n, 3)),
                             ("image_size", size, (n, 2))):
        if arr.shape != shape:
            raise InputError(f"visual hull: {name} has shape {arr.shape}, expected {shape} "
                             f"(one per view)")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"visual hull: {name} contains NaN or inf values")
    if n < 1:
        raise InputError("visual hull: expected at least one view, got none")
    if np.any(size <= 0):
        raise InputError(f"visual hull: image_size must be positive (width, height), got "
                         f"{size.tolist()}")
    return K, R, t, size.astype(np.int64)


def _project(K, R, t, points):
    """uv (M, 2) px and depth (M,) mm of world points in one view."""
    pc = points @ R.T + t
    depth = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (pc[:, :2] / depth[:, None]) @ K[:2, :2].T + K[:2, 2]
    return uv, depth


def _pixel_index(uv, depth, width, height):
    """Nearest pixel (col, row) of each projection and whether it lies in the image."""
    col = np.floor(uv[:, 0] + 0.5)
    row = np.floor(uv[:, 1] + 0.5)
    inside = (depth > 0) & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    col = np.where(inside, col, 0).astype(np.intp)
    row = np.where(inside, row, 0).astype(np.intp)
    return col, row, inside


def _check_bounds(bounds_mm, what="bounds_mm"):
    b = np.asarray(bounds_mm, dtype=np.float64)
    if b.shape != (2, 3) or not np.all(np.isfinite(b)) or np.any(b[1] <= b[0]):
        raise InputError(f"{what} must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] in mm with "
                         f"max > min on every axis, got {np.asarray(bounds_mm).tolist()}")
    return b


def view_frustum_bounds(K, R, t, image_size, *, min_views: int | None = None,
                        center_mm=(0.0, 0.0, 0.0), pad: float = 0.05) -> np.ndarray:
    """Axis-aligned box around the volume the views see in common, near ``center_mm``.

    A cube centred on ``center_mm`` whose half side is the largest image half
    diagonal at the centre's depth (in mm) is sampled on a 48^3 grid; the box is the
    bounding box of the grid points that project inside at least ``min_views``
    images, grown by ``pad`` of its size on every side (and one grid cell, so that
    the grid quantisation never cuts into the common volume).

    Parameters
    ----------
    K : array_like, shape (V, 3, 3)
        Pinhole intrinsics (px).
    R : array_like, shape (V, 3, 3)
        World -> camera rotations.
    t : array_like, shape (V, 3)
        World -> camera translations (mm).
    image_size : array_like, shape (V, 2)
        ``(width, height)`` of each view (px).
    min_views : int, optional, keyword-only
        Views that must see a point; default all ``V`` (the intersection of the
        view frusta).
    center_mm : array_like, shape (3,), keyword-only
        Point the views look at (the board origin, where the views are centred).
    pad : float, keyword-only
        Relative margin added on every side.

    Returns
    -------
    bounds_mm : ndarray, shape (2, 3), float64
        ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` in mm.

    Raises
    ------
    InputError
        Bad camera arrays, ``min_views`` outside 1..V, the centre behind a view, or
        no point of the cube seen by ``min_views`` views.
    """
    K, R, t, size = _check_cameras(K, R, t, image_size)
    n = len(K)
    need = n if min_views is None else int(min_views)
    if not 1 <= need <= n:
        raise InputError(f"view_frustum_bounds: min_views must be in 1..{n}, got {min_views}")
    center = np.asarray(center_mm, dtype=np.float64).reshape(3)
    half = 0.0
    for v in range(n):
        depth = (R[v] @ center + t[v])[2]
        if depth <= 0:
            raise InputError(f"view_frustum_bounds: the centre {center.tolist()} mm is behind "
                             f"view {v} (depth {depth:.3g} mm)")
        half_diag_px = 0.5 * math.hypot(size[v, 0] / K[v, 0, 0], size[v, 1] / K[v, 1, 1])
        half = max(half, depth * half_diag_px)
    axis = np.linspace(-half, half, _FRUSTUM_GRID)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3) + center
    seen = np.zeros(len(grid), dtype=np.int32)
    for v in range(n):
        uv, depth = _project(K[v], R[v], t[v], grid)
        seen += ((depth > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= size[v, 0] - 0.5)
                 & (uv[:, 1] >= -0.5) & (uv[:, 1] <= size[v, 1] - 0.5))
    common = grid[seen >= need]
    if len(common) == 0:
        raise InputError(f"view_frustum_bounds: no point within {half:.3g} mm of "
                         f"{center.tolist()} is seen by {need} of the {n} views")
    cell = axis[1] - axis[0]
    lo, hi = common.min(axis=0), common.max(axis=0)
    grow = pad * (hi - lo) + cell
    return np.stack([lo - grow, hi + grow])


@dataclass(frozen=True)
class VisualHull:
    """A carved voxel hull.

    Attributes
    ----------
    origin_mm : ndarray, shape (3,)
        Corner of voxel (0, 0, 0) (the ``bounds_mm`` minimum), mm.
    voxel_mm : float
        Voxel edge, mm.
    shape : tuple of int
        Grid size (voxels per axis) covering the carving box.
    ijk : ndarray of int64, shape (M, 3)
        Integer coordinates of the kept voxels, unique, in carving order.
    surface : ndarray of bool, shape (M,)
        Kept voxels with a carved (or out-of-grid) face neighbour.
    """

    origin_mm: np.ndarray
    voxel_mm: float
    shape: tuple
    ijk: np.ndarray
    surface: np.ndarray

    def centres(self) -> np.ndarray:
        """Centres (M, 3) of the kept voxels, mm."""
        return self.origin_mm + (self.ijk + 0.5) * self.voxel_mm

    @property
    def volume_mm3(self) -> float:
        """Volume of the kept voxels, mm^3."""
        return float(len(self.ijk)) * self.voxel_mm ** 3

    def contains(self, points_mm) -> np.ndarray:
        """Whether each point (N, 3) mm lies in a kept voxel -> (N,) bool."""
        p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        cell = np.floor((p - self.origin_mm) / self.voxel_mm).astype(np.int64)
        shape = np.asarray(self.shape, dtype=np.int64)
        inside = np.all((cell >= 0) & (cell < shape), axis=1)
        strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
        kept = np.sort(self.ijk @ strides)
        target = np.where(inside[:, None], cell, 0) @ strides
        pos = np.minimum(np.searchsorted(kept, target), len(kept) - 1)
        return inside & (kept[pos] == target)


def carve_visual_hull(masks, K, R, t, image_size, *, unknown=None, bounds_mm=None,
                      voxel_mm: float = 0.5, min_views: int | None = None,
                      margin_px: float = math.sqrt(2.0)) -> VisualHull:
    """Carve the conservative visual hull of one frame's masks (coarse to fine).

    Parameters are those of :func:`visual_hull_points` (``masks``, ``K``, ``R``,
    ``t``, ``image_size``, ``unknown``, ``bounds_mm``, ``voxel_mm``, ``min_views``,
    ``margin_px``).

    Returns
    -------
    VisualHull
        The kept voxels of edge ``voxel_mm`` and which of them are on the surface.

    Raises
    ------
    InputError
        As :func:`visual_hull_points`.
    """
    masks, K, R, t, size, need = _check_hull_inputs(masks, K, R, t, image_size, None, min_views,
                                                    voxel_mm, margin_px)
    n_views, height, width = masks.shape
    bounds = (view_frustum_bounds(K, R, t, size) if bounds_mm is None
              else _check_bounds(bounds_mm))
    # Distance (px) from every pixel to the nearest mask pixel centre: one lookup per
    # voxel and view decides whether the voxel's image touches the silhouette.
    dist = [_distance_to(masks[v]) for v in range(n_views)]
    tests = [(dist, need)]
    if unknown is not None:
        unknown = np.asarray(unknown).astype(bool, copy=False)
        if unknown.shape != masks.shape:
            raise InputError(f"visual hull: unknown has shape {unknown.shape}, expected the "
                             f"masks' {masks.shape}")
        # An unknown pixel may hide the vessel, so it carves nothing; but a voxel must
        # still be vessel in most views, or an occluder's own volume (seen as unknown
        # everywhere) would join the hull.
        tests = [([_distance_to(masks[v] | unknown[v]) for v in range(n_views)], need),
                 (dist, n_views // 2 + 1)]
    ratio = max(float(np.max(bounds[1] - bounds[0])) / voxel_mm / _COARSE_CELLS, 1.0)
    levels = math.ceil(math.log2(ratio))
    coarse_shape = np.maximum(np.ceil((bounds[1] - bounds[0]) / (voxel_mm * 2 ** levels)),
                              1).astype(np.int64)
    ijk = np.stack(np.meshgrid(*(np.arange(n) for n in coarse_shape), indexing="ij"),
                   axis=-1).reshape(-1, 3)
    cams = (K, R, t, width, height)
    for level in range(levels, -1, -1):
        size_mm = voxel_mm * 2 ** level
        centres = bounds[0] + (ijk + 0.5) * size_mm
        keep = _carve(centres, size_mm, cams, tests, margin_px, final=level == 0)
        ijk = ijk[keep]
        if level:
            ijk = (2 * ijk[:, None, :] + _CHILDREN[None]).reshape(-1, 3)
    shape = tuple(int(n) for n in coarse_shape * 2 ** levels)
    if len(ijk) == 0:
        raise InputError("visual hull: no voxel lies inside the masks of enough views; check "
                         "that the masks belong to the given cameras, or lower min_views")
    hull = VisualHull(bounds[0].copy(), float(voxel_mm), shape, ijk, _on_surface(ijk, shape))
    log.info("visual hull: %d voxels of %.3g mm kept (%.4g mm^3), %d on the surface, "
             "%d views (min_views %d%s)", len(ijk), voxel_mm, hull.volume_mm3,
             int(hull.surface.sum()), n_views, need,
             "" if len(tests) == 1 else f"; unknown pixels carve nothing, vessel in {tests[1][1]}")
    return hull


def _distance_to(region: np.ndarray) -> np.ndarray:
    """Distance (px) from every pixel to the nearest pixel centre of ``region``."""
    return cv2.distanceTransform((~region).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _check_hull_inputs(masks, K, R, t, image_size, images, min_views, voxel_mm, margin_px):
    masks = np.asarray(masks).astype(bool, copy=False)
    if masks.ndim != 3:
        raise InputError(f"visual hull: masks must be (view, height, width) bool, got shape "
                         f"{masks.shape}")
    n_views, height, width = masks.shape
    K, R, t, size = _check_cameras(K, R, t, image_size, n_views)
    if np.any(size != (width, height)):
        raise InputError(f"visual hull: image_size {size.tolist()} does not match the masks' "
                         f"(width, height) = ({width}, {height})")
    if images is not None and np.shape(images) != (n_views, height, width, 3):
        raise InputError(f"visual hull: images have shape {np.shape(images)}, expected "
                         f"{(n_views, height, width, 3)} (view, height, width, rgb)")
    need = n_views if min_views is None else int(min_views)
    if not 1 <= need <= n_views:
        raise InputError(f"visual hull: min_views must be in 1..{n_views}, got {min_views}")
    if not (voxel_mm > 0 and math.isfinite(voxel_mm)):
        raise InputError(f"visual hull: voxel_mm must be a finite length > 0 (mm), got {voxel_mm}")
    if not (margin_px >= 0 and math.isfinite(margin_px)):
        raise InputError(f"visual hull: margin_px must be >= 0 (px), got {margin_px}")
    empty = [v for v in range(n_views) if not masks[v].any()]
    if empty:
        raise InputError(f"visual hull: the masks of views {empty} are empty; every view must "
                         f"show the vessel in the initialisation frame")
    return masks, K, R, t, size, need


def visual_hull_points(masks, K, R, t, image_size, *, images=None, unknown=None, bounds_mm=None,
                       voxel_mm: float = 0.5, min_views: int | None = None,
                       margin_px: float = math.sqrt(2.0), n_points: int = 20_000,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Sample initial Gaussian centres (and colours) on the visual hull of the masks.

    Parameters
    ----------
    masks : array_like of bool, shape (V, H, W)
        Vessel masks of one frame (frame 0 of ``views.h5``), one per view.
    K : array_like, shape (V, 3, 3)
        Pinhole intrinsics of the views (px, pixel centres at integers).
    R : array_like, shape (V, 3, 3)
        World -> camera rotations.
    t : array_like, shape (V, 3)
        World -> camera translations (mm).
    image_size : array_like, shape (V, 2)
        ``(width, height)`` of each view (px); must match the masks.
    images : array_like of uint8, shape (V, H, W, 3), optional, keyword-only
        RGB views of the same frame; point colours are the mean over the views
        whose mask contains the point's projection. Without images (or where no
        mask contains the projection) the colour is the mean vessel colour of all
        views, or grey 0.5 without images.
    unknown : array_like of bool, shape (V, H, W), optional, keyword-only
        Pixels where an occluder may hide the vessel (``occluded`` of the views).
        They carve nothing (a voxel projecting there counts as inside that view),
        but a kept voxel must project into the vessel masks of a majority of the
        views (``V // 2 + 1``), so the occluder's own volume stays out.
    bounds_mm : array_like, shape (2, 3), optional, keyword-only
        Carving box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (mm). Default
        :func:`view_frustum_bounds` (the views' common field of view around the
        world origin).
    voxel_mm : float, keyword-only
        Voxel edge (mm). 0.5 mm resolves the 1-2 mm radius phantom vessels and
        carves the paper's ~70 x 90 x 60 mm volume in a few seconds.
    min_views : int, optional, keyword-only
        A voxel is kept when it falls inside the (conservatively widened) mask of
        at least ``min_views`` of the views; a view that does not see it (outside
        the image, behind the camera) counts against it. Default: all ``V`` views
        (the strict hull). ``V - 1`` tolerates one view with a bad mask (a missed
        segment there no longer carves the vessel away) at the cost of a looser
        hull.
    margin_px : float, keyword-only
        Tolerance (px) for the discretised silhouette: a mask pixel centre may lie
        up to 0.71 px from the true boundary, and the nearest-pixel lookup adds up
        to another 0.71 px, hence sqrt(2).
    n_points : int, keyword-only
        Number of points returned.
    seed : int, keyword-only
        Seed of the sampling (subset of surface voxels and jitter).

    Returns
    -------
    points : ndarray, shape (n_points, 3), float32
        World positions (mm), surface-voxel centres plus a uniform jitter of at
        most half a voxel per axis.
    colors : ndarray, shape (n_points, 3), float32
        RGB in [0, 1].

    Raises
    ------
    InputError
        Inconsistent shapes, bad parameters, a view with an empty mask or an empty
        hull (the masks do not agree on any voxel of the box).
    """
    if int(n_points) < 1:
        raise InputError(f"visual hull: n_points must be >= 1, got {n_points}")
    masks, K, R, t, _, _ = _check_hull_inputs(masks, K, R, t, image_size, images, min_views,
                                              voxel_mm, margin_px)
    hull = carve_visual_hull(masks, K, R, t, image_size, unknown=unknown, bounds_mm=bounds_mm,
                             voxel_mm=voxel_mm, min_views=min_views, margin_px=margin_px)
    surface = hull.ijk[hull.surface]
    rng = np.random.default_rng(seed)
    n_points = int(n_points)
    if len(surface) >= n_points:
        chosen = surface[np.sort(rng.choice(len(surface), size=n_points, replace=False))]
    else:
        chosen = np.concatenate([surface, surface[rng.choice(len(surface),
                                                             size=n_points - len(surface))]])
    points = hull.origin_mm + (chosen + 0.5) * voxel_mm
    points += rng.uniform(-0.5 * voxel_mm, 0.5 * voxel_mm, size=points.shape)
    images = None if images is None else np.asarray(images)
    colors = _hull_colors(points, masks, images, K, R, t)
    return points.astype(np.float32), colors.astype(np.float32)


def _carve(centres, size_mm, cams, tests, margin_px, *, final):
    """Which voxels (centres (M, 3), edge ``size_mm``) pass every test of ``tests``.

    Each test ``(dist, need)`` holds per view the distance map (px) to a region and
    the number of views whose region the voxel's image must touch; one projection
    per voxel and view serves all the tests.
    """
    K, R, t, width, height = cams
    radius_mm = size_mm * math.sqrt(3.0) / 2.0
    # Coarse levels must never drop a voxel whose children would pass the final test:
    # allow for the perspective stretch of an off-axis sphere image and for a second
    # nearest-pixel rounding.
    stretch, extra_px = (1.0, 0.0) if final else (_COARSE_STRETCH, _COARSE_EXTRA_PX)
    keep = np.zeros(len(centres), dtype=bool)
    for start in range(0, len(centres), _BLOCK):
        block = centres[start:start + _BLOCK]
        hits = np.zeros((len(tests), len(block)), dtype=np.int32)
        for v in range(len(K)):
            uv, depth = _project(K[v], R[v], t[v], block)
            col, row, inside = _pixel_index(uv, depth, width, height)
            focal = max(K[v, 0, 0], K[v, 1, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                reach = stretch * focal * radius_mm / depth + margin_px + extra_px
            for hit, (dist, _) in zip(hits, tests):
                hit += inside & (dist[v][row, col] <= reach)
        keep[start:start + len(block)] = np.all(
            hits >= np.array([need for _, need in tests])[:, None], axis=0)
    return keep


def _on_surface(ijk, shape):
    """Voxels (ijk (M, 3), unique, of a grid ``shape``) with a face neighbour not in the set."""
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    linear = ijk @ strides
    ordered = np.sort(linear)
    surface = np.zeros(len(ijk), dtype=bool)
    for axis in range(3):
        for step in (-1, 1):
            nb = ijk[:, axis] + step
            target = linear + step * strides[axis]
            pos = np.minimum(np.searchsorted(ordered, target), len(ordered) - 1)
            surface |= (nb < 0) | (nb >= shape[axis]) | (ordered[pos] != target)
    return surface


def _hull_colors(points, masks, images, K, R, t):
    n_views, height, width = masks.shape
    if images is None:
        return np.full((len(points), 3), GREY)
    total = np.zeros((len(points), 3))
    count = np.zeros(len(points))
    for v in range(n_views):
        uv, depth = _project(K[v], R[v], t[v], points)
        col, row, inside = _pixel_index(uv, depth, width, height)
        use = inside & masks[v][row, col]
        total[use] += images[v][row[use], col[use]] / 255.0
        count += use
    # Points just outside every silhouette (the conservative margin) take the mean
    # vessel colour rather than the black of the masked-out background.
    fallback = np.mean([images[v][masks[v]].mean(axis=0) / 255.0 for v in range(n_views)], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        colors = np.where(count[:, None] > 0, total / count[:, None], fallback)
    return np.clip(colors, 0.0, 1.0)


def random_volume_points(bounds_mm, n: int, *, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Uniform random centres in a box, grey: the fallback initialisation.

    Parameters
    ----------
    bounds_mm : array_like, shape (2, 3)
        ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (mm), e.g. from
        :func:`view_frustum_bounds`.
    n : int
        Number of points (>= 1).
    seed : int, keyword-only
        Seed of the numpy Generator.

    Returns
    -------
    points : ndarray, shape (n, 3), float32
        Positions (mm), uniform in the box.
    colors : ndarray, shape (n, 3), float32
        Grey 0.5 (the reference implementation's random init is near-black; mid
        grey is the unbiased start for a sigmoid/SH-DC colour).
    """
    bounds = _check_bounds(bounds_mm)
    if int(n) < 1:
        raise InputError(f"random_volume_points: n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    points = rng.uniform(bounds[0], bounds[1], size=(int(n), 3))
    return points.astype(np.float32), np.full((int(n), 3), GREY, dtype=np.float32)


def hull_points_from_views(views_h5, *, frame: int = 0, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """:func:`visual_hull_points` of one frame of a ``views`` artifact.

    Parameters
    ----------
    views_h5 : path-like
        ``views`` artifact (masks, images, K, R_cam_world, t_cam_world, image_size).
    frame : int, keyword-only
        Frame whose masks are carved (the paper's frame 0).
    **kwargs
        Keyword parameters of :func:`visual_hull_points` (``voxel_mm``,
        ``min_views``, ``n_points``, ``bounds_mm``, ``margin_px``, ``seed``);
        ``unknown`` defaults to the views' ``occluded`` region when they have one.

    Returns
    -------
    points : ndarray, shape (n_points, 3), float32
        mm.
    colors : ndarray, shape (n_points, 3), float32
        RGB in [0, 1].
    """
    from vessel4d.io import open_artifact

    with open_artifact(views_h5, "views") as views:
        n_frames = views["masks"].shape[1]
        if not 0 <= int(frame) < n_frames:
            raise InputError(f"{views_h5}: frame {frame} is out of range; the views have "
                             f"{n_frames} frames")
        masks = np.asarray(views["masks"][:, int(frame)], dtype=bool)
        images = np.asarray(views["images"][:, int(frame)])
        occluded = views.get("occluded")
        if occluded is not None and "unknown" not in kwargs:
            kwargs["unknown"] = np.asarray(occluded[:, int(frame)], dtype=bool)
        cams = [np.asarray(views[name][()]) for name in
                ("K", "R_cam_world", "t_cam_world", "image_size")]
    try:
        return visual_hull_points(masks, *cams, images=images, **kwargs)
    except InputError as exc:
        raise InputError(f"{views_h5}: {exc}") from None
