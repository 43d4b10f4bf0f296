"""Multi-camera recordings on disk, laid out as a real rig writes them.

Two layouts (``recording.yaml`` says which):

``cameras``
    one folder of PNG frames per camera: ``<camera>/000000.png``, ...
``composite``
    one video of the OBS-style composite: the views tiled on a grid (3 x 3 for nine
    cameras, row-major in camera order), ``composite.mkv``. Encoded losslessly in RGB
    (H.264 ``libx264rgb``, CRF 0) by default, so tiles are bit-exact; ``lossless=False``
    writes a lossy yuv420p H.264 file like a real OBS capture.

``recording.yaml`` holds the layout, frame rate, frame count, camera names and view
size. Writes are atomic (a temporary folder renamed into place) and deterministic
(PNG without timestamps; ffmpeg with bitexact flags, one thread).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from vessel4d.io.artifact import current_umask

LAYOUTS = ("cameras", "composite")
COMPOSITE_FILE = "composite.mkv"
METADATA_FILE = "recording.yaml"


def _temp_dir(folder: Path) -> Path:
    """A temporary sibling of ``folder`` with the permissions a plain mkdir would give."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
    os.chmod(tmp, 0o777 & ~current_umask())
    return tmp


def composite_grid(n_views: int) -> tuple[int, int]:
    """Rows and columns of the composite for ``n_views`` tiles (3 x 3 for nine)."""
    cols = math.ceil(math.sqrt(n_views))
    return math.ceil(n_views / cols), cols


def tile_views(views: np.ndarray) -> np.ndarray:
    """Tile (C, H, W, 3) views into one composite image, row-major, black padding."""
    n, h, w, _ = views.shape
    rows, cols = composite_grid(n)
    canvas = np.zeros((rows * h, cols * w, 3), dtype=np.uint8)
    for k in range(n):
        r, c = divmod(k, cols)
        canvas[r * h:(r + 1) * h, c * w:(c + 1) * w] = views[k]
    return canvas


