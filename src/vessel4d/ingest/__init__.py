"""Ingest: decode camera streams, synchronise them on the light toggle, trim and downsample.

The stage function is :func:`ingest_recording` (writes ``frames.h5``); the array
functions behind it are :func:`detect_light_event`, :func:`sync_offsets`,
:func:`detect_offsets` and :func:`select_frames`.
"""

from vessel4d.lazy import lazy_exports

# Loaded on first access, so that importing one submodule does not load them all.
_LAZY_EXPORTS = {
    "FrameSelection": "vessel4d.ingest.select",
    "LightEvent": "vessel4d.ingest.sync",
    "SyncError": "vessel4d.ingest.sync",
    "detect_light_event": "vessel4d.ingest.sync",
    "detect_offsets": "vessel4d.ingest.sync",
    "frame_brightness": "vessel4d.ingest.sync",
    "ingest_recording": "vessel4d.ingest.stage",
    "select_frames": "vessel4d.ingest.select",
    "stride_for_target": "vessel4d.ingest.select",
    "sync_offsets": "vessel4d.ingest.sync",
    "time_to_frame": "vessel4d.ingest.select",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY_EXPORTS)
__all__ = sorted(_LAZY_EXPORTS)
