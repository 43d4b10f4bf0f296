"""Which source frames to keep: trimming, alignment range and temporal downsampling.

Pure index arithmetic on the reference view's timeline (frame ``r`` at ``r / fps``
seconds); the ingest stage maps each kept reference frame ``r`` to view ``v``'s
source frame ``r + offset[v]``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

log = logging.getLogger("vessel4d")

# Tolerance (in frames) for times that land on a frame boundary up to float error,
# e.g. 0.15 s * 20 Hz = 2.9999999999999996.
_FRAME_EPS = 1e-6


@dataclass(frozen=True)
class FrameSelection:
    """Kept frames on the reference timeline.

    Attributes
    ----------
    reference_frames : ndarray of int64, shape (T,)
        Reference-view source frames kept, increasing.
    source_frames : ndarray of int64, shape (views, T)
        ``reference_frames + offsets[:, None]``: the source frame of every view.
    time_s : ndarray of float64, shape (T,)
        Seconds since the trim start on the reference clock,
        ``(reference_frames - trim_start_frame) / source_fps``.
    stride : int
        Source frames per stored frame.
    fps : float
        ``source_fps / stride``.
    trim_start_frame : int
        Reference frame of the trim start (``ceil(start_s * source_fps)``).
    """

    reference_frames: np.ndarray
    source_frames: np.ndarray
    time_s: np.ndarray
    stride: int
    fps: float
    trim_start_frame: int


def time_to_frame(seconds: float, fps: float) -> int:
    """First frame index whose time ``i / fps`` is at or after ``seconds``."""
    return int(math.ceil(seconds * fps - _FRAME_EPS))


def stride_for_target(n_frames: int, target: int) -> int:
    """Smallest integer stride that keeps at most ``target`` of ``n_frames`` frames.

    ``ceil(n / stride) <= target``; ``n <= target`` gives stride 1 (all frames).
    """
    if target < 1:
        raise ValueError(f"target must be >= 1, got {target}")
    return max(1, math.ceil(n_frames / target))


def select_frames(n_source_frames, offsets, source_fps: float, *, start_s: float = 0.0,
                  end_s: float | None = None, stride: int | None = None,
                  target_frames: int | None = None) -> FrameSelection:
    """Trim, align and downsample the reference timeline.

    The trim keeps reference frames ``r`` with ``start_s <= r / fps < end_s``
    (half-open; ``end_s=None``: to the end). Frames where some view has no source
    frame (``r + offset[v]`` outside ``0 .. n_v - 1``) are dropped, shortening the
    common range (logged). Downsampling keeps every ``stride``-th frame from the
    first kept one; ``target_frames`` picks the smallest stride that keeps at most
    that many frames.

    Parameters
    ----------
    n_source_frames : array_like of int, shape (views,)
        Decoded frames per view.
    offsets : array_like of int, shape (views,)
        Lag of each view behind the reference (0 for the reference).
    source_fps : float
        Frame rate of the source (Hz).
    start_s, end_s : float
        Trim times (s) on the reference clock.
    stride : int, optional
    target_frames : int, optional
        Frames per view to aim for (an upper bound); exclusive with ``stride``.

    Returns
    -------
    FrameSelection

    Raises
    ------
    ValueError
        Bad arguments, or no frame left after trimming and alignment.
    """
    counts = np.asarray(n_source_frames, dtype=np.int64).reshape(-1)
    offsets = np.asarray(offsets, dtype=np.int64).reshape(-1)
    if counts.shape != offsets.shape:
        raise ValueError(f"{len(counts)} frame counts but {len(offsets)} offsets")
    if not source_fps > 0:
        raise ValueError(f"source_fps must be > 0, got {source_fps}")
    if stride is not None and target_frames is not None:
        raise ValueError("give either stride or target_frames, not both")
    if stride is not None and int(stride) < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if start_s < 0:
        raise ValueError(f"start_s must be >= 0, got {start_s}")
    if end_s is not None and end_s <= start_s:
        raise ValueError(f"end_s ({end_s}) must be after start_s ({start_s})")
    trim_start = time_to_frame(start_s, source_fps)
    trim_end = (int(counts.max() - offsets.min()) if end_s is None
                else time_to_frame(end_s, source_fps))
    valid_lo = int(max(0, (-offsets).max()))
    valid_hi = int((counts - offsets).min())
    lo, hi = max(trim_start, valid_lo), min(trim_end, valid_hi)
    if lo > trim_start:
        log.info("aligned range starts %d frame(s) after the trim start: a view starts later",
                 lo - trim_start)
    natural_end = trim_end if end_s is not None else int(counts[offsets == 0].max())
    if hi < natural_end:
        log.info("aligned range shortened to end at reference frame %d (a view ends earlier)", hi)
    n = hi - lo
    if n <= 0:
        raise ValueError(f"no frame left: trim [{start_s}, {end_s}) s is reference frames "
                         f"{trim_start}..{trim_end - 1}, the views are aligned over "
                         f"{valid_lo}..{valid_hi - 1}")
    step = int(stride) if stride is not None else (
        stride_for_target(n, int(target_frames)) if target_frames is not None else 1)
    reference = np.arange(lo, hi, step, dtype=np.int64)
    return FrameSelection(
        reference_frames=reference,
        source_frames=reference[None, :] + offsets[:, None],
        time_s=(reference - trim_start) / float(source_fps),
        stride=step,
        fps=float(source_fps) / step,
        trim_start_frame=trim_start,
    )
