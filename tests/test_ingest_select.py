"""Trimming, alignment range and downsampling index math against hand-derived cases."""

from __future__ import annotations

import numpy as np
import pytest

from vessel4d.ingest import select_frames, stride_for_target, time_to_frame


def test_time_to_frame_rounds_up_but_tolerates_float_error():
    assert time_to_frame(0.15, 20.0) == 3          # 0.15 * 20 = 2.9999999999999996
    assert time_to_frame(0.16, 20.0) == 4          # 3.2 -> first frame after is 4
    assert time_to_frame(1.0, 29.97) == 30         # 29.97 -> frame 30 at 1.001 s
    assert time_to_frame(0.0, 20.0) == 0


def test_trim_and_stride():
    sel = select_frames([40, 40], [0, 0], 20.0, start_s=0.25, end_s=1.0, stride=4)
    # frames 5 .. 19 (0.25 <= r / 20 < 1.0), every 4th from the first
    np.testing.assert_array_equal(sel.reference_frames, [5, 9, 13, 17])
    np.testing.assert_allclose(sel.time_s, [0.0, 0.2, 0.4, 0.6])
    assert sel.stride == 4 and sel.fps == 5.0 and sel.trim_start_frame == 5


def test_ntsc_rate_trim():
    sel = select_frames([100], [0], 29.97, start_s=1.0, end_s=2.0)
    # ceil(29.97) = 30 .. ceil(59.94) - 1 = 59
    np.testing.assert_array_equal(sel.reference_frames[[0, -1]], [30, 59])
    assert len(sel.reference_frames) == 30
    np.testing.assert_allclose(sel.time_s[:3], [0, 1 / 29.97, 2 / 29.97])


def test_offsets_shrink_the_common_range():
    # view 1 lags by 2 (its frame r + 2 is the reference's r), view 2 leads by 1
    sel = select_frames([100, 100, 100], [0, 2, -1], 20.0)
    # r >= 1 (view 2 needs r - 1 >= 0); r < min(100, 98, 101) = 98
    np.testing.assert_array_equal(sel.reference_frames[[0, -1]], [1, 97])
    assert len(sel.reference_frames) == 97
    np.testing.assert_array_equal(sel.source_frames[:, 0], [1, 3, 0])
    np.testing.assert_array_equal(sel.source_frames[:, -1], [97, 99, 96])
    assert sel.time_s[0] == pytest.approx(0.05)   # seconds since the trim start (frame 0)


def test_lagging_view_running_out_shortens_the_end():
    sel = select_frames([10, 10], [0, 3], 10.0, start_s=0.3)
    np.testing.assert_array_equal(sel.reference_frames, [3, 4, 5, 6])
    np.testing.assert_array_equal(sel.source_frames[1], [6, 7, 8, 9])


@pytest.mark.parametrize("n, target, stride, kept", [
    (500, 111, 5, 100),   # the paper: ~25 s at 20 fps, ~1000 frames / 9 views
    (15, 20, 1, 15),
    (100, 100, 1, 100),
    (101, 100, 2, 51),
    (12, 5, 3, 4),
])
def test_target_frames_is_an_upper_bound_with_the_smallest_stride(n, target, stride, kept):
    assert stride_for_target(n, target) == stride
    sel = select_frames([n], [0], 20.0, target_frames=target)
    assert sel.stride == stride and len(sel.reference_frames) == kept <= target
    assert sel.fps == pytest.approx(20.0 / stride)


def test_bad_arguments():
    with pytest.raises(ValueError, match="either stride or target_frames"):
        select_frames([10], [0], 20.0, stride=2, target_frames=3)
    with pytest.raises(ValueError, match="no frame left"):
        select_frames([10], [0], 20.0, start_s=1.0)
    with pytest.raises(ValueError, match="after start_s"):
        select_frames([10], [0], 20.0, start_s=0.2, end_s=0.1)
    with pytest.raises(ValueError, match="stride"):
        select_frames([10], [0], 20.0, stride=0)
    with pytest.raises(ValueError, match="no frame left"):
        select_frames([10, 10], [0, 10], 20.0)
