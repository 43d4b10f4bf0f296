"""Pinhole camera rigs for the synthetic phantom (the paper's nine-camera layout).

Conventions (``docs/conventions.md``): world frame = calibration board frame in mm,
z = board normal; cameras follow OpenCV (x right, y down, z forward) with
world -> camera extrinsics ``p_cam = R_cam_world @ p_world + t_cam_world``. Image
sizes are ``(width, height)`` in px and pixel centres sit at integer coordinates, so
pixel ``(u, v)`` covers ``[u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "PAPER_CAMERA_CENTERS_MM",
    "RIG_PRESETS",
    "Rig",
    "look_at",
    "paper_rig",
    "pixel_rays",
    "project",
    "ring_rig",
]

# Camera centres of the authors' measured rig (board frame, mm); every camera looks
# at the board origin. Cameras 1, 3, 8 and 9 sit below the board plane (z < 0).
PAPER_CAMERA_CENTERS_MM: dict[int, tuple[float, float, float]] = {
    1: (-14.7, 196.3, -123.7),
    2: (-125.8, 142.6, 147.8),
    3: (-195.6, 64.0, -148.4),
    4: (208.5, -45.3, 136.4),
    5: (20.5, -215.7, 121.1),
    6: (-171.0, -74.9, 136.0),
    7: (104.4, 154.3, 134.1),
    8: (140.3, -172.9, -139.3),
    9: (202.4, 119.2, -134.6),
}

# Below this |sin(angle)| between the viewing direction and `up`, the image "up" is
# ill-defined and look_at falls back to world y.
_PARALLEL_TOL = 1e-9


@dataclass(frozen=True)
class Rig:
    """A calibrated multi-camera rig.

    The arrays are copied on construction and made read-only, so a rig can be shared
    between stages without defensive copies.

    Attributes
    ----------
    names : tuple of str, length C
        Camera names (``"cam1"``, ...); camera ``c`` of every function is the
        0-based index into this tuple.
    K : ndarray, shape (C, 3, 3), float64
        Intrinsic matrices in px.
    R_cam_world : ndarray, shape (C, 3, 3), float64
        World -> camera rotations.
    t_cam_world : ndarray, shape (C, 3), float64
        World -> camera translations in mm.
    image_size : ndarray, shape (C, 2), int64
        ``(width, height)`` in px.
    """

    names: tuple[str, ...]
    K: np.ndarray
    R_cam_world: np.ndarray
    t_cam_world: np.ndarray
    image_size: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        n = len(names)
        arrays = {
            "K": (np.array(self.K, dtype=np.float64), (n, 3, 3)),
            "R_cam_world": (np.array(self.R_cam_world, dtype=np.float64), (n, 3, 3)),
            "t_cam_world": (np.array(self.t_cam_world, dtype=np.float64), (n, 3)),
            "image_size": (np.array(self.image_size, dtype=np.int64), (n, 2)),
        }
        object.__setattr__(self, "names", names)
        for field, (value, shape) in arrays.items():
            if value.shape != shape:
                raise ValueError(f"Rig.{field} must have shape {shape}, got {value.shape}")
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        if np.any(self.image_size <= 0):
            raise ValueError(f"Rig.image_size must be positive, got {self.image_size.tolist()}")

    def __len__(self) -> int:
        return len(self.names)

    def centers(self) -> np.ndarray:
        """Camera centres in the world frame.

        Returns
        -------
        centers : ndarray, shape (C, 3)
            ``-R^T t`` per camera, in mm.
        """
        return -np.einsum("cji,cj->ci", self.R_cam_world, self.t_cam_world)


def look_at(
    center_mm: np.ndarray,
    target_mm: np.ndarray = (0.0, 0.0, 0.0),
    *,
    up: np.ndarray = (0.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Extrinsics of a camera at ``center_mm`` looking at ``target_mm``.

    The camera z axis points at the target, and the image "up" direction (-y_cam) is
    the projection of ``up`` onto the image plane; when the view is parallel to
    ``up`` the world y axis is used instead.

    Parameters
    ----------
    center_mm : array_like, shape (3,)
        Camera centre in world mm.
    target_mm : array_like, shape (3,)
        Point the optical axis passes through, world mm.
    up : array_like, shape (3,)
        World direction that should appear upwards in the image (any length).

    Returns
    -------
    R_cam_world : ndarray, shape (3, 3)
        Proper rotation (det +1); its rows are the camera x, y, z axes in world.
    t_cam_world : ndarray, shape (3,)
        ``-R_cam_world @ center_mm`` in mm.

    Raises
    ------
    ValueError
        If the centre coincides with the target or ``up`` is zero.
    """
    c = np.asarray(center_mm, dtype=np.float64).reshape(3)
    z = np.asarray(target_mm, dtype=np.float64).reshape(3) - c
    norm = np.linalg.norm(z)
    if norm == 0.0:
        raise ValueError("look_at: center_mm and target_mm coincide")
    z /= norm
    up_vec = np.asarray(up, dtype=np.float64).reshape(3)
    if np.linalg.norm(up_vec) == 0.0:
        raise ValueError("look_at: up must be non-zero")
    up_vec = up_vec / np.linalg.norm(up_vec)
    if np.linalg.norm(np.cross(up_vec, z)) < _PARALLEL_TOL:
        up_vec = np.array([0.0, 1.0, 0.0])
        if np.linalg.norm(np.cross(up_vec, z)) < _PARALLEL_TOL:
            up_vec = np.array([1.0, 0.0, 0.0])
    # y_cam points down in the image, i.e. against the in-plane part of `up`.
    y = -(up_vec - np.dot(up_vec, z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)  # right-handed: x = y x z makes x x y = z, det +1
    R = np.stack([x, y, z])
    return R, -R @ c


def _scaled_intrinsics(focal_px: float, view_px: int, scale: float) -> tuple[np.ndarray, int]:
    """Intrinsics of a square ``view_px`` view resampled by ``scale``.

    Full resolution has the principal point at the image centre ``(view_px - 1)/2``.
    Resampling maps pixel edges, not centres, by ``scale``: ``u_s + 0.5 =
    scale * (u + 0.5)``, hence ``f_s = scale f`` and ``c_s = scale (c + 0.5) - 0.5``.
    """
    if scale <= 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    c_full = (view_px - 1) / 2.0
    f = scale * focal_px
    c = scale * (c_full + 0.5) - 0.5
    K = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])
    return K, int(round(view_px * scale))


