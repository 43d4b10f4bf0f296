"""Intrinsics, distortion and world -> camera extrinsics from ordered board corners.

World frame = the board at the reference pose (each camera's first view), mm
straight from the square size. Intrinsics are estimated with
``cv2.calibrateCamera`` (Zhang's method plus Levenberg-Marquardt):

* ``shared``: one model for all cameras, from all their views together (the common
  case of identical cameras that each see the board once);
* ``per-camera``: one model per camera from its own views (needs >= 2 views each);
* ``auto``: per-camera when every camera has at least ``min_views_per_camera``
  views, else shared.

Extra views of a camera are treated as independent board placements for that
camera (no synchronisation between cameras is assumed); only the first view is the
common reference placement.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from vessel4d.errors import InputError

__all__ = [
    "DISTORTION_MODELS",
    "Calibration",
    "calibrate_cameras",
    "refine_calibration",
    "rms_per_camera",
    "rms_per_view",
]

_Z = cv2.CALIB_ZERO_TANGENT_DIST
#: Distortion model -> (OpenCV flags, number of stored coefficients, indices of
#: the coefficients that are estimated).
DISTORTION_MODELS: dict[str, tuple[int, int, tuple[int, ...]]] = {
    "none": (_Z | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3, 5, ()),
    "radial1": (_Z | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3, 5, (0,)),
    "radial2": (_Z | cv2.CALIB_FIX_K3, 5, (0, 1)),
    "plain5": (0, 5, (0, 1, 2, 3, 4)),
    "rational8": (cv2.CALIB_RATIONAL_MODEL, 8, tuple(range(8))),
}
_INTRINSICS_MODES = ("auto", "shared", "per-camera")
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@dataclass(frozen=True)
class Calibration:
    """Calibrated cameras and every board view's pose.

    Attributes
    ----------
    K : ndarray, shape (C, 3, 3)
        Intrinsic matrices, px.
    dist : ndarray, shape (C, D)
        OpenCV distortion coefficients.
    rvecs, tvecs : list of ndarray, shape (V_c, 3)
        Per camera, board -> camera Rodrigues vectors and translations (mm) of
        every view; view 0 is the reference pose = world -> camera.
    group : ndarray, shape (C,), int
        Intrinsic group of each camera (equal: one shared model).
    mode : str
        ``"shared"`` or ``"per-camera"``.
    distortion : str
        Distortion model name.
    fix_aspect_ratio : bool
        Whether fx = fy was imposed.
    """

    K: np.ndarray
    dist: np.ndarray
    rvecs: list
    tvecs: list
    group: np.ndarray
    mode: str
    distortion: str
    fix_aspect_ratio: bool

    @property
    def R_cam_world(self) -> np.ndarray:
        """World -> camera rotations of the reference view, shape (C, 3, 3)."""
        return np.stack([cv2.Rodrigues(r[0])[0] for r in self.rvecs])

    @property
    def t_cam_world(self) -> np.ndarray:
        """World -> camera translations of the reference view, mm, shape (C, 3)."""
        return np.stack([t[0] for t in self.tvecs])

    def centers(self) -> np.ndarray:
        """Camera centres ``-R^T t`` in world mm, shape (C, 3)."""
        return -np.einsum("cji,cj->ci", self.R_cam_world, self.t_cam_world)

    def project(self, camera: int, view: int, object_points: np.ndarray) -> np.ndarray:
        """Project board points of one view into its camera, px, shape (N, 2)."""
        uv, _ = cv2.projectPoints(np.asarray(object_points, dtype=np.float64),
                                  self.rvecs[camera][view], self.tvecs[camera][view],
                                  self.K[camera], self.dist[camera])
        return uv.reshape(-1, 2)


def _check(image_points, image_sizes, object_points):
    obj = np.asarray(object_points, dtype=np.float64)
    if obj.ndim != 2 or obj.shape[1] != 3:
        raise ValueError(f"object_points must be (N, 3), got {obj.shape}")
    views = [[np.asarray(v, dtype=np.float64).reshape(-1, 2) for v in cam] for cam in image_points]
    for c, cam in enumerate(views):
        if not cam:
            raise ValueError(f"camera {c} has no views")
        for v in cam:
            if len(v) != len(obj):
                raise ValueError(f"camera {c}: a view has {len(v)} corners, expected {len(obj)}")
    sizes = np.asarray(image_sizes, dtype=np.int64).reshape(len(views), 2)
    return obj, views, sizes


def _calibrate_group(obj, views, size, flags, n_coef):
    K0 = np.eye(3)  # only its fx/fy ratio (1) is used, with CALIB_FIX_ASPECT_RATIO
    # calibrateCamera's multi-threaded sums differ in the last bits from run to run
    # (1e-7 px in K); one thread makes the artifact byte-identical for equal inputs.
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        _, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [obj.astype(np.float32)] * len(views), [v.astype(np.float32) for v in views],
            (int(size[0]), int(size[1])), K0, np.zeros(n_coef), flags=flags,
            criteria=_CRITERIA)
    finally:
        cv2.setNumThreads(threads)
    dist = np.asarray(dist, dtype=np.float64).ravel()
    dist = np.concatenate([dist, np.zeros(max(0, n_coef - dist.size))])[:n_coef]
    return K, dist, [np.asarray(r).ravel() for r in rvecs], [np.asarray(t).ravel() for t in tvecs]


def calibrate_cameras(
    image_points: Sequence[Sequence[np.ndarray]],
    object_points: np.ndarray,
    image_sizes: np.ndarray,
    *,
    intrinsics: str = "auto",
    distortion: str = "plain5",
    fix_aspect_ratio: bool = True,
    min_views_per_camera: int = 3,
) -> Calibration:
    """Calibrate all cameras from board corners in board order.

    Parameters
    ----------
    image_points : sequence (C) of sequence (V_c) of ndarray, shape (N, 2)
        Per camera, per view, the detected corners in board order, px; view 0 of
        every camera is the reference pose (defines the world frame).
    object_points : ndarray, shape (N, 3)
        Board corners in the board frame, mm.
    image_sizes : array_like, shape (C, 2)
        ``(width, height)`` per camera, px.
    intrinsics : {"auto", "shared", "per-camera"}
        Intrinsic model sharing (module docstring).
    distortion : str
        Key of :data:`DISTORTION_MODELS`; ``plain5`` = k1 k2 p1 p2 k3.
    fix_aspect_ratio : bool
        Impose square pixels (fx = fy). With one narrow-angle view per camera the
        free aspect ratio is poorly determined and trades against the camera
        distance (1 mm centre errors on the paper rig vs 0.05 mm with it fixed).
    min_views_per_camera : int
        ``auto`` picks per-camera intrinsics when every camera has at least this
        many views.

    Returns
    -------
    Calibration
    """
    if intrinsics not in _INTRINSICS_MODES:
        raise InputError(f"intrinsics must be one of {_INTRINSICS_MODES}, got {intrinsics!r}")
    if distortion not in DISTORTION_MODELS:
        raise InputError(
            f"distortion must be one of {sorted(DISTORTION_MODELS)}, got {distortion!r}")
    obj, views, sizes = _check(image_points, image_sizes, object_points)
    n_views = [len(v) for v in views]
    mode = intrinsics
    if mode == "auto":
        mode = "per-camera" if min(n_views) >= min_views_per_camera else "shared"
    flags, n_coef, _ = DISTORTION_MODELS[distortion]
    if fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    C = len(views)
    if mode == "shared":
        if len({tuple(s) for s in sizes}) != 1:
            raise InputError(f"intrinsics='shared' needs equal image sizes, got {sizes.tolist()}"
                             "; use intrinsics='per-camera'")
        flat = [v for cam in views for v in cam]
        K, dist, rv, tv = _calibrate_group(obj, flat, sizes[0], flags, n_coef)
        splits = np.cumsum([0] + n_views)
        rvecs = [np.stack(rv[splits[c]:splits[c + 1]]) for c in range(C)]
        tvecs = [np.stack(tv[splits[c]:splits[c + 1]]) for c in range(C)]
        return Calibration(np.repeat(K[None], C, axis=0), np.repeat(dist[None], C, axis=0),
                           rvecs, tvecs, np.zeros(C, dtype=np.int64), mode, distortion,
                           fix_aspect_ratio)
    if min(n_views) < 2:
        bad = [c for c, n in enumerate(n_views) if n < 2]
        raise InputError(f"intrinsics='per-camera' needs >= 2 board views per camera; "
                         f"cameras {bad} have one")
    Ks, dists, rvecs, tvecs = [], [], [], []
    for c in range(C):
        K, dist, rv, tv = _calibrate_group(obj, views[c], sizes[c], flags, n_coef)
        Ks.append(K)
        dists.append(dist)
        rvecs.append(np.stack(rv))
        tvecs.append(np.stack(tv))
    return Calibration(np.stack(Ks), np.stack(dists), rvecs, tvecs,
                       np.arange(C, dtype=np.int64), mode, distortion, fix_aspect_ratio)


def rms_per_view(calibration: Calibration, image_points, object_points) -> list[np.ndarray]:
    """RMS reprojection error of every view of every camera.

    Parameters
    ----------
    calibration : Calibration
    image_points : sequence (C) of sequence (V_c) of ndarray, shape (N, 2)
    object_points : ndarray, shape (N, 3)

    Returns
    -------
    list (C) of ndarray, shape (V_c,)
        ``sqrt(mean over the view's corners of |uv_detected - uv_projected|^2)``, px.
    """
    obj, views, _ = _check(image_points, np.zeros((len(image_points), 2)), object_points)
    return [np.array([float(np.sqrt(np.mean(np.sum((calibration.project(c, v, obj) - uv) ** 2,
                                                    axis=1))))
                      for v, uv in enumerate(cam)]) for c, cam in enumerate(views)]


def rms_per_camera(calibration: Calibration, image_points, object_points) -> np.ndarray:
    """True RMS reprojection error per camera over all its views.

    Parameters
    ----------
    calibration : Calibration
    image_points : sequence (C) of sequence (V_c) of ndarray, shape (N, 2)
    object_points : ndarray, shape (N, 3)

    Returns
    -------
    ndarray, shape (C,)
        ``sqrt(mean over corners of |uv_detected - uv_projected|^2)``, px (every view
        has the same number of corners, so this is the RMS of the per-view values).
    """
    return np.array([float(np.sqrt(np.mean(r ** 2)))
                     for r in rms_per_view(calibration, image_points, object_points)])


def _layout(cal: Calibration):
    """Parameter blocks: per intrinsic group [f or fx, fy][cx, cy][free dist]."""
    _, _, free = DISTORTION_MODELS[cal.distortion]
    n_f = 1 if cal.fix_aspect_ratio else 2
    groups = sorted(set(cal.group.tolist()))
    n_intr = n_f + 2 + len(free)
    return groups, n_f, free, n_intr


def refine_calibration(
    calibration: Calibration,
    image_points: Sequence[Sequence[np.ndarray]],
    object_points: np.ndarray,
    *,
    max_nfev: int = 200,
) -> Calibration:
    """Joint least-squares refinement of all cameras and board views.

    Minimises every reprojection residual of every camera and view at once over
    the intrinsics of each group (focal length(s), principal point, the distortion
    coefficients the model estimates), every camera's reference pose and the extra
    board poses, with ``scipy.optimize.least_squares`` (trust-region reflective,
    finite-difference Jacobian with its sparsity given: a view's residuals depend on
    its group's intrinsics and its own 6 pose parameters only).

    Parameters
    ----------
    calibration : Calibration
        Starting point (e.g. :func:`calibrate_cameras`).
    image_points : sequence (C) of sequence (V_c) of ndarray, shape (N, 2)
        Corners in board order, px.
    object_points : ndarray, shape (N, 3)
        Board corners, mm.
    max_nfev : int
        Most function evaluations of the solver.

    Returns
    -------
    Calibration
        Same structure, refined.
    """
    cal = calibration
    obj, views, _ = _check(image_points, np.zeros((len(image_points), 2)), object_points)
    groups, n_f, free, n_intr = _layout(cal)
    gindex = {g: k for k, g in enumerate(groups)}
    first_cam = {g: int(np.flatnonzero(cal.group == g)[0]) for g in groups}
    aspect = {g: cal.K[first_cam[g]][1, 1] / cal.K[first_cam[g]][0, 0] for g in groups}
    n_coef = cal.dist.shape[1]
    view_list = [(c, v) for c in range(len(views)) for v in range(len(views[c]))]
    n_pose0 = len(groups) * n_intr

    x0 = []
    for g in groups:
        K, d = cal.K[first_cam[g]], cal.dist[first_cam[g]]
        x0 += [K[0, 0]] if n_f == 1 else [K[0, 0], K[1, 1]]
        x0 += [K[0, 2], K[1, 2]] + [d[i] for i in free]
    for c, v in view_list:
        x0 += list(cal.rvecs[c][v]) + list(cal.tvecs[c][v])
    x0 = np.asarray(x0, dtype=np.float64)

    def unpack_intr(x, g):
        p = x[gindex[g] * n_intr:(gindex[g] + 1) * n_intr]
        fx = p[0]
        fy = p[0] * aspect[g] if n_f == 1 else p[1]
        K = np.array([[fx, 0.0, p[n_f]], [0.0, fy, p[n_f + 1]], [0.0, 0.0, 1.0]])
        dist = cal.dist[first_cam[g]].copy()
        dist[list(free)] = p[n_f + 2:]
        return K, dist

    def residuals(x):
        intr = {g: unpack_intr(x, g) for g in groups}
        out = []
        for k, (c, v) in enumerate(view_list):
            pose = x[n_pose0 + 6 * k:n_pose0 + 6 * k + 6]
            K, dist = intr[int(cal.group[c])]
            uv, _ = cv2.projectPoints(obj, pose[:3], pose[3:], K, dist)
            out.append((uv.reshape(-1, 2) - views[c][v]).ravel())
        return np.concatenate(out)

    n_res = 2 * len(obj) * len(view_list)
    sparsity = lil_matrix((n_res, x0.size), dtype=np.int8)
    for k, (c, _) in enumerate(view_list):
        rows = slice(2 * len(obj) * k, 2 * len(obj) * (k + 1))
        g = gindex[int(cal.group[c])]
        sparsity[rows, g * n_intr:(g + 1) * n_intr] = 1
        sparsity[rows, n_pose0 + 6 * k:n_pose0 + 6 * k + 6] = 1
    result = least_squares(residuals, x0, jac_sparsity=sparsity, method="trf", x_scale="jac",
                           max_nfev=max_nfev, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    x = result.x
    C = len(views)
    K = np.empty((C, 3, 3))
    dist = np.empty((C, n_coef))
    for c in range(C):
        K[c], dist[c] = unpack_intr(x, int(cal.group[c]))
    rvecs, tvecs, k = [], [], 0
    for c in range(C):
        poses = x[n_pose0 + 6 * k:n_pose0 + 6 * (k + len(views[c]))].reshape(-1, 6)
        rvecs.append(poses[:, :3].copy())
        tvecs.append(poses[:, 3:].copy())
        k += len(views[c])
    return Calibration(K, dist, rvecs, tvecs, cal.group.copy(), cal.mode, cal.distortion,
                       cal.fix_aspect_ratio)
