"""Light-event detection and offsets on hand-made brightness traces."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from vessel4d.ingest import (SyncError, detect_light_event, detect_offsets, frame_brightness,
                             sync_offsets)


def _step_trace(n=100, at=37, low=0.2, high=0.3, noise=0.002, seed=0):
    rng = np.random.default_rng(seed)
    trace = np.where(np.arange(n) >= at, high, low) + rng.normal(0, noise, n)
    return trace


def test_noisy_step_is_found_exactly():
    event = detect_light_event(_step_trace())
    assert event.frame == 37
    assert event.step == pytest.approx(0.1, abs=0.004)
    # the robust noise of the differences of N(0, s) frames is s * sqrt(2)
    assert event.noise == pytest.approx(0.002 * np.sqrt(2), rel=0.25)
    assert event.snr == pytest.approx(abs(event.step) / event.noise)


def test_small_step_far_above_noise_is_found():
    # 20 frame-noise sigmas (14 of the frame differences): a view that sees little of
    # the toggled light, next to a view whose step is 25 times larger
    assert detect_light_event(_step_trace(at=61, high=0.24, seed=3)).frame == 61
    assert detect_light_event(_step_trace(at=61, high=1.2, seed=3)).frame == 61


def test_drift_and_flicker_do_not_move_the_event():
    # uneven/slowly changing lighting: a ramp of 0.3 over the trace (10 x the step)
    # plus a slow flicker, then a 0.03 step at frame 50
    n = np.arange(120)
    trace = 0.2 + 0.0025 * n + 0.004 * np.sin(n / 7.0) + np.where(n >= 50, 0.03, 0.0)
    trace += np.random.default_rng(1).normal(0, 0.0005, len(n))
    assert detect_light_event(trace, polarity="rising").frame == 50


def test_step_spread_over_two_frames_is_the_midpoint_crossing():
    base = [0.0] * 10
    assert detect_light_event(base + [0.4] + [1.0] * 10).frame == 11
    assert detect_light_event(base + [0.6] + [1.0] * 10).frame == 10
    # falling step: first frame at or below the midpoint
    assert detect_light_event([1.0] * 8 + [0.3] + [0.0] * 8).frame == 8


def test_toggle_off_then_on_gives_the_first_switch():
    trace = np.r_[np.full(20, 0.5), np.full(10, 0.05), np.full(30, 0.5)]
    assert detect_light_event(trace).frame == 20              # either: the first one
    assert detect_light_event(trace, polarity="rising").frame == 30
    assert detect_light_event(trace, polarity="falling").frame == 20
    assert detect_light_event(trace).step == pytest.approx(-0.45)


def test_event_next_to_the_start_and_nan_tail():
    trace = np.r_[0.01, np.full(12, 0.4), np.full(5, np.nan)]
    assert detect_light_event(trace).frame == 1


def test_no_confident_event_raises():
    with pytest.raises(SyncError, match="noise"):
        detect_light_event(np.random.default_rng(0).normal(0.3, 0.01, 200))
    with pytest.raises(SyncError):
        detect_light_event(np.full(50, 0.3))
    with pytest.raises(SyncError, match="at least 2"):
        detect_light_event([0.3, np.nan])
    # a clear step, but too few frames to tell it from noise
    with pytest.raises(SyncError, match="to estimate the noise"):
        detect_light_event([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    # a step of 5 noise sigmas is not trusted at the default 10
    with pytest.raises(SyncError):
        detect_light_event(_step_trace(high=0.2 + 5 * 0.002 * np.sqrt(2), seed=5))


def test_sync_offsets_are_event_differences():
    np.testing.assert_array_equal(sync_offsets([5, 7, 4]), [0, 2, -1])
    np.testing.assert_array_equal(sync_offsets([5, 7, 4], reference=1), [-2, 0, -3])


def test_detect_offsets_names_the_failing_camera(caplog):
    traces = np.stack([_step_trace(at=30), _step_trace(at=33, seed=1),
                       np.random.default_rng(2).normal(0.3, 0.002, 100)])
    with pytest.raises(SyncError, match="camera 'c'"):
        detect_offsets(traces, ["a", "b", "c"])
    with caplog.at_level(logging.WARNING, logger="vessel4d"):
        events, offsets = detect_offsets(traces, ["a", "b", "c"], on_failure="zero")
    np.testing.assert_array_equal(events, [30, 33, -1])
    np.testing.assert_array_equal(offsets, [0, 3, 0])
    assert "camera c" in caplog.text
    with pytest.raises(SyncError, match="reference camera 'c'"):
        detect_offsets(traces, ["a", "b", "c"], reference=2, on_failure="zero")


def test_frame_brightness_is_the_mean_over_pixels_and_channels():
    image = np.zeros((4, 5, 3), dtype=np.uint8)
    image[:2, :, 0] = 255          # 10 of 60 values at 255
    assert frame_brightness(image) == pytest.approx(10 / 60)
