"""Temporal synchronisation of camera streams from a light-toggle event.

The authors toggled the light before recording and checked synchrony by eye. The
toggle is a step in every view's frame-mean brightness; the frame at which it
happens in each stream gives that stream's lag relative to a reference view.
Pure array code: brightness traces in, event frames and offsets out.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger("vessel4d")

POLARITIES = ("rising", "falling", "either")

#: Fewest frame differences outside the step from which the noise is estimated.
MIN_NOISE_DIFFS = 6


class SyncError(ValueError):
    """No light event could be found with confidence in a brightness trace."""


@dataclass(frozen=True)
class LightEvent:
    """A detected brightness step.

    Attributes
    ----------
    frame : int
        First frame at or past the midpoint between the levels before and after
        the step: the first "new light" frame.
    step : float
        Signed level change (after - before), brightness units ([0, 1]).
    noise : float
        Robust standard deviation of the frame-to-frame brightness differences
        away from the step (floored at ``noise_floor``).
    snr : float
        ``|step| / noise``.
    """

    frame: int
    step: float
    noise: float
    snr: float


def frame_brightness(image: np.ndarray) -> float:
    """Mean brightness of an RGB uint8 (H, W, 3) image in [0, 1] (mean over pixels and channels)."""
    return float(np.mean(image, dtype=np.float64) / 255.0)


def _medians(b: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Median of up to ``k`` frames before and from each index 1..n-1."""
    n = len(b)
    before = np.array([np.median(b[max(0, i - k):i]) for i in range(1, n)])
    after = np.array([np.median(b[i:min(n, i + k)]) for i in range(1, n)])
    return before, after


def detect_light_event(brightness, *, polarity: str = "either", window_frames: int = 3,
                       min_snr: float = 10.0, relative_to_largest: float = 0.5,
                       noise_floor: float = 2e-5) -> LightEvent:
    """Find the light-toggle step in one view's brightness trace.

    Every index ``i`` scores the step ``median(b[i:i+k]) - median(b[i-k:i])``
    (``k = window_frames``; medians make a single odd frame harmless). Steps whose
    size is at least ``relative_to_largest`` of the largest one (of the wanted
    polarity) and ``min_snr`` times the noise are candidates; the event is the
    *first* candidate run, so an on-off-on toggle gives its first switch in every
    view. Within the run the strongest score locates the step and the event frame
    is refined to the first frame whose brightness is past the midpoint of the two
    levels (a switch during an exposure spreads the step over two frames).

    The noise is ``1.4826 * MAD`` of the frame differences outside the strong
    steps (floored at ``noise_floor``; at least :data:`MIN_NOISE_DIFFS` of them are
    needed): slow lighting drift and sensor noise raise it, the step itself does not.

    Parameters
    ----------
    brightness : array_like, shape (n,)
        Frame-mean brightness in [0, 1]; trailing NaN (past the stream's end) is
        ignored.
    polarity : {"either", "rising", "falling"}
        Light switched on, off, or whichever comes first.
    window_frames : int
        Frames on each side of a candidate step whose median gives the levels.
    min_snr : float
        Step over noise below which the event is not trusted.
    relative_to_largest : float
        Fraction of the largest step a step must reach to be a candidate.
    noise_floor : float
        Smallest noise assumed (brightness units; 2e-5 is 0.005 grey levels, below
        any real sensor), so that a noise-free synthetic trace has a finite SNR.

    Returns
    -------
    LightEvent

    Raises
    ------
    SyncError
        Fewer than two frames, too few frames away from the step to estimate the
        noise, or no step reaches ``min_snr``.
    """
    if polarity not in POLARITIES:
        raise ValueError(f"polarity must be one of {POLARITIES}, got {polarity!r}")
    b = np.asarray(brightness, dtype=np.float64).reshape(-1)
    finite = np.isfinite(b)
    n = int(np.argmin(finite)) if not finite.all() else len(b)
    b = b[:n]
    if n < 2:
        raise SyncError(f"brightness trace has {n} frame(s); need at least 2 to find a step")
    k = max(1, int(window_frames))
    before, after = _medians(b, k)
    score = after - before                    # score[i - 1] is the step into frame i
    signed = {"rising": score, "falling": -score, "either": np.abs(score)}[polarity]
    largest = float(signed.max())
    diffs = np.diff(b)
    strong = signed >= relative_to_largest * largest if largest > 0 else np.zeros_like(signed, bool)
    # Noise from the differences outside the strong steps: score[s] and diffs[s] both
    # describe the change into frame s + 1, and every difference that carries part of a
    # step lies inside its strong run (the medians span k frames).
    rest = diffs[~strong]
    if rest.size < MIN_NOISE_DIFFS:
        raise SyncError(f"only {rest.size} frame differences away from the largest steps "
                        f"(need {MIN_NOISE_DIFFS}) to estimate the noise over {n} frames")
    noise = max(float(1.4826 * np.median(np.abs(rest - np.median(rest)))), float(noise_floor))
    candidate = strong & (signed >= min_snr * noise)
    if not candidate.any():
        raise SyncError(f"no {polarity} brightness step reaches {min_snr:g} x the noise "
                        f"(largest step {largest:.3g}, noise {noise:.3g} over {n} frames)")
    first = int(np.argmax(candidate))
    tail = candidate[first:]
    end = first + int(np.argmin(tail)) if not tail.all() else len(candidate)
    peak = first + int(np.argmax(signed[first:end]))
    i = peak + 1                                # frame index of the step
    pre, post = before[peak], after[peak]
    mid = 0.5 * (pre + post)
    lo, hi = max(1, i - k + 1), min(n, i + k)
    past = (b[lo:hi] >= mid) if post > pre else (b[lo:hi] <= mid)
    frame = lo + int(np.argmax(past)) if past.any() else i
    step = float(post - pre)
    return LightEvent(frame=frame, step=step, noise=noise, snr=abs(step) / noise)


