"""Front-of-pipeline checks (calibration, masks, views) on hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vessel4d.validation import front


def _camera(center, rotation):
    R = rotation.as_matrix()
    return R, -R @ np.asarray(center, float)


def test_camera_errors_hand_derived():
    K_true = np.array([[[1000.0, 0, 320], [0, 1000.0, 240], [0, 0, 1]]])
    K = K_true.copy()
    K[0, 0, 0] = 1010.0          # 1 % focal error
    K[0, :2, 2] += [3.0, 4.0]    # 5 px principal point error
    R_true, t_true = _camera([0, 0, -250], Rotation.identity())
    rot = Rotation.from_rotvec([0, 0, np.radians(2.0)])
    R, t = _camera([0.3, 0.4, -250], rot)   # centre moved by 0.5 mm, rotated 2 degrees
    err = front.camera_errors(K, R[None], t[None], K_true, R_true[None], t_true[None])
    assert err["fx_rel_error"][0] == pytest.approx(0.01)
    assert err["fy_rel_error"][0] == pytest.approx(0.0)
    assert err["principal_point_error_px"][0] == pytest.approx(5.0)
    assert err["center_error_mm"][0] == pytest.approx(0.5)
    assert err["rotation_error_deg"][0] == pytest.approx(2.0)


def test_mask_iou_counts():
    a = np.zeros((2, 4, 4), bool)
    b = np.zeros((2, 4, 4), bool)
    a[0, :2] = True            # 8 px
    b[0, 1:3] = True           # 8 px, 4 shared -> 4 / 12
    iou = front.mask_iou(a, b)
    np.testing.assert_allclose(iou, [1 / 3, 1.0])   # empty vs empty counts as agreement
    with pytest.raises(ValueError):
        front.mask_iou(a, b[:, :3])


def test_points_on_mask_rounds_to_pixel_centres_and_rejects_behind():
    K = np.array([[100.0, 0, 5], [0, 100.0, 5], [0, 0, 1]])
    R, t = np.eye(3), np.zeros(3)
    mask = np.zeros((11, 11), bool)
    mask[5, 7] = True
    # (0.02, 0, 1) -> u = 7.0, v = 5; (0.0249, 0, 1) -> 7.49 rounds to 7; behind: z < 0.
    points = np.array([[0.02, 0, 1], [0.0249, 0, 1], [0.0251, 0, 1], [-0.02, 0, -1],
                       [1.0, 0, 1]])
    assert front.points_on_mask(points, K, R, t, mask) == pytest.approx(2 / 5)


def test_points_on_mask_tolerance_accepts_the_neighbouring_pixel():
    K = np.array([[100.0, 0, 5], [0, 100.0, 5], [0, 0, 1]])
    mask = np.zeros((11, 11), bool)
    mask[5, 7] = True
    points = np.array([[0.03, 0, 1], [0.04, 0, 1]])   # u = 8 (1 px off), u = 9 (2 px off)
    assert front.points_on_mask(points, K, np.eye(3), np.zeros(3), mask) == 0.0
    assert front.points_on_mask(points, K, np.eye(3), np.zeros(3), mask,
                                tolerance_px=1) == pytest.approx(0.5)
