"""The ingest stage: decode, synchronise, trim, downsample and store ``frames.h5``.

Two passes over the source. Pass 1 decodes the sync search window of every stream
for the frame-mean brightness traces and counts the frames; the light event then
gives each view's offset and :func:`~vessel4d.ingest.select.select_frames` the
stored frames. Pass 2 decodes again and streams exactly those frames into the
artifact, one frame at a time.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vessel4d.errors import InputError
from vessel4d.ingest.select import select_frames, time_to_frame
from vessel4d.ingest.sources import resolve_source
from vessel4d.ingest.sync import POLARITIES, SyncError, detect_offsets, frame_brightness
from vessel4d.io import ArtifactWriter

log = logging.getLogger("vessel4d")


def _scan(source, window: int | None, sync: bool, progress: bool):
    """Pass 1: frame counts per view and brightness traces over the window."""
    counts = np.zeros(len(source.names), dtype=np.int64)
    traces: list[list[float]] = [[] for _ in source.names]
    for sv in source.streams:
        label = ",".join(source.names[v] for v in sv.views)
        n_decoded = 0
        if sync:
            frames = sv.stream.frames(limit=window)
            for frame in tqdm(frames, desc=f"ingest scan {label}", disable=not progress,
                              unit="frame", leave=False):
                for v, view in zip(sv.views, sv.split(frame)):
                    traces[v].append(frame_brightness(view))
                n_decoded += 1
        n = n_decoded if (sync and window is None) else sv.stream.count()
        counts[sv.views] = n
    if not sync:
        return counts, None
    length = max(len(t) for t in traces)
    brightness = np.full((len(traces), length), np.nan, dtype=np.float32)
    for v, trace in enumerate(traces):
        brightness[v, :len(trace)] = trace
    return counts, brightness


def _extract(writer, source, selection, progress: bool) -> None:
    """Pass 2: write every selected frame of every view into ``images``."""
    needed_total = selection.source_frames.size
    written = 0
    for sv in source.streams:
        wanted: dict[int, list[tuple[int, int, int]]] = {}
        for slot, v in enumerate(sv.views):
            for t, i in enumerate(selection.source_frames[v]):
                wanted.setdefault(int(i), []).append((slot, v, t))
        last = max(wanted)
        label = ",".join(source.names[v] for v in sv.views)
        frames = sv.stream.frames(limit=last + 1)
        for i, frame in enumerate(tqdm(frames, total=last + 1, desc=f"ingest {label}",
                                       disable=not progress, unit="frame", leave=False)):
            if i not in wanted:
                continue
            views = sv.split(frame)
            for slot, v, t in wanted[i]:
                writer["images"][v, t] = views[slot]
                written += 1
    if written != needed_total:
        raise InputError(f"{source.label}: the second decoding pass gave {written} of "
                         f"{needed_total} frames (the stream changed or decodes unevenly)")


def ingest_recording(source, out, *, cameras=None, layout=None, grid=(3, 3), tile_px=None,
                     fps=None, start_s=0.0, end_s=None, stride=None, target_frames=None,
                     target_total_frames=None, sync=True, sync_window_s=None,
                     reference_camera=None, sync_polarity="either", sync_min_snr=10.0,
                     sync_failure="error", progress=True) -> Path:
    """Decode, synchronise, trim and downsample a multi-camera recording into ``frames.h5``.

    Parameters
    ----------
    source : path-like or mapping
        A recording folder with ``recording.yaml`` (layout read from it); a folder
        without one, of one image folder or one video per camera (names from the
        folder or file names, natural order) or of a single composite video; a
        composite video file; or a mapping camera name -> video file or image folder.
    out : path-like
        Destination ``frames.h5`` (written atomically; nothing is left on error).
    cameras : sequence of str, optional
        Composite video: names of the tiles, row-major (default ``cam1 .. camN`` for
        the N grid cells; fewer names take the first cells). Recording folder or
        mapping: the cameras to keep, in this order (default all, in source order).
    layout : {"composite", "videos", "images"}, optional
        Expected source layout; an error if the source is another kind.
    grid : (int, int)
        Rows and columns of a composite video (paper: 3 x 3).
    tile_px : int or (int, int), optional
        Tile width (and height) in px of a composite (paper: 1360); default: the
        video size divided by the grid. Must tile the video exactly.
    fps : float, optional
        Source frame rate (Hz) overriding the video header or ``recording.yaml``;
        required for image folders without ``recording.yaml``.
    start_s, end_s : float
        Trim: keep reference-clock times ``start_s <= t < end_s`` (s); ``end_s=None``
        keeps to the end of the common range.
    stride : int, optional
        Keep every ``stride``-th source frame.
    target_frames : int, optional
        Frames per view to keep at most, reached with the smallest integer stride.
    target_total_frames : int, optional
        Frames over all views at most (paper: ~1000 total over nine views):
        ``target_frames = target_total_frames // views``. Only one of ``stride``,
        ``target_frames`` and ``target_total_frames`` may be given.
    sync : bool
        Detect the light-toggle event and align the views (False: offsets 0).
    sync_window_s : float, optional
        Search the event in the first ``sync_window_s`` seconds of every view's
        stream (each on its own clock); default: the whole stream.
    reference_camera : str, optional
        Camera whose clock the trim times and ``time_s`` refer to (default: the
        first camera).
    sync_polarity : {"either", "rising", "falling"}
        Which brightness step is the event (:func:`~vessel4d.ingest.sync.detect_light_event`).
    sync_min_snr : float
        Step over noise needed to trust an event.
    sync_failure : {"error", "zero"}
        A view whose event is not found: error naming the camera, or a warning and
        offset 0.
    progress : bool
        Show tqdm progress bars.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    InputError
        Bad input (missing file, tile size not dividing the video, unknown camera,
        zero frames after trimming, exclusive options combined, no confident event).
    """
    out = Path(out)
    given = [name for name, value in (("stride", stride), ("target_frames", target_frames),
                                      ("target_total_frames", target_total_frames))
             if value is not None]
    if len(given) > 1:
        raise InputError(f"ingest options: {' and '.join(given)} are exclusive; give one")
    for name, value in (("stride", stride), ("target_frames", target_frames),
                        ("target_total_frames", target_total_frames)):
        if value is not None and (isinstance(value, bool) or int(value) != value or value < 1):
            raise InputError(f"ingest options: {name} must be a positive integer, got {value!r}")
    if sync_failure not in ("error", "zero"):
        raise InputError(f"ingest options: sync_failure must be 'error' or 'zero', "
                         f"got {sync_failure!r}")
    if sync_polarity not in POLARITIES:
        raise InputError(f"ingest options: sync_polarity must be one of {POLARITIES}, "
                         f"got {sync_polarity!r}")
    if sync_window_s is not None and not sync_window_s > 0:
        raise InputError(f"ingest options: sync_window_s must be > 0 s, got {sync_window_s!r}")

    src = resolve_source(source, cameras=cameras, layout=layout, grid=grid, tile_px=tile_px,
                         fps=fps)
    names = src.names
    if reference_camera is None:
        ref = 0
    elif str(reference_camera) in names:
        ref = names.index(str(reference_camera))
    else:
        raise InputError(f"reference_camera: {reference_camera!r} is not one of {names}")
    if target_total_frames is not None:
        target_frames = int(target_total_frames) // len(names)
        if target_frames < 1:
            raise InputError(f"target_total_frames: {target_total_frames} is fewer than one "
                             f"frame for each of the {len(names)} views")

    window = None if sync_window_s is None else max(2, time_to_frame(sync_window_s, src.fps))
    counts, brightness = _scan(src, window, bool(sync), progress)
    if (counts == 0).any():
        empty = [n for n, c in zip(names, counts) if c == 0]
        raise InputError(f"{src.label}: no frame decoded for cameras {empty}")
    if sync:
        try:
            events, offsets = detect_offsets(brightness, names, reference=ref,
                                             on_failure=sync_failure, polarity=sync_polarity,
                                             min_snr=sync_min_snr)
        except SyncError as exc:
            raise InputError(f"{src.label}: sync: {exc}; to skip sync (views taken as "
                             f"simultaneous), set ingest: sync: false in the config (vessel4d "
                             f"ingest --no-sync, sync=False); sync_failure='zero' aligns only "
                             f"such views with offset 0") from None
        log.info("sync offsets (frames, vs %s): %s", names[ref],
                 dict(zip(names, offsets.tolist())))
    else:
        events = np.full(len(names), -1, dtype=np.int64)
        offsets = np.zeros(len(names), dtype=np.int64)
    try:
        selection = select_frames(counts, offsets, src.fps, start_s=float(start_s),
                                  end_s=None if end_s is None else float(end_s), stride=stride,
                                  target_frames=target_frames)
    except ValueError as exc:
        raise InputError(f"{src.label}: start_s/end_s/stride: {exc}") from None

    w, h = src.view_size
    n_frames = len(selection.reference_frames)
    data = {
        "time_s": selection.time_s,
        "view_names": names,
        "source_frame": selection.source_frames,
        "sync/offset_frames": offsets,
        "sync/event_frame": events,
    }
    if brightness is not None:
        data["sync/brightness"] = brightness
    params = {
        "cameras": names, "layout": src.layout, "grid": [int(g) for g in grid],
        "tile_px": [int(v) for v in src.view_size], "fps": fps, "start_s": float(start_s),
        "end_s": end_s, "stride": stride, "target_frames": target_frames,
        "target_total_frames": target_total_frames, "applied_stride": selection.stride,
        "sync": bool(sync), "sync_window_s": sync_window_s, "reference_camera": names[ref],
        "sync_polarity": sync_polarity, "sync_min_snr": float(sync_min_snr),
        "sync_failure": sync_failure,
    }
    synced = bool(sync) and bool((events >= 0).all())
    with ArtifactWriter(out, "frames", data=data,
                        streamed={"images": (len(names), n_frames, h, w, 3)},
                        params=params, inputs={k: os.fspath(v) for k, v in src.inputs.items()},
                        attrs={"source_layout": src.layout, "fps": selection.fps,
                               "source_fps": float(src.fps), "synced": synced}) as writer:
        _extract(writer, src, selection, progress)
    log.info("wrote %s: %d views x %d frames of %d x %d px at %g fps (stride %d)", out,
             len(names), n_frames, w, h, selection.fps, selection.stride)
    return out