def sync_offsets(event_frames, *, reference: int = 0) -> np.ndarray:
    """Per-view lag in frames relative to the reference view.

    Parameters
    ----------
    event_frames : array_like of int, shape (views,)
        Source frame of the light event in each view.
    reference : int
        Index of the reference view.

    Returns
    -------
    offsets : ndarray of int64, shape (views,)
        ``event_frames - event_frames[reference]``: view ``v``'s source frame
        ``r + offsets[v]`` shows the instant of the reference's frame ``r``.
    """
    events = np.asarray(event_frames, dtype=np.int64).reshape(-1)
    if not 0 <= reference < len(events):
        raise ValueError(f"reference view {reference} out of range for {len(events)} views")
    return events - events[reference]


def detect_offsets(traces, names, *, reference: int = 0, on_failure: str = "error",
                   **detector) -> tuple[np.ndarray, np.ndarray]:
    """Detect the light event in every view and return (event_frames, offsets).

    Parameters
    ----------
    traces : array_like, shape (views, frames)
        Brightness traces (NaN past a view's end).
    names : sequence of str
        Camera names, for messages.
    reference : int
        Reference view index.
    on_failure : {"error", "zero"}
        A view without a confident event raises :class:`SyncError` naming it, or
        (``"zero"``) logs a warning and gets offset 0 (event frame -1).
    **detector
        Keyword arguments of :func:`detect_light_event`.

    Returns
    -------
    event_frames : ndarray of int64, shape (views,)
        -1 where the event was not found (``on_failure="zero"`` only).
    offsets : ndarray of int64, shape (views,)
    """
    if on_failure not in ("error", "zero"):
        raise ValueError(f"on_failure must be 'error' or 'zero', got {on_failure!r}")
    traces = np.asarray(traces, dtype=np.float64)
    events = np.full(len(traces), -1, dtype=np.int64)
    for v, trace in enumerate(traces):
        try:
            event = detect_light_event(trace, **detector)
        except SyncError as exc:
            if on_failure == "error":
                raise SyncError(f"camera {names[v]!r}: light event not found with confidence: "
                                f"{exc}") from None
            log.warning("camera %s: light event not found (%s); using offset 0", names[v], exc)
            continue
        events[v] = event.frame
        log.info("camera %s: light event at source frame %d (step %+.4f, SNR %.0f)",
                 names[v], event.frame, event.step, event.snr)
    if events[reference] < 0:
        raise SyncError(f"reference camera {names[reference]!r}: light event not found; "
                        f"no view can be aligned to it")
    offsets = np.where(events >= 0, events - events[reference], 0)
    return events, offsets.astype(np.int64)
