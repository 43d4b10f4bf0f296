"""Decoding of frame sources: video files (OpenCV) and folders of still images.

A *stream* is one sequence of frames on disk: a video file or a folder of numbered
images. :class:`VideoStream` and :class:`ImageFolderStream` share one interface
(``frames()`` yields RGB uint8 (H, W, 3) arrays in order, ``size``, ``fps``), so the
ingest stage can treat a 3 x 3 composite, one video per camera and one image folder
per camera alike. Frames are decoded one at a time; nothing holds a whole video.

Video frames are decoded with ``cv2.VideoCapture`` and converted BGR -> RGB (exact
for a lossless RGB H.264 file such as :mod:`vessel4d.io.recording` writes).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from vessel4d.errors import InputError

#: Still-image suffixes an image folder may hold (compared case-insensitively).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


def natural_key(name: str) -> list:
    """Sort key that orders embedded numbers by value (cam2 before cam10, frame9 before
    frame10)."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


class VideoStream:
    """One video file, decoded with OpenCV.

    Parameters
    ----------
    path : path-like
        Video file (any container/codec the OpenCV FFmpeg backend reads).
    fps : float, optional
        Frame rate (Hz) overriding the container's (e.g. a header that is wrong).

    Raises
    ------
    InputError
        Missing file, a file OpenCV cannot open, or no frame rate known.
    """

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: video file not found")
        cap = cv2.VideoCapture(str(self.path))
        try:
            if not cap.isOpened():
                raise InputError(f"{self.path}: OpenCV cannot open this file as a video")
            width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            header_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        finally:
            cap.release()
        if width <= 0 or height <= 0:
            raise InputError(f"{self.path}: video reports no frame size")
        self.size = (width, height)
        self.fps = float(fps) if fps is not None else header_fps
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise InputError(f"{self.path}: the video header has no frame rate; pass fps=")

    def frames(self, limit: int | None = None) -> Iterator[np.ndarray]:
        """Yield the frames in order (the first ``limit`` only) as RGB uint8 (H, W, 3)."""
        cap = cv2.VideoCapture(str(self.path))
        try:
            for _ in iter(int, 1) if limit is None else range(int(limit)):
                ok, bgr = cap.read()
                if not ok:
                    return
                yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        finally:
            cap.release()

    def count(self) -> int:
        """Number of decodable frames (counted by demuxing: container counts can be wrong)."""
        cap = cv2.VideoCapture(str(self.path))
        n = 0
        try:
            while cap.grab():
                n += 1
        finally:
            cap.release()
        return n

    def __repr__(self) -> str:
        return f"VideoStream({str(self.path)!r}, size={self.size}, fps={self.fps:g})"


class ImageFolderStream:
    """A folder of still images, one frame per file, in sorted file-name order.

    Parameters
    ----------
    folder : path-like
        Folder holding ``*.png`` (or ``.jpg``, ``.tif``, ``.bmp``) frames; names are
        sorted as strings, so zero-padded numbers (``000000.png``) order correctly.
    fps : float
        Frame rate (Hz): an image folder carries none.

    Raises
    ------
    InputError
        Missing or empty folder, unknown fps.
    """

    def __init__(self, folder: str | os.PathLike, *, fps: float | None):
        self.path = Path(folder)
        if not self.path.is_dir():
            raise InputError(f"{self.path}: image folder not found")
        # Natural order: frame9.png before frame10.png (zero-padded names sort the same).
        self.files = sorted((p for p in self.path.iterdir()
                             if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                            key=lambda p: natural_key(p.name))
        if not self.files:
            raise InputError(f"{self.path}: no image files ({', '.join(IMAGE_SUFFIXES)}) found")
        if fps is None or not np.isfinite(fps) or fps <= 0:
            raise InputError(f"{self.path}: an image folder has no frame rate; pass fps= "
                             f"(a positive number of Hz)")
        self.fps = float(fps)
        first = read_image(self.files[0])
        self.size = (first.shape[1], first.shape[0])

    def __len__(self) -> int:
        return len(self.files)

    def count(self) -> int:
        """Number of frames (image files)."""
        return len(self.files)

    def frames(self, limit: int | None = None) -> Iterator[np.ndarray]:
        """Yield the images in order (the first ``limit`` only) as RGB uint8 (H, W, 3)."""
        for file in self.files[:limit]:
            image = read_image(file)
            if (image.shape[1], image.shape[0]) != self.size:
                raise InputError(f"{file}: image is {image.shape[1]} x {image.shape[0]} px, "
                                 f"expected {self.size[0]} x {self.size[1]} like "
                                 f"{self.files[0].name}")
            yield image

    def __repr__(self) -> str:
        return f"ImageFolderStream({str(self.path)!r}, {len(self.files)} files, fps={self.fps:g})"


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read one image as RGB uint8 (H, W, 3) (grey is replicated, alpha dropped).

    Decoded with OpenCV (which fails quietly on a bad file rather than trying every
    plugin); 16-bit images are reduced to their 8 high bits.

    Raises
    ------
    InputError
        Unreadable file or a bit depth other than 8 or 16.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: image file not found")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: cannot read image (not a PNG, JPEG, TIFF or BMP OpenCV "
                         f"can decode)")
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.dtype != np.uint8:
        raise InputError(f"{path}: image dtype is {image.dtype}, expected 8- or 16-bit")
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise InputError(f"{path}: image shape {image.shape}, expected (H, W, 3) RGB")
    return np.ascontiguousarray(image[:, :, 2::-1])


def open_stream(path: str | os.PathLike, *, fps: float | None = None):
    """A :class:`VideoStream` for a file or an :class:`ImageFolderStream` for a folder."""
    path = Path(path)
    if path.is_dir():
        return ImageFolderStream(path, fps=fps)
    return VideoStream(path, fps=fps)


def split_tiles(image: np.ndarray, grid: tuple[int, int], tile_size: tuple[int, int],
                n_tiles: int) -> list[np.ndarray]:
    """Cut a composite into its tiles, row-major.

    Parameters
    ----------
    image : ndarray, shape (rows * h, cols * w, 3)
    grid : (rows, cols)
    tile_size : (w, h)
        Tile width and height in px.
    n_tiles : int
        Tiles to return (the first ``n_tiles`` cells, row-major).

    Returns
    -------
    list of ndarray, each (h, w, 3)
        Views into ``image``.
    """
    _, cols = grid
    w, h = tile_size
    return [image[(k // cols) * h:(k // cols + 1) * h, (k % cols) * w:(k % cols + 1) * w]
            for k in range(n_tiles)]
