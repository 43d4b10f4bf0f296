"""Reading calibration stills: one image, a folder of images, or frames of a video.

Every reader returns RGB uint8 arrays (H, W, 3); gray images are expanded to three
channels and an alpha channel is dropped. Failures raise
:class:`~vessel4d.errors.InputError` naming the camera and the file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vessel4d.errors import InputError
from vessel4d.io.video import IMAGE_SUFFIXES, VideoStream, natural_key, read_image

__all__ = ["IMAGE_SUFFIXES", "VIDEO_SUFFIXES", "camera_sources", "natural_key", "read_rgb_image",
           "read_stills"]

VIDEO_SUFFIXES = (".mkv", ".mp4", ".avi", ".mov", ".webm")


def read_rgb_image(path: str | os.PathLike, *, camera: str = "?") -> np.ndarray:
    """Read one image file as RGB (:func:`vessel4d.io.video.read_image`).

    Parameters
    ----------
    path : path-like
        PNG, JPEG, TIFF or BMP file.
    camera : str
        Camera name for error messages.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
    """
    try:
        return read_image(path)
    except InputError as exc:
        raise InputError(f"camera {camera}: {exc}") from None


def read_stills(
    source: str | os.PathLike, *, camera: str = "?", video_stride: int = 20
) -> list[tuple[str, np.ndarray]]:
    """Calibration views of one camera.

    Parameters
    ----------
    source : path-like
        An image file; a folder of image files (read in natural name order, so the
        first name is the reference pose); or a video file (frames ``0,
        video_stride, 2 video_stride, ...``; frame 0 is the reference pose).
    camera : str
        Camera name for error messages.
    video_stride : int
        Frame step when sampling a video (default 20: one frame per second at the
        paper's 20 fps).

    Returns
    -------
    list of (label, image)
        ``label`` is the file name, or ``"<video>#<frame>"``; ``image`` is RGB uint8
        (H, W, 3). Never empty.
    """
    path = Path(source)
    if not path.exists():
        raise InputError(f"camera {camera}: calibration input {path} does not exist "
                         "(expected an image, a folder of images or a video)")
    if path.is_dir():
        files = sorted((p for p in path.iterdir()
                        if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                       key=lambda p: natural_key(p.name))
        if not files:
            raise InputError(f"camera {camera}: folder {path} holds no images "
                             f"(expected files ending in {', '.join(IMAGE_SUFFIXES)})")
        return [(p.name, read_rgb_image(p, camera=camera)) for p in files]
    suffix = path.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return [(path.name, read_rgb_image(path, camera=camera))]
    if suffix in VIDEO_SUFFIXES:
        return _read_video(path, camera=camera, stride=video_stride)
    raise InputError(f"camera {camera}: {path} is not an image ({', '.join(IMAGE_SUFFIXES)}), "
                     f"a video ({', '.join(VIDEO_SUFFIXES)}) or a folder")


def _read_video(path: Path, *, camera: str, stride: int) -> list[tuple[str, np.ndarray]]:
    if int(stride) < 1:
        raise InputError(f"video_stride must be >= 1, got {stride}")
    try:
        frames = [(f"{path.name}#{k}", frame)
                  for k, frame in enumerate(VideoStream(path).frames()) if k % int(stride) == 0]
    except InputError as exc:
        raise InputError(f"camera {camera}: {exc}") from None
    if not frames:
        raise InputError(f"camera {camera}: video {path} has no frames")
    return frames



def camera_sources(folder: str | os.PathLike) -> dict[str, Path]:
    """Per-camera calibration inputs of a session folder.

    Parameters
    ----------
    folder : path-like
        Holds one entry per camera: an image or video file named ``<camera>.<ext>``
        or a sub-folder ``<camera>/`` of images. A ``metadata.yaml`` with a
        ``cameras`` list (as the synthetic generator writes) fixes the camera order;
        otherwise cameras are in natural name order (cam2 before cam10).

    Returns
    -------
    dict camera name -> pathlib.Path
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"calibration folder {folder} does not exist or is not a folder")
    found: dict[str, Path] = {}
    for p in folder.iterdir():
        if p.name.startswith("."):
            continue
        if p.is_dir() or p.suffix.lower() in IMAGE_SUFFIXES + VIDEO_SUFFIXES:
            if p.stem in found:
                raise InputError(f"calibration folder {folder}: two inputs for camera "
                                 f"{p.stem!r} ({found[p.stem].name}, {p.name})")
            found[p.stem] = p
    if not found:
        raise InputError(f"calibration folder {folder} holds no camera images, videos or "
                         "sub-folders")
    order = sorted(found, key=natural_key)
    meta = folder / "metadata.yaml"
    if meta.is_file():
        listed = folder_metadata(folder).get("cameras")
        if listed:
            missing = [c for c in listed if c not in found]
            if missing:
                raise InputError(f"{meta}: field 'cameras' lists {missing}, which have no "
                                 f"image, video or sub-folder in {folder}")
            order = [str(c) for c in listed] + [c for c in order if c not in listed]
    return {name: found[name] for name in order}


def folder_metadata(folder: str | os.PathLike) -> dict:
    """The ``metadata.yaml`` of a calibration folder as a dict (empty when absent).

    Raises
    ------
    InputError
        The file is not a YAML mapping.
    """
    import yaml

    meta = Path(folder) / "metadata.yaml"
    if not meta.is_file():
        return {}
    try:
        values = yaml.safe_load(meta.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"{meta}: not valid YAML ({exc})") from None
    if not isinstance(values, dict):
        raise InputError(f"{meta}: expected a mapping of fields, got {type(values).__name__}")
    return values
