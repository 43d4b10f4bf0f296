"""Resolve what the user points ingest at into streams and the camera views they hold.

A *source* is a recording folder, a composite video file, or a mapping camera ->
video file / image folder. A recording folder either has a ``recording.yaml`` (our
layout, :mod:`vessel4d.io.recording`) or is laid out the way a lab's capture leaves
it: one image folder or one video per camera (camera names from the folder or file
names, in natural order: cam2 before cam10), or a single composite video. It resolves
into :class:`Source`: the camera names in view order and the streams, each a file to
decode once per pass together with the views it carries (a composite carries all of
them as tiles).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vessel4d.errors import InputError
from vessel4d.io.recording import METADATA_FILE, read_recording_metadata
from vessel4d.io.stills import VIDEO_SUFFIXES
from vessel4d.io.video import (
    IMAGE_SUFFIXES,
    ImageFolderStream,
    VideoStream,
    natural_key,
    open_stream,
    split_tiles,
)

SOURCE_LAYOUTS = ("composite", "videos", "images")


@dataclass
class StreamViews:
    """One decodable stream and the views it carries.

    Attributes
    ----------
    stream : VideoStream or ImageFolderStream
    views : list of int
        View index (into :attr:`Source.names`) of every carried view.
    tiles : list of int or None
        Composite tile (row-major cell) of each view; None for a single-view stream.
    grid : (rows, cols) or None
    tile_size : (w, h)
    """

    stream: object
    views: list
    tiles: list | None
    grid: tuple | None
    tile_size: tuple

    def split(self, frame: np.ndarray) -> list[np.ndarray]:
        """The carried views of one decoded frame, in :attr:`views` order."""
        if self.tiles is None:
            return [frame]
        cells = split_tiles(frame, self.grid, self.tile_size, max(self.tiles) + 1)
        return [cells[k] for k in self.tiles]


@dataclass
class Source:
    """A resolved source: layout, camera names (view order), streams, frame rate, inputs."""

    layout: str
    names: list
    streams: list
    fps: float
    view_size: tuple
    inputs: dict

    @property
    def label(self) -> str:
        """The source's file(s), for messages."""
        return ", ".join(str(p) for p in self.inputs.values())


def _pick(names: list, cameras, where: str) -> list[int]:
    if cameras is None:
        return list(range(len(names)))
    cameras = [str(c) for c in cameras]
    unknown = [c for c in cameras if c not in names]
    if unknown:
        raise InputError(f"{where}: cameras {unknown} are unknown; available: {names}")
    if len(set(cameras)) != len(cameras):
        raise InputError(f"cameras: names must be distinct, got {cameras}")
    return [names.index(c) for c in cameras]


