"""Ingest: decode camera streams, synchronise them on the light toggle, trim and downsample.

The stage function is :func:`ingest_recording` (writes ``frames.h5``); the array
functions behind it are :func:`detect_light_event`, :func:`sync_offsets`,
:func:`detect_offsets` and :func:`select_frames`.
"""

from vessel4d.ingest.select import FrameSelection, select_frames, stride_for_target, time_to_frame
from vessel4d.ingest.stage import ingest_recording
from vessel4d.ingest.sync import (
    LightEvent,
    SyncError,
    detect_light_event,
    detect_offsets,
    frame_brightness,
    sync_offsets,
)

__all__ = [
    "FrameSelection",
    "LightEvent",
    "SyncError",
    "detect_light_event",
    "detect_offsets",
    "frame_brightness",
    "ingest_recording",
    "select_frames",
    "stride_for_target",
    "sync_offsets",
    "time_to_frame",
]
