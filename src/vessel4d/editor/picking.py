"""Turning a click ray or a screen rectangle into graph vertices and edges (mm).

viser reports a click as a ray in world coordinates and a box selection as a
normalised screen rectangle; its camera follows the OpenCV convention (x right,
y down, z forward) with ``wxyz`` the camera-to-world rotation, ``position`` the
camera centre, ``fov`` the VERTICAL field of view (rad) and ``aspect`` width/height
of the canvas (viser's ``CameraHandle``). Arrays only: no viser import here.
"""

from __future__ import annotations

import numpy as np


def quaternion_matrix(wxyz) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _unit(direction) -> np.ndarray:
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    return d / np.linalg.norm(d)


def ray_point_distance(points, origin, direction) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to a ray, and its depth along the ray.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
    origin, direction : array_like, shape (3,)
        Ray start and direction (need not be unit length).

    Returns
    -------
    distance : ndarray, shape (N,)
        To the nearest point of the ray (the origin for points behind it), mm.
    depth : ndarray, shape (N,)
        Position of the foot point along the unit direction (negative: behind).
    """
    d = _unit(direction)
    rel = np.asarray(points, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    depth = rel @ d
    foot = np.clip(depth, 0.0, None)[:, None] * d
    return np.linalg.norm(rel - foot, axis=1), depth


def pick_vertex(points, origin, direction, *, radius_mm: float) -> int | None:
    """The vertex a click names: of those within ``radius_mm`` of the ray and in
    front of the camera, the one nearest the camera (the one the user sees).

    Returns
    -------
    int or None
        Index into ``points``; None when no vertex is within ``radius_mm``.
    """
    distance, depth = ray_point_distance(points, origin, direction)
    near = np.flatnonzero((distance <= radius_mm) & (depth > 0))
    if near.size == 0:
        return None
    return int(near[np.argmin(depth[near])])


def ray_segment_distance(starts, ends, origin, direction) -> np.ndarray:
    """Shortest distance between a ray and each segment (mm), shape (N,)."""
    a = np.asarray(starts, dtype=np.float64)
    ab = np.asarray(ends, dtype=np.float64) - a
    o = np.asarray(origin, dtype=np.float64)
    d = _unit(direction)
    w = a - o
    ab_ab = np.einsum("ij,ij->i", ab, ab)
    ab_d, w_d, w_ab = ab @ d, w @ d, np.einsum("ij,ij->i", w, ab)

    def gap(s, t):
        return np.linalg.norm(w + s[:, None] * ab - t[:, None] * d, axis=1)

    # |w + s ab - t d|^2 is convex on s in [0, 1], t >= 0: its minimum is the interior
    # stationary point when that is feasible, else the 1-D minimum on one of the
    # three boundary lines s = 0, s = 1, t = 0.
    safe_ab = np.where(ab_ab > 0, ab_ab, 1.0)
    on_t0 = np.clip(-w_ab / safe_ab, 0.0, 1.0)
    zero, one = np.zeros_like(w_d), np.ones_like(w_d)
    best = np.minimum.reduce([gap(zero, np.clip(w_d, 0, None)),
                              gap(one, np.clip(w_d + ab_d, 0, None)), gap(on_t0, zero)])
    denom = ab_ab - ab_d ** 2
    ok = denom > 1e-12 * np.maximum(ab_ab, 1e-300)
    s = np.where(ok, (ab_d * w_d - w_ab) / np.where(ok, denom, 1.0), -1.0)
    t = w_d + s * ab_d
    interior = ok & (s >= 0) & (s <= 1) & (t >= 0)
    return np.where(interior, np.minimum(best, gap(np.clip(s, 0, 1), np.clip(t, 0, None))),
                    best)


def pick_edge(points, edges, origin, direction, *, radius_mm: float) -> int | None:
    """The edge nearest the ray if within ``radius_mm`` (index into ``edges``), else None."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    points = np.asarray(points, dtype=np.float64)
    if len(edges) == 0:
        return None
    distance = ray_segment_distance(points[edges[:, 0]], points[edges[:, 1]], origin, direction)
    best = int(np.argmin(distance))
    return best if distance[best] <= radius_mm else None


def project(points, *, position, wxyz, fov_rad: float, aspect: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Normalised screen coordinates of points seen by a viser camera.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        World positions (mm).
    position, wxyz : array_like
        Camera centre (3,) and camera-to-world rotation quaternion (4,).
    fov_rad : float
        Vertical field of view.
    aspect : float
        Canvas width / height.

    Returns
    -------
    uv : ndarray, shape (N, 2)
        ``(0, 0)`` upper-left to ``(1, 1)`` lower-right, as viser's rectangle.
    depth : ndarray, shape (N,)
        Camera z (mm); points with depth <= 0 are behind the camera.
    """
    rotation = quaternion_matrix(wxyz)
    cam = (np.asarray(points, dtype=np.float64) - np.asarray(position, float)) @ rotation
    depth = cam[:, 2]
    half_height = np.tan(fov_rad / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = 0.5 + cam[:, 0] / (2 * depth * half_height * aspect)
        v = 0.5 + cam[:, 1] / (2 * depth * half_height)
    return np.stack([u, v], axis=1), depth


def in_rectangle(uv, depth, screen_min, screen_max) -> np.ndarray:
    """(N,) bool: projected points inside the rectangle and in front of the camera."""
    lo, hi = np.asarray(screen_min, float), np.asarray(screen_max, float)
    uv = np.asarray(uv, dtype=np.float64)
    return (depth > 0) & np.all((uv >= lo) & (uv <= hi), axis=1)


def pick_sphere(centers, radii, origin, direction) -> int | None:
    """The sphere a ray enters first (index), or None when it misses all of them."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    if len(centers) == 0:
        return None
    distance, depth = ray_point_distance(centers, origin, direction)
    radii = np.asarray(radii, dtype=np.float64)
    hit = distance <= radii
    if not hit.any():
        return None
    entry = depth - np.sqrt(np.clip(radii ** 2 - distance ** 2, 0, None))
    entry[~hit] = np.inf
    return int(np.argmin(entry))