def _rig_from_centers(
    centers_mm: np.ndarray, *, scale: float, focal_px: float, view_px: int
) -> Rig:
    """All cameras at ``centers_mm`` (C, 3) looking at the origin, same intrinsics."""
    K, size = _scaled_intrinsics(focal_px, view_px, scale)
    poses = [look_at(c) for c in centers_mm]
    n = len(poses)
    return Rig(
        names=tuple(f"cam{i + 1}" for i in range(n)),
        K=np.broadcast_to(K, (n, 3, 3)),
        R_cam_world=np.stack([R for R, _ in poses]),
        t_cam_world=np.stack([t for _, t in poses]),
        image_size=np.full((n, 2), size),
    )


def paper_rig(*, scale: float = 1.0, focal_px: float = 3200.0, view_px: int = 1360) -> Rig:
    """The authors' nine-camera rig (:data:`PAPER_CAMERA_CENTERS_MM`).

    Full resolution: each camera is one ``view_px`` x ``view_px`` tile of the 3 x 3
    composite (4080 px OBS canvas), focal length ``focal_px``, principal point at the
    image centre.

    Parameters
    ----------
    scale : float
        Resampling factor of the images (0.2 -> 272 px, f = 640 px). Projections with
        the scaled intrinsics equal full-resolution projections mapped by
        ``u_s + 0.5 = scale (u + 0.5)``; image size is ``round(view_px * scale)``.
    focal_px : float
        Full-resolution focal length in px.
    view_px : int
        Full-resolution width = height of one view in px.

    Returns
    -------
    rig : Rig
        Cameras ``cam1`` ... ``cam9``, in the paper's numbering.
    """
    centers = np.array([PAPER_CAMERA_CENTERS_MM[i] for i in sorted(PAPER_CAMERA_CENTERS_MM)])
    return _rig_from_centers(centers, scale=scale, focal_px=focal_px, view_px=view_px)