def _composite(path: Path, names: list, tiles: list, grid, tile_px, fps) -> StreamViews:
    stream = VideoStream(path, fps=fps)
    rows, cols = (int(g) for g in grid)
    if rows < 1 or cols < 1:
        raise InputError(f"grid: expected positive (rows, cols), got {grid}")
    width, height = stream.size
    if tile_px is None:
        if width % cols or height % rows:
            raise InputError(f"{path}: composite of {width} x {height} px does not divide into "
                             f"a {rows} x {cols} grid (field 'grid'); pass tile_px")
        tile = (width // cols, height // rows)
    else:
        tile = (int(tile_px), int(tile_px)) if np.ndim(tile_px) == 0 else \
            tuple(int(v) for v in tile_px)
        if tile[0] * cols != width or tile[1] * rows != height:
            raise InputError(f"{path}: tile_px {tile_px} on a {rows} x {cols} grid makes "
                             f"{tile[0] * cols} x {tile[1] * rows} px, but the composite is "
                             f"{width} x {height} px")
    if max(tiles) >= rows * cols:
        raise InputError(f"cameras: {len(names)} cameras do not fit a {rows} x {cols} grid")
    return StreamViews(stream, list(range(len(tiles))), list(tiles), (rows, cols), tile)


def resolve_source(source, *, cameras=None, layout=None, grid=(3, 3), tile_px=None,
                   fps=None) -> Source:
    """Resolve a source argument of :func:`vessel4d.ingest.ingest_recording`.

    Raises
    ------
    InputError
        Missing files, unknown cameras, a tile size that does not fit the video,
        views of different sizes or frame rates, a layout other than the source's.
    """
    if layout is not None and layout not in SOURCE_LAYOUTS:
        raise InputError(f"layout: expected one of {SOURCE_LAYOUTS} or None, got {layout!r}")
    if isinstance(source, Mapping):
        resolved = _from_mapping(source, cameras, fps)
    else:
        path = Path(source)
        if path.is_dir() and (path / METADATA_FILE).is_file():
            resolved = _from_recording(path, cameras, tile_px, fps)
        elif path.is_dir():
            resolved = _from_plain_folder(path, cameras, grid, tile_px, fps)
        elif path.is_file():
            resolved = _from_composite_file(path, cameras, grid, tile_px, fps)
        else:
            raise InputError(f"{path}: source not found (expected a recording folder with "
                             f"recording.yaml, a composite video, or a mapping camera -> path)")
    if layout is not None and layout != resolved.layout:
        raise InputError(f"layout: given {layout!r}, but the source is a {resolved.layout!r} "
                         f"recording")
    return resolved


def _from_composite_file(path: Path, cameras, grid, tile_px, fps) -> Source:
    rows, cols = (int(g) for g in grid)
    names = [str(c) for c in cameras] if cameras is not None else \
        [f"cam{k + 1}" for k in range(rows * cols)]
    if len(set(names)) != len(names):
        raise InputError(f"cameras: names must be distinct, got {names}")
    views = _composite(path, names, list(range(len(names))), grid, tile_px, fps)
    return Source("composite", names, [views], views.stream.fps, views.tile_size,
                  {"composite": path})


def _from_plain_folder(root: Path, cameras, grid, tile_px, fps) -> Source:
    """A folder without recording.yaml: per-camera image folders or videos, or one
    composite video."""
    folders, videos = [], []
    for p in root.iterdir():
        if p.name.startswith("."):
            continue
        if p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir()):
            folders.append(p)
        elif p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            videos.append(p)
    if folders and videos:
        raise InputError(f"{root}: holds both image folders ({', '.join(p.name for p in folders)}) "
                         f"and videos ({', '.join(p.name for p in videos)}); a recording "
                         f"folder holds one kind, one per camera (or a {METADATA_FILE})")
    if len(videos) == 1 and not folders:
        resolved = _from_composite_file(videos[0], cameras, grid, tile_px, fps)
        resolved.inputs = {"recording": root}
        return resolved
    entries = sorted(folders or videos, key=lambda p: natural_key(p.stem if p.is_file()
                                                                   else p.name))
    if not entries:
        raise InputError(f"{root}: no {METADATA_FILE}, and no per-camera image folders or "
                         f"videos ({', '.join(VIDEO_SUFFIXES)}) in it (expected one "
                         f"<camera>/ folder of frames or one <camera>.<video> per camera)")
    names = [p.stem if p.is_file() else p.name for p in entries]
    if len(set(names)) != len(names):
        raise InputError(f"{root}: two videos for one camera name ({names})")
    if folders and fps is None:
        raise InputError(f"{root}: image folders carry no frame rate; give the trial's fps "
                         f"(trial sheet column 'fps', or fps= / --fps) or a {METADATA_FILE}")
    resolved = _from_mapping(dict(zip(names, entries)), cameras, fps)
    resolved.inputs = {"recording": root}
    return resolved


def _from_recording(root: Path, cameras, tile_px, fps) -> Source:
    meta = read_recording_metadata(root)
    names_all = list(meta["cameras"])
    picked = _pick(names_all, cameras, str(root / "recording.yaml"))
    names = [names_all[k] for k in picked]
    fps = meta["fps"] if fps is None else float(fps)
    if meta["layout"] == "composite":
        video = root / meta["composite"]["file"]
        views = _composite(video, names, picked, meta["composite"]["grid"],
                           tile_px if tile_px is not None else meta["view_size_px"], fps)
        return Source("composite", names, [views], fps, views.tile_size, {"recording": root})
    streams = [StreamViews(ImageFolderStream(root / name, fps=fps), [v], None, None, None)
               for v, name in enumerate(names)]
    return _check_views(Source("images", names, streams, fps, None, {"recording": root}))


def _from_mapping(mapping: Mapping, cameras, fps) -> Source:
    names_all = [str(k) for k in mapping]
    picked = _pick(names_all, cameras, "source mapping")
    names = [names_all[k] for k in picked]
    paths = [Path(os.fspath(mapping[list(mapping)[k]])) for k in picked]
    for name, path in zip(names, paths):
        if not path.exists():
            raise InputError(f"{path}: source of camera {name!r} not found")
    kinds = {"images" if p.is_dir() else "videos" for p in paths}
    if len(kinds) > 1:
        raise InputError("source mapping: mixes image folders and video files; give one kind")
    streams = [StreamViews(open_stream(p, fps=fps), [v], None, None, None)
               for v, p in enumerate(paths)]
    rates = {s.stream.fps for s in streams}
    if max(rates) - min(rates) > 1e-6 * max(rates):
        detail = ", ".join(f"{n}: {s.stream.fps:g}" for n, s in zip(names, streams))
        raise InputError(f"source mapping: the views have different frame rates ({detail}); "
                         f"pass fps= to override")
    return _check_views(Source(kinds.pop(), names, streams, streams[0].stream.fps, None,
                               dict(zip(names, paths))))


def _check_views(source: Source) -> Source:
    sizes = [s.stream.size for s in source.streams]
    if len(set(sizes)) > 1:
        detail = ", ".join(f"{n}: {w} x {h}" for n, (w, h) in zip(source.names, sizes))
        raise InputError(f"views have different sizes ({detail}); frames.h5 needs one size")
    for s in source.streams:
        s.tile_size = s.stream.size
    source.view_size = sizes[0]
    return source
