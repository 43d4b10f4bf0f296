"""Reconstruction-ready views: undistort, crop around the board origin, resize, mask.

Pixel convention: pixel centres at integer coordinates, so pixel ``u`` covers
``[u - 0.5, u + 0.5]``. A crop whose top-left pixel is ``(x0, y0)`` shifts the
principal point by ``-(x0, y0)``. A resize by ``s`` maps pixel *edges*:
``u' + 0.5 = s (u + 0.5)``, hence ``f' = s f`` and ``c' = s (c + 0.5) - 0.5``.
The same edge mapping rescales a calibration made on full-resolution stills to
downscaled frames. With these rules a world point projected with the adjusted
``K`` lands exactly where its full-image projection lands after the crop and
resize (the authors' fixed ``camera_angle_x`` of 0.418 rad for a 1200 px crop,
which needs about 0.371 rad, cannot arise: the angle follows from ``K``).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from vessel4d.errors import InputError
from vessel4d.io import ArtifactWriter, open_artifact, read_artifact

log = logging.getLogger("vessel4d")

__all__ = ["adjust_intrinsics", "camera_angle_x", "crop_box", "hidden_pixels", "prepare_views",
           "project_points", "rescale_intrinsics", "resize_image", "resize_mask", "resize_region"]

# Relative tolerance on equal width and height scale factors (frames vs calibration).
_SCALE_TOL = 1e-6


def crop_box(center_uv, size_px: int, image_size) -> tuple[int, int, int, int]:
    """Square crop of ``size_px`` centred on ``center_uv``, shifted to stay inside.

    Parameters
    ----------
    center_uv : array_like, shape (2,)
        Desired centre (px, pixel centres at integers).
    size_px : int
        Side of the square crop (px).
    image_size : array_like, shape (2,)
        Image width and height (px).

    Returns
    -------
    (x0, y0, w, h) : tuple of int
        Top-left pixel and size; the crop's centre ``x0 + (w - 1) / 2`` is the
        integer-aligned pixel nearest ``center_uv`` unless clipping moved it.

    Raises
    ------
    InputError
        ``size_px`` larger than the image or not positive, or a non-finite centre.
    """
    size = int(size_px)
    width, height = (int(v) for v in np.asarray(image_size).ravel()[:2])
    if size < 1 or size > min(width, height):
        raise InputError(f"crop size_px must be in 1..{min(width, height)} for a "
                         f"{width} x {height} image, got {size_px}")
    cu, cv = (float(v) for v in np.asarray(center_uv, dtype=np.float64).ravel()[:2])
    if not (math.isfinite(cu) and math.isfinite(cv)):
        raise InputError(f"crop centre must be finite, got {(cu, cv)}")
    half = (size - 1) / 2.0
    x0 = int(np.clip(math.floor(cu - half + 0.5), 0, width - size))
    y0 = int(np.clip(math.floor(cv - half + 0.5), 0, height - size))
    return x0, y0, size, size


def adjust_intrinsics(K, box, out_px=None) -> np.ndarray:
    """Intrinsics after cropping ``box`` and resizing it to ``out_px``.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Pinhole intrinsics of the source image (px).
    box : (x0, y0, w, h)
        Crop in the source image (px).
    out_px : int or (int, int), optional
        Output width (and height; one int = square). ``None``: no resize.

    Returns
    -------
    K_out : ndarray, shape (3, 3)
        ``c -= (x0, y0)``; then ``f *= s``, ``c = s (c + 0.5) - 0.5`` per axis with
        ``s = out / crop size`` (edge mapping).
    """
    K = np.array(K, dtype=np.float64).reshape(3, 3)
    x0, y0, w, h = (int(v) for v in box)
    K[0, 2] -= x0
    K[1, 2] -= y0
    if out_px is None:
        return K
    out_w, out_h = (int(out_px), int(out_px)) if np.ndim(out_px) == 0 else (int(v) for v in out_px)
    return rescale_intrinsics(K, (out_w / w, out_h / h))


def rescale_intrinsics(K, scale) -> np.ndarray:
    """Intrinsics of an image resampled by ``scale`` (one or (sx, sy)), edge mapping.

    ``fx' = sx fx``, ``cx' = sx (cx + 0.5) - 0.5`` (same for y, skew scaled by sx).
    """
    sx, sy = (float(scale), float(scale)) if np.ndim(scale) == 0 else (float(v) for v in scale)
    S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return S @ np.asarray(K, dtype=np.float64).reshape(3, 3)


def camera_angle_x(K, width) -> float:
    """Horizontal field of view ``2 atan(W / (2 fx))`` (rad) of a pinhole view."""
    return float(2.0 * math.atan(float(width) / (2.0 * float(np.asarray(K)[0, 0]))))


def project_points(K, R, t, points_mm) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection ``K (R p + t)`` of world points (mm) -> (uv (M, 2) px, depth (M,) mm)."""
    p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    pc = p @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64).reshape(3)
    h = pc @ np.asarray(K, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        return h[:, :2] / pc[:, 2:3], pc[:, 2]


def resize_image(image: np.ndarray, out_px: int) -> np.ndarray:
    """Resize an (h, w, 3) uint8 image to ``out_px`` square with area averaging."""
    return cv2.resize(image, (int(out_px), int(out_px)), interpolation=cv2.INTER_AREA)


def resize_mask(mask: np.ndarray, out_px: int) -> np.ndarray:
    """Resize an (h, w) bool mask: an output pixel is True when >= half its area is."""
    area = cv2.resize(np.asarray(mask, dtype=np.float32), (int(out_px), int(out_px)),
                      interpolation=cv2.INTER_AREA)
    return area >= 0.5


def resize_region(region: np.ndarray, out_px: int) -> np.ndarray:
    """Resize an (h, w) bool region conservatively: an output pixel is True when any of it is.

    For the unknown (occluded) pixels: an output pixel partly hidden is not known to
    show the background.
    """
    area = cv2.resize(np.asarray(region, dtype=np.float32), (int(out_px), int(out_px)),
                      interpolation=cv2.INTER_AREA)
    # INTER_AREA sums float32 weights: a covered fraction of 1e-7 is rounding, not cover.
    return area > 1e-6


def hidden_pixels(region: np.ndarray, vessel: np.ndarray) -> np.ndarray:
    """The unknown pixels of one square view.

    Parameters
    ----------
    region : ndarray, shape (h, w), bool
        Pixels an occluder may hide, at the view's source size.
    vessel : ndarray, shape (S, S), bool
        The view's vessel mask at its output size.

    Returns
    -------
    ndarray, shape (S, S), bool
        ``region`` resized to ``S`` by any coverage (:func:`resize_region`) where its
        size differs, without the vessel pixels (the vessel wins a pixel both claim).
    """
    region = np.asarray(region, dtype=bool)
    if region.shape != vessel.shape:
        region = resize_region(region, vessel.shape[0])
    return region & ~vessel


def _view_region(region, setup) -> np.ndarray:
    """Undistort (nearest), crop and resize one (H, W) bool region of a source frame."""
    region = np.asarray(region, dtype=bool)
    if setup["remap"] is not None:
        region = cv2.remap(region.astype(np.uint8), *setup["remap"], cv2.INTER_NEAREST,
                           borderMode=cv2.BORDER_CONSTANT).astype(bool)
    x0, y0, cw, ch = setup["box"]
    return region[y0:y0 + ch, x0:x0 + cw]


def _frame_intrinsics(calib, cam: int, frame_w: int, frame_h: int, path: Path) -> np.ndarray:
    K = np.asarray(calib["K"][cam], dtype=np.float64)
    cw, ch = (int(v) for v in calib["image_size"][cam])
    if (cw, ch) == (frame_w, frame_h):
        return K
    sx, sy = frame_w / cw, frame_h / ch
    name = str(calib["camera_names"][cam])
    if abs(sx - sy) > _SCALE_TOL * max(sx, sy):
        raise InputError(f"{path}: image_size of camera {name!r} is {cw} x {ch}, but its frames "
                         f"are {frame_w} x {frame_h}; expected the same size or one uniform "
                         f"scale factor")
    log.info("views: camera %s calibrated at %d x %d, frames are %d x %d: K rescaled by %.6g",
             name, cw, ch, frame_w, frame_h, sx)
    return rescale_intrinsics(K, sx)


def prepare_views(frames, masks, calibration, out, *, size_px: int = 1200,
                  resize_px: int | None = None, undistort: bool = True,
                  progress: bool = True) -> Path:
    """Build ``views.h5``: undistorted, cropped, resized, masked frames with exact K.

    Per view: (1) rescale the calibration ``K`` to the frame size when the
    calibration stills had another resolution (one uniform factor ``s``);
    (2) undistort frames and masks when the camera has non-zero distortion and
    ``undistort`` (keeping the same ``K``: images bilinear, masks nearest);
    (3) crop a square of ``round(size_px * s)`` px centred on the projection of
    the world (board) origin, shifted to stay inside the image; (4) resize to
    ``resize_px`` (images ``INTER_AREA``, masks by area fraction >= 0.5);
    (5) set pixels outside the mask to black. An ``occluded`` region in ``masks``
    (pixels an occluder may hide the vessel in) follows the same undistortion and
    crop; after a resize an output pixel is occluded when any of its area is
    (:func:`resize_region`), unless it is a vessel pixel.

    Parameters
    ----------
    frames : path-like
        ``frames`` artifact (images (view, frame, H, W, 3) uint8).
    masks : path-like
        ``masks`` artifact of the same views, frames and size.
    calibration : path-like
        ``calibration`` artifact; cameras are matched to views by name.
    out : path-like
        Destination ``views`` artifact (written atomically, frame by frame).
    size_px : int
        Crop side in pixels *of the calibration images* (paper: 1200 of the 1360 px
        views); scaled by ``s`` when frames are downscaled.
    resize_px : int, optional
        Output side after the crop (CPU runs); ``None`` keeps the crop size.
    undistort : bool
        Remove lens distortion before cropping, so the views are pure pinhole.
    progress : bool
        tqdm progress over views and frames.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    InputError
        A view's camera missing in the calibration, mismatched masks, a size
        mismatch that is not one uniform scale, a crop larger than the frames, a
        board origin behind a camera.
    """
    frames, masks, calibration, out = (Path(p) for p in (frames, masks, calibration, out))
    if resize_px is not None and int(resize_px) < 1:
        raise InputError(f"resize_px must be a positive number of pixels or None, got {resize_px!r}")
    calib = read_artifact(calibration, "calibration")
    cam_names = [str(s) for s in calib["camera_names"]]
    with open_artifact(frames, "frames") as fr, open_artifact(masks, "masks") as mk:
        images, mask_data = fr["images"], mk["masks"]
        n_views, n_frames, height, width = images.shape[:4]
        view_names = [str(s) for s in fr["view_names"].asstr()[()]]
        mask_views = [str(s) for s in mk["view_names"].asstr()[()]]
        if mask_views != view_names:
            raise InputError(f"{masks}: view_names {mask_views} do not match those of {frames} "
                             f"{view_names}")
        if mask_data.shape != (n_views, n_frames, height, width):
            raise InputError(f"{masks}: masks have shape {mask_data.shape}, expected "
                             f"{(n_views, n_frames, height, width)} as in {frames}")
        occluded = mk.get("occluded")
        if occluded is not None and occluded.shape != mask_data.shape:
            raise InputError(f"{masks}: occluded has shape {occluded.shape}, expected "
                             f"{mask_data.shape} as its masks")
        time_s = np.asarray(fr["time_s"][()], dtype=np.float64)
        missing = [n for n in view_names if n not in cam_names]
        if missing:
            raise InputError(f"{calibration}: camera_names {cam_names} lack the camera(s) "
                             f"{missing} of {frames}")

        setups = []
        for v, name in enumerate(view_names):
            cam = cam_names.index(name)
            K_full = _frame_intrinsics(calib, cam, width, height, calibration)
            scale = width / int(calib["image_size"][cam][0])
            dist = np.asarray(calib["dist"][cam], dtype=np.float64)
            R = np.asarray(calib["R_cam_world"][cam], dtype=np.float64)
            t = np.asarray(calib["t_cam_world"][cam], dtype=np.float64)
            remap = None
            if np.any(dist != 0):
                if undistort:
                    remap = cv2.initUndistortRectifyMap(K_full, dist, None, K_full,
                                                        (width, height), cv2.CV_32FC1)
                else:
                    log.warning("views: camera %s has lens distortion but undistort=False; "
                                "its views are not pure pinhole", name)
            origin_uv, depth = project_points(K_full, R, t, np.zeros((1, 3)))
            if depth[0] <= 0:
                raise InputError(f"{calibration}: the world origin is behind camera {name!r} "
                                 f"(depth {depth[0]:.3g} mm); cannot centre its crop")
            crop = int(round(size_px * scale))
            if crop < 1 or crop > min(width, height):
                raise InputError(f"size_px={size_px} (calibration px) is {crop} px in the "
                                 f"{width} x {height} frames of {frames}, larger than the frames; "
                                 f"choose size_px <= {int(min(width, height) / scale)}")
            box = crop_box(origin_uv[0], crop, (width, height))
            out_px = crop if resize_px is None else int(resize_px)
            K_view = adjust_intrinsics(K_full, box, None if resize_px is None else out_px)
            setups.append(dict(remap=remap, box=box, out_px=out_px, K=K_view, R=R, t=t))

        out_px = setups[0]["out_px"]
        if any(s["out_px"] != out_px for s in setups):
            raise InputError(f"{calibration}: cameras were calibrated at different image sizes, "
                             f"giving crops of {[s['out_px'] for s in setups]} px; set resize_px "
                             f"so that every view has the same size")
        data = {
            "view_names": view_names, "time_s": time_s,
            "K": np.stack([s["K"] for s in setups]),
            "R_cam_world": np.stack([s["R"] for s in setups]),
            "t_cam_world": np.stack([s["t"] for s in setups]),
            "image_size": np.full((n_views, 2), out_px, dtype=np.int32),
            "crop_box": np.array([s["box"] for s in setups], dtype=np.int32),
        }
        params = {"size_px": int(size_px), "resize_px": None if resize_px is None else int(resize_px),
                  "undistort": bool(undistort)}
        streamed = {"images": (n_views, n_frames, out_px, out_px, 3),
                    "masks": (n_views, n_frames, out_px, out_px)}
        if occluded is not None:
            streamed["occluded"] = streamed["masks"]
        with ArtifactWriter(out, "views", data=data, streamed=streamed,
                            params=params,
                            inputs={"frames": frames, "masks": masks, "calibration": calibration},
                            attrs={"undistorted": bool(undistort)}) as w:
            with tqdm(total=n_views * n_frames, desc="views", unit="frame",
                      disable=not progress) as bar:
                for v, s in enumerate(setups):
                    x0, y0, cw, ch = s["box"]
                    for t in range(n_frames):
                        image = np.asarray(images[v, t])
                        if s["remap"] is not None:
                            image = cv2.remap(image, *s["remap"], cv2.INTER_LINEAR,
                                              borderMode=cv2.BORDER_CONSTANT)
                        image = image[y0:y0 + ch, x0:x0 + cw]
                        mask = _view_region(mask_data[v, t], s)
                        if s["out_px"] != cw:
                            image = resize_image(image, s["out_px"])
                            mask = resize_mask(mask, s["out_px"])
                        w["images"][v, t] = np.where(mask[:, :, None], image, 0).astype(np.uint8)
                        w["masks"][v, t] = mask
                        if occluded is not None:
                            w["occluded"][v, t] = hidden_pixels(
                                _view_region(occluded[v, t], s), mask)
                        bar.update(1)
    log.info("views: %d views x %d frames, %d px -> %s", n_views, n_frames, out_px, out)
    return out