def ring_rig(
    *,
    n_lower: int = 5,
    n_upper: int = 4,
    distance_mm: float = 247.0,
    elevation_deg: float = 35.0,
    scale: float = 1.0,
    focal_px: float = 3200.0,
    view_px: int = 1360,
) -> Rig:
    """A generic two-ring rig looking at the origin.

    ``n_lower`` cameras sit evenly in azimuth on a ring ``elevation_deg`` below the
    board plane and ``n_upper`` on a ring the same angle above it; the upper ring is
    rotated by half its azimuth step so that the two rings interleave.

    Parameters
    ----------
    n_lower, n_upper : int
        Cameras per ring (either may be 0, not both).
    distance_mm : float
        Distance of every camera centre from the origin, mm.
    elevation_deg : float
        Angle of both rings from the board plane, degrees.
    scale, focal_px, view_px
        As in :func:`paper_rig`.

    Returns
    -------
    rig : Rig
        ``n_lower + n_upper`` cameras, lower ring first, each ring in increasing
        azimuth from the +x axis.
    """
    if n_lower < 0 or n_upper < 0 or n_lower + n_upper == 0:
        raise ValueError(
            f"need n_lower, n_upper >= 0 and at least one camera, got {n_lower}, {n_upper}"
        )
    el = np.deg2rad(elevation_deg)
    centers = []
    for n, sign, offset in ((n_lower, -1.0, 0.0), (n_upper, 1.0, 0.5)):
        az = 2.0 * np.pi * (np.arange(n) + offset) / max(n, 1)
        centers.append(
            distance_mm
            * np.stack(
                [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(n, sign * np.sin(el))],
                axis=1,
            )
        )
    return _rig_from_centers(
        np.concatenate(centers), scale=scale, focal_px=focal_px, view_px=view_px
    )


RIG_PRESETS = {"paper": paper_rig, "ring": ring_rig}


def project(rig: Rig, camera: int, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into one camera (no distortion).

    Parameters
    ----------
    rig : Rig
    camera : int
        0-based camera index.
    points_mm : array_like, shape (M, 3)
        World points in mm.

    Returns
    -------
    uv : ndarray, shape (M, 2)
        Pixel coordinates (pixel centres at integers). Points behind the camera
        (``depth <= 0``) are projected through the centre all the same; mask them
        with ``depth``.
    depth : ndarray, shape (M,)
        Camera-frame z in mm.
    """
    p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    pc = p @ rig.R_cam_world[camera].T + rig.t_cam_world[camera]
    depth = pc[:, 2]
    h = pc @ rig.K[camera].T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[:, :2] / depth[:, None]
    return uv, depth


def pixel_rays(rig: Rig, camera: int, *, supersample: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """World rays through a regular ``s x s`` grid of sample points in every pixel.

    Sample ``(i, j)`` of pixel ``(u, v)`` sits at ``(u - 0.5 + (j + 0.5)/s,
    v - 0.5 + (i + 0.5)/s)``; with ``s = 1`` that is the pixel centre.

    Parameters
    ----------
    rig : Rig
    camera : int
        0-based camera index.
    supersample : int
        Samples per pixel side ``s`` (>= 1).

    Returns
    -------
    origins : ndarray, shape (H*W*s*s, 3)
        The camera centre (world mm), repeated.
    directions : ndarray, shape (H*W*s*s, 3)
        Unit directions in the world frame. Rows are ordered so that
        ``x.reshape(H, W, s, s, ...)`` indexes ``[v, u, i, j]`` (row-major pixels,
        then sub-rows, then sub-columns); averaging over axes (2, 3) anti-aliases.
    """
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    w, h = (int(x) for x in rig.image_size[camera])
    offsets = (np.arange(s) + 0.5) / s - 0.5
    u = (np.arange(w, dtype=np.float64)[None, :, None, None] + offsets[None, None, None, :])
    v = (np.arange(h, dtype=np.float64)[:, None, None, None] + offsets[None, None, :, None])
    u = np.broadcast_to(u, (h, w, s, s)).ravel()
    v = np.broadcast_to(v, (h, w, s, s)).ravel()
    # world direction = R^T K^-1 [u, v, 1]; one 3 x 3 matrix applied column-wise keeps
    # the temporaries to three (N,) arrays.
    M = rig.R_cam_world[camera].T @ np.linalg.inv(rig.K[camera])
    d = np.empty((u.size, 3))
    for k in range(3):
        d[:, k] = M[k, 0] * u + M[k, 1] * v + M[k, 2]
    d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
    origins = np.repeat(rig.centers()[camera][None, :], u.size, axis=0)
    return origins, d