class RecordingWriter:
    """Write a recording frame by frame; the folder appears only on :meth:`close`.

    Parameters
    ----------
    root : path-like
        Destination folder (replaced if it exists).
    camera_names : sequence of str
    fps : float
        Frame rate (Hz).
    layout : {"cameras", "composite"}
    lossless : bool
        Composite only: lossless RGB H.264 (default) or lossy yuv420p H.264.
    extra : dict, optional
        More metadata for ``recording.yaml`` (e.g. ``synthetic: true``).

    Examples
    --------
    >>> with RecordingWriter(root, names, fps=20) as rec:   # doctest: +SKIP
    ...     for views in frames:                              # (C, H, W, 3) uint8
    ...         rec.add_frame(views)
    """

    def __init__(self, root, camera_names: Sequence[str], *, fps: float, layout: str = "cameras",
                 lossless: bool = True, extra: dict | None = None):
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        self.root = Path(root)
        self.names = list(camera_names)
        self.fps, self.layout, self.lossless = float(fps), layout, lossless
        self.extra = dict(extra or {})
        self._tmp = _temp_dir(self.root)
        self._n_frames = 0
        self._size = None
        self._video = None

    def add_frame(self, views: np.ndarray) -> None:
        """Append one frame: ``views`` (C, H, W, 3) uint8 in camera order."""
        views = np.asarray(views)
        if views.dtype != np.uint8 or views.ndim != 4 or views.shape[0] != len(self.names):
            raise ValueError(f"views must be ({len(self.names)}, H, W, 3) uint8, got "
                             f"{views.shape} {views.dtype}")
        if self._size is None:
            self._size = views.shape[1:3]
        elif views.shape[1:3] != self._size:
            raise ValueError("all frames must have the same view size")
        if self.layout == "cameras":
            import imageio.v3 as iio

            for name, view in zip(self.names, views):
                folder = self._tmp / name
                folder.mkdir(exist_ok=True)
                iio.imwrite(folder / f"{self._n_frames:06d}.png", view)
        else:
            canvas = tile_views(views)
            if self._video is None:
                self._video = self._open_video(canvas.shape[1], canvas.shape[0])
            self._video.send(np.ascontiguousarray(canvas))
        self._n_frames += 1

    def _open_video(self, width: int, height: int):
        import imageio_ffmpeg

        exact = ["-fflags", "+bitexact", "-flags:v", "+bitexact", "-map_metadata", "-1",
                 "-threads", "1"]
        if self.lossless:
            kwargs = dict(codec="libx264rgb", pix_fmt_out="rgb24",
                          output_params=["-crf", "0", *exact])
        else:
            kwargs = dict(codec="libx264", pix_fmt_out="yuv420p",
                          output_params=["-crf", "18", *exact])
        writer = imageio_ffmpeg.write_frames(
            str(self._tmp / COMPOSITE_FILE), (width, height), fps=self.fps,
            pix_fmt_in="rgb24", macro_block_size=1, ffmpeg_log_level="error", **kwargs)
        writer.send(None)
        return writer

    def close(self) -> Path:
        """Finish the video, write ``recording.yaml`` and move the folder into place."""
        if self._video is not None:
            self._video.close()
            self._video = None
        height, width = self._size if self._size else (0, 0)
        meta = {
            "format": "vessel4d-recording",
            "version": 1,
            "layout": self.layout,
            "fps": self.fps,
            "frames": self._n_frames,
            "cameras": self.names,
            "view_size_px": [int(width), int(height)],
            **self.extra,
        }
        if self.layout == "composite":
            rows, cols = composite_grid(len(self.names))
            meta["composite"] = {"file": COMPOSITE_FILE, "grid": [rows, cols],
                                 "lossless": self.lossless}
        with open(self._tmp / METADATA_FILE, "w", encoding="utf-8") as fh:
            yaml.safe_dump(meta, fh, sort_keys=True)
        if self.root.exists():
            shutil.rmtree(self.root)
        os.replace(self._tmp, self.root)
        return self.root

    def abort(self) -> None:
        """Discard everything written so far."""
        if self._video is not None:
            try:
                self._video.close()
            finally:
                self._video = None
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_images(folder, images: dict[str, np.ndarray], *, metadata: dict | None = None) -> Path:
    """Write named RGB images as ``<name>.png`` (plus ``metadata.yaml``) atomically."""
    import imageio.v3 as iio

    folder = Path(folder)
    tmp = _temp_dir(folder)
    try:
        for name, image in images.items():
            iio.imwrite(tmp / f"{name}.png", np.asarray(image, dtype=np.uint8))
        if metadata is not None:
            with open(tmp / "metadata.yaml", "w", encoding="utf-8") as fh:
                yaml.safe_dump(metadata, fh, sort_keys=True)
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def read_recording_metadata(root) -> dict:
    """Read and check ``recording.yaml`` of a recording folder.

    Parameters
    ----------
    root : path-like
        Recording folder.

    Returns
    -------
    dict
        The metadata, with ``layout``, ``fps`` (float), ``cameras`` (list of str),
        ``view_size_px`` ([w, h]) checked, and for a composite ``composite.grid``
        and ``composite.file``.

    Raises
    ------
    InputError
        Missing file, not a vessel4d recording, or a field of the wrong kind.
    """
    from vessel4d.errors import InputError

    path = Path(root) / METADATA_FILE
    if not path.is_file():
        raise InputError(f"{path}: file not found (a recording folder holds {METADATA_FILE})")
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != "vessel4d-recording":
        raise InputError(f"{path}: field 'format' must be 'vessel4d-recording'")
    if meta.get("layout") not in LAYOUTS:
        raise InputError(f"{path}: field 'layout' is {meta.get('layout')!r}, expected one of "
                         f"{LAYOUTS}")
    fps = meta.get("fps")
    if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not fps > 0:
        raise InputError(f"{path}: field 'fps' is {fps!r}, expected a positive number (Hz)")
    meta["fps"] = float(fps)
    names = meta.get("cameras")
    if (not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names)
            or len(set(names)) != len(names)):
        raise InputError(f"{path}: field 'cameras' must be a non-empty list of distinct names")
    size = meta.get("view_size_px")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) for v in size)):
        raise InputError(f"{path}: field 'view_size_px' is {size!r}, expected [width, height]")
    if meta["layout"] == "composite":
        comp = meta.get("composite")
        grid = comp.get("grid") if isinstance(comp, dict) else None
        if not (isinstance(grid, list) and len(grid) == 2 and all(isinstance(v, int) for v in grid)
                and grid[0] * grid[1] >= len(names)):
            raise InputError(f"{path}: field 'composite.grid' is {grid!r}, expected [rows, cols] "
                             f"with room for {len(names)} cameras")
        if not isinstance(comp.get("file"), str):
            raise InputError(f"{path}: field 'composite.file' must name the video file")
    return meta
