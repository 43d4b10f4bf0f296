"""Export prepared views in the D-NeRF/Blender layout read by the reference 4DGaussians.

What the reference reader (``hustvl/4DGaussians``, ``scene/dataset_readers.py``,
``readNerfSyntheticInfo`` / ``readCamerasFromTransforms``) takes from a folder:

- ``transforms_train.json`` and ``transforms_test.json`` (no val file; we also write
  ``transforms_val.json`` = test, for the original D-NeRF loader), each with one
  ``camera_angle_x`` for every frame of the file and ``frames[]`` of
  ``file_path`` (relative, without extension; ``.png`` is appended), ``time`` and
  ``transform_matrix`` (camera -> world, Blender/OpenGL axes: x right, y up,
  z backwards, i.e. ``c2w_gl = c2w_cv @ diag(1, -1, -1, 1)``);
- times are divided by the largest time of train + test, so we write
  ``frame / (T - 1)`` in [0, 1];
- images are RGBA, composited on black or white, and resized to 800 x 800 (PIL,
  edge-aligned, so ``camera_angle_x`` is unchanged); ``fovy`` is derived from
  ``fovx`` assuming square pixels and a square image;
- the projection is symmetric and its rasterizer maps NDC to pixels with
  ``((ndc + 1) S - 1) / 2``: the principal point is at ``((W - 1) / 2, (H - 1) / 2)``
  (pixel centres at integers, as ours), the focal ``W / (2 tan(camera_angle_x / 2))``;
- a ``fused.ply`` in the folder (``x y z nx ny nz red green blue``, colours
  0..255) replaces the random initial point cloud.
- Its reader inherits an early 3DGS bug (graphdeco-inria/gaussian-splatting PR
  #111; hustvl/4DGaussians issue #191): the world -> camera translation it builds
  has the sign of its x component flipped. That is harmless only for cameras whose
  optical axis passes through the world origin (``t_cam_world = (0, 0, d)``).

Our views have their own ``K`` (principal point wherever the crop put it, per-view
focal lengths), so each view is resampled once with the homography
``H = K_out Q K^-1`` to a virtual camera with the same centre: ``K_out`` has one
common focal length and the principal point at the image centre, and ``Q`` (in the
default ``recenter="rotate"``) is the smallest rotation that puts the world origin
on the optical axis, so every reader, the buggy one included, recovers the same
camera. ``recenter="translate"`` keeps the rotation (``Q = I``, a pure sub-pixel
shift when the focal lengths agree) and is exact only for readers without that bug.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from vessel4d.errors import InputError
from vessel4d.io import open_artifact, sha256_path
from vessel4d.io.importers import EXPORT_RECORD

log = logging.getLogger("vessel4d")

__all__ = ["EXPORT_RECORD", "blender_c2w", "export_dnerf", "recentering"]

#: OpenCV (x right, y down, z forward) <-> OpenGL/Blender (x right, y up, z back).
CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])
_RECENTER = ("rotate", "translate")


def recentering(K, R, t, width, height, *, focal_px: float, mode: str = "rotate"):
    """Virtual camera of a view with a centred principal point, and its homography.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsics of the view (px, pixel centres at integers).
    R : array_like, shape (3, 3)
        World -> camera rotation.
    t : array_like, shape (3,)
        World -> camera translation (mm).
    width, height : int
        View size (px); the output has the same size.
    focal_px : float, keyword-only
        Focal length of the output (both axes, px).
    mode : {"rotate", "translate"}, keyword-only
        ``"rotate"``: also rotate the camera about its centre so that the world
        origin projects to the image centre; ``"translate"``: keep ``R``.

    Returns
    -------
    K_out : ndarray, shape (3, 3)
        ``[[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]``.
    R_out : ndarray, shape (3, 3)
        ``Q R``.
    t_out : ndarray, shape (3,)
        ``Q t`` (mm); ``(0, 0, |t|)`` in ``"rotate"`` mode.
    H : ndarray, shape (3, 3)
        ``K_out Q K^-1``: maps a pixel of the view to the output pixel of the same ray.
    """
    if mode not in _RECENTER:
        raise InputError(f"export_dnerf: recenter must be one of {_RECENTER}, got {mode!r}")
    K = np.asarray(K, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    K_out = np.array([[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0],
                      [0.0, 0.0, 1.0]])
    Q = np.eye(3)
    if mode == "rotate":
        axis = t / np.linalg.norm(t)  # direction of the world origin in the camera
        Q = _rotation_onto_z(axis)
    return K_out, Q @ R, Q @ t, K_out @ Q @ np.linalg.inv(K)


def _rotation_onto_z(a):
    """Smallest rotation taking the unit vector ``a`` onto +z (Rodrigues)."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(a, z)
    s, c = np.linalg.norm(v), float(a @ z)
    if s < 1e-15:
        if c > 0:
            return np.eye(3)
        return np.diag([1.0, -1.0, -1.0])
    rotvec = v / s * math.atan2(s, c)
    return cv2.Rodrigues(rotvec)[0]


def blender_c2w(R, t, *, scale_mm_per_unit: float) -> np.ndarray:
    """Blender/OpenGL camera -> world matrix of an OpenCV world -> camera pose.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        World -> camera rotation (OpenCV axes).
    t : array_like, shape (3,)
        World -> camera translation (mm).
    scale_mm_per_unit : float, keyword-only
        Millimetres per exported unit.

    Returns
    -------
    c2w : ndarray, shape (4, 4)
        ``[[R^T, -R^T t / s], [0, 1]] @ diag(1, -1, -1, 1)`` (translation in units).
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    c2w = np.eye(4)
    c2w[:3, :3] = R.T
    c2w[:3, 3] = -R.T @ t / scale_mm_per_unit
    return c2w @ CV_TO_GL


def _split(names, test_views):
    if callable(test_views):
        test = [bool(test_views(name, i)) for i, name in enumerate(names)]
    else:
        wanted = [str(n) for n in test_views]
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            raise InputError(f"export_dnerf: test_views {unknown} are not views of the file "
                             f"(view_names {names})")
        test = [name in wanted for name in names]
    if all(test):
        raise InputError(f"export_dnerf: every view ({names}) is a test view; keep at least one "
                         f"for training")
    return test


def _warp(image, mask, H, width, height):
    """Resample an RGB image (black outside its mask) and its mask with H -> RGBA uint8."""
    size = (int(width), int(height))
    alpha = cv2.warpPerspective(mask.astype(np.float32), H, size, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    # The views are black outside the mask, i.e. premultiplied by a binary alpha:
    # warp premultiplied colour and divide by the warped alpha, so that the straight
    # alpha PNG composites correctly on the reference's black or white background.
    premult = cv2.warpPerspective(image.astype(np.float32), H, size, flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rgb = np.where(alpha[:, :, None] > 1e-6, premult / alpha[:, :, None], 0.0)
    rgba = np.empty((size[1], size[0], 4), dtype=np.uint8)
    rgba[:, :, :3] = np.clip(np.rint(rgb), 0, 255)
    rgba[:, :, 3] = np.clip(np.rint(alpha * 255.0), 0, 255)
    rgba[rgba[:, :, 3] == 0, :3] = 0
    return rgba, float(alpha.sum())


def _write_png(path, rgba):
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    Path(path).write_bytes(buf.tobytes())


def _write_fused_ply(path, points_mm, colors, scale):
    from plyfile import PlyData, PlyElement

    points = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3) / scale
    rgb = np.clip(np.rint(np.asarray(colors, dtype=np.float64).reshape(-1, 3) * 255), 0, 255)
    vertex = np.zeros(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("nx", "f4"),
                                          ("ny", "f4"), ("nz", "f4"), ("red", "u1"),
                                          ("green", "u1"), ("blue", "u1")])
    for k, name in enumerate("xyz"):
        vertex[name] = points[:, k]
    for k, name in enumerate(("red", "green", "blue")):
        vertex[name] = rgb[:, k]
    PlyData([PlyElement.describe(vertex, "vertex")], byte_order="<").write(str(path))


def export_dnerf(views_h5, out_dir, *, test_views=("cam5",), scale_mm_per_unit: float = 50.0,
                 image_format: str = "png", recenter: str = "rotate",
                 max_mask_loss: float = 0.01, init_points=None, progress: bool = True) -> Path:
    """Write a ``views`` artifact as a D-NeRF/Blender dataset for 4DGaussians.

    Layout of ``out_dir``: ``train/<view>_<frame:05d>.png`` and
    ``test/<view>_<frame:05d>.png`` (RGBA: RGB the masked view, A the mask x 255),
    ``transforms_train.json``, ``transforms_test.json``, ``transforms_val.json``
    (= test), optional ``fused.ply`` and :data:`EXPORT_RECORD`.

    Parameters
    ----------
    views_h5 : path-like
        ``views`` artifact (square views: the reference reader assumes square
        images and pixels).
    out_dir : path-like
        Destination folder; created, or replaced when it holds an earlier export
        (it must otherwise be absent or empty). Written atomically: built in a
        sibling temporary folder and moved into place.
    test_views : sequence of str or callable, keyword-only
        Names of the held-out views (default the paper rig's ``cam5``), or a rule
        ``f(name, index) -> bool``. At least one view must remain for training.
    scale_mm_per_unit : float, keyword-only
        Millimetres per exported unit. 50 mm puts the paper's ~70 x 90 x 60 mm
        volume inside the reference's +-1.3 random-init cube and the cameras
        (~247 mm away) at ~5 units, near D-NeRF's 4. Import the trained PLYs with
        ``ply-4dgs`` and ``mm_per_unit`` equal to this value.
    image_format : {"png"}, keyword-only
        Image format; only PNG holds the alpha channel the reader uses.
    recenter : {"rotate", "translate"}, keyword-only
        How each view is brought to a centred principal point and the common focal
        length (see :func:`recentering` and the module notes): ``"rotate"`` is exact
        for the reference reader; ``"translate"`` keeps the camera rotations.
    max_mask_loss : float, keyword-only
        Largest fraction of a view's mask area (any frame) that the resampling may
        push out of the image; beyond it the export is refused (make the crop
        larger). 0.01 = 1 %.
    init_points : (points (N, 3) mm, colors (N, 3) [0, 1]), optional, keyword-only
        Initial point cloud (e.g. :func:`vessel4d.reconstruct.init.visual_hull_points`)
        written as ``fused.ply`` in export units.
    progress : bool, keyword-only
        tqdm progress over views and frames.

    Returns
    -------
    pathlib.Path
        ``out_dir``.

    Raises
    ------
    InputError
        Non-square views, fewer than 2 frames, unknown test views, an existing
        non-empty folder that is not an export, bad parameters, or too much mask
        lost by the resampling.
    """
    views_h5, out_dir = Path(views_h5), Path(out_dir)
    if image_format != "png":
        raise InputError(f"export_dnerf: image_format must be 'png' (RGBA), got {image_format!r}")
    scale = float(scale_mm_per_unit)
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"export_dnerf: scale_mm_per_unit must be a finite number > 0 (mm per "
                         f"unit), got {scale_mm_per_unit!r}")
    if not 0 <= float(max_mask_loss) <= 1:
        raise InputError(f"export_dnerf: max_mask_loss must be a fraction in [0, 1], got "
                         f"{max_mask_loss!r}")
    if recenter not in _RECENTER:
        raise InputError(f"export_dnerf: recenter must be one of {_RECENTER}, got {recenter!r}")
    if out_dir.exists() and (not out_dir.is_dir() or (any(out_dir.iterdir())
                                                      and not (out_dir / EXPORT_RECORD).is_file())):
        raise InputError(f"{out_dir}: exists and is not an empty folder or an earlier export "
                         f"(no {EXPORT_RECORD}); choose another out_dir")

    with open_artifact(views_h5, "views") as views:
        names = [str(s) for s in views["view_names"].asstr()[()]]
        K = np.asarray(views["K"][()], dtype=np.float64)
        R = np.asarray(views["R_cam_world"][()], dtype=np.float64)
        t = np.asarray(views["t_cam_world"][()], dtype=np.float64)
        sizes = np.asarray(views["image_size"][()], dtype=np.int64)
        time_s = np.asarray(views["time_s"][()], dtype=np.float64)
        n_views, n_frames, height, width = views["masks"].shape
        if width != height or np.any(sizes != (width, height)):
            raise InputError(f"{views_h5}: image_size is {sizes.tolist()}, expected square "
                             f"views of {width} x {height}; the D-NeRF reader assumes square "
                             f"images (it resizes them to 800 x 800)")
        if n_frames < 2:
            raise InputError(f"{views_h5}: has {n_frames} frame(s); the reference reader "
                             f"divides times by the largest time, so at least 2 are needed")
        is_test = _split(names, test_views)
        behind = [names[v] for v in range(n_views) if t[v, 2] <= 0]
        if behind:
            raise InputError(f"{views_h5}: the world origin is behind view(s) {behind} "
                             f"(t_cam_world z <= 0); the views must look at the board origin")
        # The smallest focal length keeps every view's field of view (no content is
        # cropped by a zoom); the views of one rig differ by about 1 %.
        focal = float(np.min(K[:, [0, 1], [0, 1]]))
        cams = [recentering(K[v], R[v], t[v], width, height, focal_px=focal, mode=recenter)
                for v in range(n_views)]
        angle_x = float(2.0 * math.atan(width / (2.0 * focal)))
        times = [k / (n_frames - 1) for k in range(n_frames)]
        records = {"train": [], "test": []}
        lost = np.zeros(n_views)

        out_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.", suffix=".tmp"))
        try:
            for split in records:
                (tmp / split).mkdir()
            with tqdm(total=n_views * n_frames, desc="dnerf export", unit="frame",
                      disable=not progress) as bar:
                for v, name in enumerate(names):
                    split = "test" if is_test[v] else "train"
                    _, R_out, t_out, H = cams[v]
                    c2w = blender_c2w(R_out, t_out, scale_mm_per_unit=scale)
                    for k in range(n_frames):
                        mask = np.asarray(views["masks"][v, k], dtype=bool)
                        image = np.asarray(views["images"][v, k])
                        rgba, kept = _warp(np.where(mask[:, :, None], image, 0), mask, H,
                                           width, height)
                        if mask.any():
                            # The new focal length rescales pixel areas.
                            area = mask.sum() * focal ** 2 / (K[v, 0, 0] * K[v, 1, 1])
                            lost[v] = max(lost[v], 1.0 - kept / float(area))
                        stem = f"{split}/{name}_{k:05d}"
                        _write_png(tmp / f"{stem}.png", rgba)
                        records[split].append({"file_path": stem, "time": times[k],
                                               "transform_matrix": c2w.tolist()})
                        bar.update(1)
            worst = int(np.argmax(lost))
            if lost[worst] > float(max_mask_loss):
                raise InputError(f"{views_h5}: recentering view {names[worst]!r} pushes "
                                 f"{lost[worst]:.1%} of its mask out of the image (allowed "
                                 f"{float(max_mask_loss):.1%}); prepare the views with a larger "
                                 f"crop")
            for split, fname in (("train", "transforms_train.json"),
                                 ("test", "transforms_test.json"),
                                 ("test", "transforms_val.json")):
                payload = {"camera_angle_x": angle_x, "frames": records[split]}
                (tmp / fname).write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
            if init_points is not None:
                points, colors = init_points
                _write_fused_ply(tmp / "fused.ply", points, colors, scale)
            record = {
                "source": {"path": views_h5.name, "sha256": sha256_path(views_h5)},
                "scale_mm_per_unit": scale,
                "recenter": recenter,
                "camera_angle_x": angle_x,
                "focal_px": focal,
                "image_size": [int(width), int(height)],
                "frames": {"time_s": time_s.tolist(), "time": times},
                "views": [{"name": name, "split": "test" if is_test[v] else "train",
                           "K_view": K[v].tolist(), "K_export": cams[v][0].tolist(),
                           "R_cam_world_export": cams[v][1].tolist(),
                           "t_cam_world_export_mm": cams[v][2].tolist(),
                           "homography": cams[v][3].tolist(),
                           "mask_lost_fraction": float(lost[v])}
                          for v, name in enumerate(names)],
                "fused_ply": init_points is not None,
                "import_with": {"source_format": "ply-4dgs", "mm_per_unit": scale},
            }
            (tmp / EXPORT_RECORD).write_text(yaml.safe_dump(record, sort_keys=True),
                                             encoding="utf-8")
            os.chmod(tmp, 0o777 & ~_umask())
            _replace_dir(tmp, out_dir)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    log.info("dnerf export: %d train + %d test views x %d frames -> %s (camera_angle_x %.6f, "
             "%g mm/unit)", n_views - sum(is_test), sum(is_test), n_frames, out_dir, angle_x,
             scale)
    return out_dir


def _umask():
    from vessel4d.io.artifact import current_umask

    return current_umask()


def _replace_dir(tmp: Path, out_dir: Path) -> None:
    if out_dir.exists():
        old = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.", suffix=".old"))
        os.replace(out_dir, old / "export")
        os.replace(tmp, out_dir)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out_dir)
