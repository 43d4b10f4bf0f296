"""Multi-camera chessboard calibration against the synthetic paper rig's analytic truth."""

from __future__ import annotations

import csv
import logging

import cv2
import imageio.v3 as iio
import numpy as np
import pytest

from vessel4d.calibrate import (
    ORDERS,
    Board,
    apply_order,
    calibrate_cameras,
    calibrate_folder,
    calibrate_session,
    calibrate_views,
    colour_candidates,
    detect_corners,
    planarity_residual,
    refine_calibration,
    resolve_order,
    rms_per_camera,
)
from vessel4d.calibrate.report import calibration_figures
from vessel4d.calibrate.solve import Calibration
from vessel4d.errors import InputError
from vessel4d.io import read_artifact
from vessel4d.io.stills import read_stills
from vessel4d.synthetic import cameras, render

MARKER_RGB = (0.15, 0.35, 1.0)
MARKER_XY = (-34.975, -27.23125)
MARKER = (MARKER_RGB, MARKER_XY, 3.0)


def true_order(grid, uv_true):
    """The order that maps a detected grid onto the analytic corners (independent check)."""
    uv = np.asarray(uv_true).reshape(grid.shape)
    errs = {o: np.abs(apply_order(grid, o) - uv).max() for o in ORDERS}
    best = min(errs, key=errs.get)
    assert errs[best] < 1.0, errs
    return best


def true_orders(rig, views):
    corners = render.board_inner_corners()
    out = {}
    for c, name in enumerate(rig.names):
        det = detect_corners(views[name][0])
        out[name] = true_order(det.grid, cameras.project(rig, c, corners)[0])
    return out


@pytest.fixture(scope="session")
def paper_full():
    rig = cameras.paper_rig(scale=1.0)
    views = {name: [render.render_chessboard(rig, c, marker=MARKER)]
             for c, name in enumerate(rig.names)}
    return rig, views, true_orders(rig, views)


@pytest.fixture(scope="session")
def marker_result(paper_full):
    _, views, _ = paper_full
    return calibrate_views(views, board=Board(marker="blue"), progress=False)


def assert_matches_truth(result, rig, *, k_tol=0.01, pp_px=None, centre_mm=0.5, rms_px=0.3):
    K = result.calibration.K
    for c in range(len(rig)):
        f_true, c_true = rig.K[c][0, 0], rig.K[c][:2, 2]
        assert abs(K[c][0, 0] - f_true) < k_tol * f_true
        assert abs(K[c][1, 1] - f_true) < k_tol * f_true
        assert np.all(np.abs(K[c][:2, 2] - c_true) < (pp_px or k_tol * c_true))
    err = np.linalg.norm(result.calibration.centers() - rig.centers(), axis=1)
    assert err.max() < centre_mm, err
    assert result.rms_px.max() < rms_px, result.rms_px


# ------------------------------------------------------------------------- board


def test_board_matches_the_synthetic_generator():
    board = Board()
    np.testing.assert_allclose(board.object_points(), render.board_inner_corners())
    np.testing.assert_allclose(Board(marker="blue").marker_xy_mm(), MARKER_XY)
    # Square (0, 0) black, (7, 0) and (0, 5) white, (7, 5) black (8 x 6 squares).
    assert board.square_is_black(0, 0) and board.square_is_black(7, 5)
    assert not board.square_is_black(7, 0) and not board.square_is_black(0, 5)
    assert not Board(first_square="white").square_is_black(0, 0)
    for bad in ({"inner_corners": (5, 5)}, {"first_square": "grey"}, {"marker": "plaid"},
                {"marker_corner": "middle"}, {"square_mm": 0}, {"kind": "qr"},
                {"kind": "charuco", "aruco_dictionary": "DICT_NOPE"}):
        with pytest.raises(InputError):
            Board(**bad)


# ------------------------------------------------------------- detection, order


def test_detection_is_subpixel_accurate(paper_full):
    rig, views, _ = paper_full
    corners = render.board_inner_corners()
    errs = []
    for c, name in enumerate(rig.names):
        det = detect_corners(views[name][0])
        uv = cameras.project(rig, c, corners)[0]
        d = np.linalg.norm(det.corners[:, None] - uv[None], axis=2).min(axis=1)
        errs.append(d)
    errs = np.concatenate(errs)
    assert np.sqrt(np.mean(errs ** 2)) < 0.08 and errs.max() < 0.3


def test_square_colours_leave_the_180_degree_pair(paper_full):
    rig, views, truth = paper_full
    board = Board()
    below = rig.centers()[:, 2] < 0
    for c, name in enumerate(rig.names):
        det = detect_corners(views[name][0])
        cands, contrast = colour_candidates(views[name][0], det.grid, board)
        assert truth[name] in cands
        # Seen from below (mirrored) the detector's grid comes in a proper order.
        assert set(cands) == ({"identity", "rot180"} if below[c] else {"flip_lr", "flip_ud"})
        assert abs(contrast) > 100


@pytest.mark.parametrize("squares, expected_pairs", [
    ((7, 5), None),  # odd x odd squares: colours decide nothing
    ((7, 6), [{"identity", "flip_lr"}, {"rot180", "flip_ud"}]),  # one flip axis left
])
def test_colour_candidates_for_other_parities(squares, expected_pairs):
    rig = cameras.paper_rig(scale=0.3)
    board = Board(inner_corners=(squares[0] - 1, squares[1] - 1))
    corners = render.board_inner_corners(squares=squares)
    for c in (0, 1):
        img = render.render_chessboard(rig, c, squares=squares, supersample=2)
        det = detect_corners(img, board.inner_corners)
        truth = true_order(det.grid, cameras.project(rig, c, corners)[0])
        cands, _ = colour_candidates(img, det.grid, board)
        if expected_pairs is None:
            assert cands == ORDERS
        else:
            assert set(cands) in expected_pairs and truth in cands


def test_marker_resolves_every_camera(marker_result, paper_full):
    rig, _, truth = paper_full
    assert [o.order for o in marker_result.orders] == [truth[n] for n in rig.names]
    assert {o.source for o in marker_result.orders} == {"marker"}
    corners = render.board_inner_corners()
    for c in range(len(rig)):
        # Detected corners in board order sit on the analytic projections.
        uv = cameras.project(rig, c, corners)[0]
        assert np.abs(marker_result.image_points[c][0] - uv).max() < 0.3


def _cut_marker_view(rig, c, *, rng):
    """Render, crop so the image border cuts the marker, then uneven light + noise."""
    img = render.render_chessboard(rig, c, marker=MARKER, supersample=2).astype(np.float64)
    m = cameras.project(rig, c, np.array([[*MARKER_XY, 0.0]]))[0][0]
    board_uv = cameras.project(rig, c, render.board_inner_corners())[0]
    lo, hi = board_uv.min(axis=0), board_uv.max(axis=0)
    centre = 0.5 * (lo + hi)
    axis = int(np.argmax(np.abs(m - centre) / (hi - lo)))
    cut = int(round(m[axis]))
    sl = [slice(None), slice(None)]  # (v, u)
    sl[1 - axis] = slice(cut, None) if m[axis] < centre[axis] else slice(None, cut + 1)
    img = img[tuple(sl)]
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    gain = 0.45 + 0.55 * (xx / w) * (0.6 + 0.4 * yy / h)  # smooth, 0.45 .. 1.0
    img = img * gain[..., None] + rng.normal(0, 4.0, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), board_uv - np.array(
        [sl[1].start or 0, sl[0].start or 0])


def test_marker_partly_cut_by_the_border_under_uneven_light():
    rig = cameras.paper_rig(scale=0.5)
    board = Board(marker="blue")
    rng = np.random.default_rng(0)
    for c in (0, 3, 7):  # below, above, below
        img, uv = _cut_marker_view(rig, c, rng=rng)
        det = detect_corners(img)
        assert det is not None
        truth = true_order(det.grid, uv)
        res = resolve_order(img, det.grid, board, camera=f"cam{c + 1}")
        assert (res.order, res.source) == (truth, "marker")
        # The border cuts the dot (radius 3 mm, 0.47 squares): about half of it is left.
        (blob,) = res.marker.blobs
        assert blob.touches_border and 0.1 < blob.area_squares < 0.4, blob.area_squares


@pytest.mark.parametrize("colour, rgb, corner", [
    ("red", (0.95, 0.1, 0.1), "last"),
    ("green", (0.1, 0.75, 0.2), "x_end"),
    ("blue", MARKER_RGB, "y_end"),
])
def test_marker_colours_and_corners(colour, rgb, corner):
    rig = cameras.paper_rig(scale=0.3)
    board = Board(marker=colour, marker_corner=corner)
    for c in (2, 5):  # one camera below, one above the board
        img = render.render_chessboard(rig, c, marker=(rgb, board.marker_xy_mm(), 3.0),
                                       supersample=2)
        det = detect_corners(img)
        truth = true_order(det.grid, cameras.project(rig, c, render.board_inner_corners())[0])
        res = resolve_order(img, det.grid, board, camera=rig.names[c])
        assert (res.order, res.source) == (truth, "marker")
        # A board claiming another colour finds no dot and falls back to the prior.
        other = Board(marker="magenta", marker_corner=corner)
        assert resolve_order(img, det.grid, other).source == "prior"


def test_board_near_the_image_edge_is_found():
    rig = cameras.paper_rig(scale=0.5)
    w = int(rig.image_size[1][0])
    # Shift the board along world x until its nearest corner is ~8 px from the border.
    for shift in np.arange(0.0, 60.0, 2.0):
        uv = cameras.project(rig, 1, render.board_inner_corners(board_t=(shift, 0, 0)))[0]
        if uv.min() < 35 or uv.max() > w - 35:
            break
    img = render.render_chessboard(rig, 1, board_t=(shift, 0, 0), supersample=2)
    det = detect_corners(img)
    assert det is not None
    err = np.linalg.norm(apply_order(det.grid, true_order(det.grid, uv)).reshape(-1, 2) - uv,
                         axis=1)
    assert err.max() < 0.3


def test_off_plane_detection_is_rejected_for_the_next_detector():
    # Grazing view of a tilted board: the exhaustive SB search returns corners up to
    # 6 px off here; the planarity check must hand over to a detector that is right.
    rig = cameras.paper_rig(scale=0.5)
    R, t = EXTRA_POSES[1]
    img = render.render_chessboard(rig, 1, board_R=R, board_t=t)
    uv = cameras.project(rig, 1, render.board_inner_corners(board_R=R, board_t=t))[0]
    det = detect_corners(img)
    assert planarity_residual(det.grid) < 0.1
    grid = apply_order(det.grid, true_order(det.grid, uv)).reshape(-1, 2)
    assert np.abs(grid - uv).max() < 0.3


def test_override_and_prior_paths(paper_full, marker_result, caplog):
    rig, views, truth = paper_full
    res = calibrate_views(views, order_overrides=truth, progress=False)
    assert [o.source for o in res.orders] == ["override"] * 9
    assert [o.order for o in res.orders] == [truth[n] for n in rig.names]
    assert_matches_truth(res, rig)

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="vessel4d"):
        prior = calibrate_views(views, progress=False)
    err = np.linalg.norm(prior.calibration.centers() - rig.centers(), axis=1)
    n_right = 0
    for c, name in enumerate(rig.names):
        o = prior.orders[c]
        assert o.source == "prior"
        warned = [r for r in caplog.records if f"camera {name}:" in r.getMessage()
                  and "GUESSED" in r.getMessage() and "order_overrides" in r.getMessage()]
        assert len(warned) == 1
        if o.order == truth[name]:
            n_right += 1
            assert err[c] < 0.5
    # The x-rightwards prior is right for cam4, cam5, cam6 and cam8 of the paper rig.
    assert n_right == 4


def test_wrong_order_moves_the_camera_but_not_the_rms(paper_full):
    rig, views, truth = paper_full
    wrong = dict(truth)
    # The other member of the colour-consistent pair: the 180-degree twin.
    twin = {"identity": "rot180", "rot180": "identity", "flip_lr": "flip_ud",
            "flip_ud": "flip_lr"}
    wrong["cam5"] = twin[truth["cam5"]]
    res = calibrate_views(views, order_overrides=wrong, progress=False)
    err = np.linalg.norm(res.calibration.centers() - rig.centers(), axis=1)
    assert err[4] > 100.0  # the camera lands on the far side of the board
    assert res.rms_px[4] < 0.3


# ------------------------------------------------------------------ solving


def test_paper_rig_acceptance_with_marker(marker_result, paper_full):
    rig, _, _ = paper_full
    assert marker_result.calibration.mode == "shared"
    assert_matches_truth(marker_result, rig)
    assert all(len(p) == 1 for p in marker_result.image_points)


def _ideal_points(rig, poses, rng, noise_px=0.0):
    corners = render.board_inner_corners()
    pts = []
    for c in range(len(rig)):
        cam = []
        for R, t in poses:
            uv = cameras.project(rig, c, corners @ R.T + t)[0]
            cam.append(uv + rng.normal(0, noise_px, uv.shape))
        pts.append(cam)
    return pts


def _pose(rx_deg, ry_deg, t):
    R = cv2.Rodrigues(np.deg2rad([rx_deg, ry_deg, 0.0]))[0]
    return R, np.asarray(t, dtype=np.float64)


EXTRA_POSES = [(np.eye(3), np.zeros(3)), _pose(20, 0, (5, -3, 4)), _pose(0, -20, (-6, 4, -5)),
               _pose(-15, 15, (3, 6, 2))]


def test_per_camera_intrinsics_from_rendered_poses():
    rig = cameras.paper_rig(scale=0.5)
    sub = [1, 4, 6]  # cameras above the board, seen unmirrored
    board = Board(marker="blue")
    views = {rig.names[c]: [render.render_chessboard(rig, c, board_R=R, board_t=t,
                                                     marker=MARKER)
                            for R, t in EXTRA_POSES] for c in sub}
    res = calibrate_views(views, board=board, progress=False)
    assert res.calibration.mode == "per-camera"
    assert list(res.calibration.group) == [0, 1, 2]
    K = res.calibration.K
    f = rig.K[0][0, 0]
    assert np.all(np.abs(K[:, 0, 0] - f) < 0.01 * f)
    # Measured: principal point within 7.8 px (1.1 % of the 680 px width).
    assert np.all(np.abs(K[:, :2, 2] - rig.K[0][:2, 2]) < 0.02 * rig.image_size[0][0])
    err = np.linalg.norm(res.calibration.centers() - rig.centers()[sub], axis=1)
    # Measured 0.45, 0.02, 1.15 mm: one camera's own four views of a 62 mm board
    # at 680 px constrain its focal length/distance less than nine cameras together.
    assert err.max() < 1.5, err
    # Extra board poses come out in the same camera's frame: check view 1's corners.
    corners = render.board_inner_corners()
    for k, c in enumerate(sub):
        R, t = EXTRA_POSES[1]
        uv = cameras.project(rig, c, corners @ R.T + t)[0]
        assert np.abs(res.image_points[k][1] - uv).max() < 0.3
    assert res.rms_px.max() < 0.3


def test_refinement_keeps_a_good_calibration_and_recovers_a_perturbed_one():
    rig = cameras.paper_rig(scale=1.0)
    rng = np.random.default_rng(1)
    obj = Board().object_points()
    pts = _ideal_points(rig, EXTRA_POSES[:3], rng, noise_px=0.05)
    for mode in ("shared", "per-camera"):
        cal = calibrate_cameras(pts, obj, rig.image_size, intrinsics=mode, distortion="radial2")
        before = rms_per_camera(cal, pts, obj)
        refined = refine_calibration(cal, pts, obj)
        after = rms_per_camera(refined, pts, obj)
        # Overall RMS can only go down (per camera it may trade a little).
        assert np.sqrt(np.mean(after ** 2)) <= np.sqrt(np.mean(before ** 2)) + 1e-9
        err = np.linalg.norm(refined.centers() - rig.centers(), axis=1)
        print(mode, "refined centre errors (mm)", err.round(3))
        assert err.max() < (0.5 if mode == "shared" else 1.0)

    cal = calibrate_cameras(pts, obj, rig.image_size, intrinsics="shared", distortion="radial2")
    bad = Calibration(cal.K * np.array([[1.04, 1, 0.98], [1, 1.04, 1.02], [1, 1, 1]]),
                      cal.dist + np.array([0.05, -0.3, 0, 0, 0]),
                      [r + rng.normal(0, 0.03, r.shape) for r in cal.rvecs],
                      [t + rng.normal(0, 5.0, t.shape) for t in cal.tvecs],
                      cal.group, cal.mode, cal.distortion, cal.fix_aspect_ratio)
    assert rms_per_camera(bad, pts, obj).min() > 5.0
    fixed = refine_calibration(bad, pts, obj)
    assert rms_per_camera(fixed, pts, obj).max() < 0.1
    assert np.abs(fixed.K[0][0, 0] - rig.K[0][0, 0]) < 0.005 * rig.K[0][0, 0]
    assert np.linalg.norm(fixed.centers() - rig.centers(), axis=1).max() < 0.5


def test_distortion_models_and_modes():
    rig = cameras.paper_rig(scale=1.0)
    obj = Board().object_points()
    pts = _ideal_points(rig, EXTRA_POSES[:1], np.random.default_rng(2))
    none = calibrate_cameras(pts, obj, rig.image_size, distortion="none")
    assert np.all(none.dist == 0) and none.dist.shape == (9, 5)
    # Exact projections: the zero-distortion model recovers the truth to numerics.
    np.testing.assert_allclose(none.K[0], rig.K[0], rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(none.centers(), rig.centers(), atol=1e-3)
    radial2 = calibrate_cameras(pts, obj, rig.image_size, distortion="radial2")
    assert np.all(radial2.dist[:, 2:] == 0)
    assert calibrate_cameras(pts, obj, rig.image_size,
                             distortion="rational8").dist.shape == (9, 8)
    with pytest.raises(InputError, match="per-camera"):
        calibrate_cameras(pts, obj, rig.image_size, intrinsics="per-camera")
    with pytest.raises(InputError, match="distortion"):
        calibrate_cameras(pts, obj, rig.image_size, distortion="fisheye9")


def test_low_resolution_rig_degrades_gracefully():
    rig = cameras.paper_rig(scale=0.2)
    views = {name: [render.render_chessboard(rig, c, marker=MARKER, supersample=3)]
             for c, name in enumerate(rig.names)}
    res = calibrate_views(views, board=Board(marker="blue"), progress=False)
    print("272 px K", res.calibration.K[0], "centre errors",
          np.linalg.norm(res.calibration.centers() - rig.centers(), axis=1).round(3),
          "rms", res.rms_px.round(3))
    assert {o.source for o in res.orders} == {"marker"}
    # 272 px views, corners ~20 px apart. Measured: focal -0.4 %, principal point
    # 7.7 px off (2.8 % of the width), centres 0.7-1.0 mm, RMS <= 0.16 px.
    assert_matches_truth(res, rig, k_tol=0.01, pp_px=0.05 * 272, centre_mm=1.5, rms_px=0.3)


# -------------------------------------------------------------- files, errors


@pytest.fixture(scope="session")
def calibration_folder(tmp_path_factory, paper_full):
    rig, views, _ = paper_full
    folder = tmp_path_factory.mktemp("calib")
    paths = {}
    for name in rig.names:
        iio.imwrite(folder / f"{name}.png", views[name][0])
        paths[name] = folder / f"{name}.png"
    return folder, paths


def test_calibrate_session_writes_artifact_report_and_is_deterministic(
        calibration_folder, paper_full, tmp_path):
    rig, _, truth = paper_full
    folder, paths = calibration_folder
    kw = dict(marker="blue", report_csv=tmp_path / "report.csv", progress=False)
    out = calibrate_session(paths, tmp_path / "a" / "calibration.h5", **kw)
    # The stage plots nothing: the figures are drawn from its artifact.
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["calibration.h5"]
    calibration_figures(out, paths, corners_figure=tmp_path / "corners.png",
                        rig_figure=tmp_path / "rig.png")
    art = read_artifact(out, "calibration")
    assert list(art["camera_names"]) == list(rig.names)
    assert list(art["corner_order"]) == [truth[n] for n in rig.names]
    assert set(art["order_source"]) == {"marker"}
    centres = -np.einsum("cji,cj->ci", art["R_cam_world"], art["t_cam_world"])
    assert np.linalg.norm(centres - rig.centers(), axis=1).max() < 0.5
    assert art["K"].shape == (9, 3, 3) and art["dist"].shape == (9, 5)
    assert art["corners/detected"].shape == (9, 35, 2)
    np.testing.assert_allclose(art["board/corners"], render.board_inner_corners())
    rms = np.sqrt(np.mean(np.sum((art["corners/detected"] - art["corners/reprojected"]) ** 2,
                                 axis=2), axis=1))
    np.testing.assert_allclose(rms, art["rms_px"], rtol=1e-9)
    assert art.attrs["intrinsics_mode"] == "shared"
    assert art.params["square_mm"] == 7.74375
    assert set(art.inputs) == {f"images/{n}" for n in rig.names}
    for fig in ("corners.png", "rig.png"):
        assert iio.imread(tmp_path / fig).shape[0] > 300
    rows = list(csv.DictReader(open(tmp_path / "report.csv")))
    assert [r["camera"] for r in rows] == list(rig.names)
    for r, c in zip(rows, rig.centers()):
        xyz = np.array([float(r[k]) for k in ("center_x_mm", "center_y_mm", "center_z_mm")])
        assert np.linalg.norm(xyz - c) < 0.5
        assert abs(float(r["distance_to_board_origin_mm"]) - np.linalg.norm(xyz)) < 1e-5
        assert r["order_source"] == "marker" and r["n_views"] == "1"
    # The folder form (camera = file stem, natural order) gives the same bytes.
    again = calibrate_folder(folder, tmp_path / "b" / "calibration.h5", marker="blue",
                             progress=False)
    assert again.read_bytes() == out.read_bytes()


def _with_rival_dot(rig, c, image, radius_mm=1.0):
    """``image`` with a small blue dot beside the outer corner opposite the mark."""
    image = image.copy()
    centre = np.array([[34.975, 27.23125, 0.0]])
    uv = cameras.project(rig, c, centre)[0][0]
    radius = np.linalg.norm(cameras.project(rig, c, centre + [radius_mm, 0, 0])[0][0] - uv)
    yy, xx = np.mgrid[:image.shape[0], :image.shape[1]]
    image[(xx - uv[0]) ** 2 + (yy - uv[1]) ** 2 <= radius ** 2] = (38, 89, 255)
    return image


def _figures_as_drawn_in_memory(result, images, corners, rig_png):
    """The two figures drawn straight from a SessionCalibration's objects (how the stage
    drew them before its figures moved to a job of their own)."""
    from vessel4d.calibrate.report import CORNERS_TITLE, RIG_TITLE, plot_corners, plot_rig

    flagged = sorted({n for p in result.problems for n in p.cameras})
    labels = [f"{r:.3f} px, {d[0]}\n{o.order} ({o.source})"
              for r, o, d in zip(result.rms_px, result.orders, result.view_detectors)]
    plot_corners(images, result.names, np.stack([p[0] for p in result.image_points]),
                 result.reprojected(), corners, markers=[o.marker for o in result.orders],
                 labels=labels, flagged=flagged, title=CORNERS_TITLE)
    half = result.board.half_extent_mm()
    outline = np.array([[-half[0], -half[1], 0], [half[0], -half[1], 0],
                        [half[0], half[1], 0], [-half[0], half[1], 0]])
    cal = result.calibration
    plot_rig(cal.K, cal.R_cam_world, cal.t_cam_world, result.image_size, result.names,
             result.board.object_points(), rig_png, board_outline=outline, flagged=flagged,
             title=RIG_TITLE)


def test_figures_drawn_from_the_artifact_are_those_of_the_calibration(paper_full, tmp_path):
    """calibration.h5 (format 1.2) holds everything the figures show: drawn from it and
    the stills, they are byte for byte the figures of the in-memory calibration, with a
    rival blob beside another corner and a camera flagged by the plausibility checks."""
    import h5py

    from vessel4d.calibrate.report import session_figures

    rig, views, truth = paper_full
    images = {n: views[n][0] for n in rig.names}
    images["cam1"] = _with_rival_dot(rig, 0, images["cam1"])
    mirrored = {"identity": "flip_lr", "rot180": "flip_ud", "flip_lr": "identity",
                "flip_ud": "rot180"}
    options = dict(order_overrides={"cam3": mirrored[truth["cam3"]]}, accept_implausible=True)
    folder = tmp_path / "stills"
    folder.mkdir()
    for name, image in images.items():
        iio.imwrite(folder / f"{name}.png", image)
    out = calibrate_folder(folder, tmp_path / "calibration.h5", marker="blue", progress=False,
                           **options)
    art = read_artifact(out, "calibration")
    assert art.version == "1.2.0"
    rivals = ~art["marker/outline_chosen"]
    assert art["marker/outline_camera"][rivals].tolist() == [0]
    assert sorted(set(art["marker/outline_camera"][~rivals].tolist())) == list(range(9))
    assert art["marker/outline_points"].sum() == len(art["marker/outline_uv"])
    calibration_figures(out, folder, corners_figure=tmp_path / "corners.png",
                        rig_figure=tmp_path / "rig.png")

    result = calibrate_views({n: [im] for n, im in images.items()},
                             board=Board(marker="blue"), progress=False, **options)
    assert [tuple(p.cameras) for p in result.problems] == [("cam3",)]
    assert len(result.orders[0].marker.ignored) == 1
    reference = [images[n] for n in result.names]
    _figures_as_drawn_in_memory(result, reference, tmp_path / "corners_direct.png",
                                tmp_path / "rig_direct.png")
    session_figures(result, reference, corners_figure=tmp_path / "corners_session.png",
                    rig_figure=tmp_path / "rig_session.png")
    for name in ("corners", "rig"):
        drawn = (tmp_path / f"{name}.png").read_bytes()
        assert drawn == (tmp_path / f"{name}_direct.png").read_bytes(), name
        assert drawn == (tmp_path / f"{name}_session.png").read_bytes(), name

    # A 1.1 file (no outlines) still draws: the mark's centroid and corner only.
    old = tmp_path / "old.h5"
    old.write_bytes(out.read_bytes())
    with h5py.File(old, "a") as fh:
        for name in ("outline_uv", "outline_camera", "outline_points", "outline_chosen"):
            del fh[f"marker/{name}"]
        fh.attrs["format-version"] = "1.1.0"
    calibration_figures(old, folder, corners_figure=tmp_path / "corners_old.png")
    assert (tmp_path / "corners_old.png").read_bytes() != (tmp_path / "corners.png").read_bytes()
    # The figures need the stills the calibration was solved from.
    swapped = {n: folder / f"{n}.png" for n in rig.names}
    swapped["cam2"] = folder / "cam4.png"
    with pytest.raises(InputError, match=r"cam4\.png.*camera cam2"):
        calibration_figures(out, swapped, rig_figure=tmp_path / "x.png")
    with pytest.raises(InputError, match=r"cam9"):
        calibration_figures(out, {n: swapped[n] for n in rig.names[:8]},
                            rig_figure=tmp_path / "x.png")


def test_session_input_errors(calibration_folder, tmp_path):
    folder, paths = calibration_folder
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not a png")
    blank = tmp_path / "blank.png"
    iio.imwrite(blank, np.full((64, 64, 3), 128, np.uint8))
    two = {"cam1": paths["cam1"], "cam2": paths["cam2"]}
    out = tmp_path / "calibration.h5"
    with pytest.raises(InputError, match=r"cam2.*broken\.png"):
        calibrate_session({**two, "cam2": bad}, out, progress=False)
    with pytest.raises(InputError, match=r"cam2.*no 7 x 5.*blank\.png"):
        calibrate_session({**two, "cam2": blank}, out, progress=False)
    with pytest.raises(InputError, match=r"cam1.*sideways.*identity"):
        calibrate_session(two, out, order_overrides={"cam1": "sideways"}, progress=False)
    with pytest.raises(InputError, match=r"cam7.*cam1"):
        calibrate_session(two, out, order_overrides={"cam7": "identity"}, progress=False)
    with pytest.raises(InputError, match="does not exist"):
        calibrate_session({"cam1": tmp_path / "nope.png"}, out, progress=False)
    assert not out.exists()  # no partial artifact


def test_read_stills_folder_and_video(tmp_path):
    frames = [np.full((48, 64, 3), 40 * k, np.uint8) for k in range(5)]
    folder = tmp_path / "views"
    folder.mkdir()
    for k in (3, 0, 1):
        iio.imwrite(folder / f"view{k}.png", frames[k])
    stills = read_stills(folder, camera="camA")
    assert [label for label, _ in stills] == ["view0.png", "view1.png", "view3.png"]
    np.testing.assert_array_equal(stills[2][1], frames[3])
    video = tmp_path / "cal.mp4"
    iio.imwrite(video, np.stack(frames), fps=5, codec="libx264", macro_block_size=16)
    sampled = read_stills(video, camera="camA", video_stride=2)
    assert [label for label, _ in sampled] == ["cal.mp4#0", "cal.mp4#2", "cal.mp4#4"]
    for (_, img), k in zip(sampled, (0, 2, 4)):
        assert img.shape == (48, 64, 3)
        assert abs(float(img.mean()) - 40 * k) < 6  # lossy codec
    with pytest.raises(InputError, match="camA.*not an image"):
        notes = tmp_path / "notes.txt"
        notes.write_text("x")
        read_stills(notes, camera="camA")


# ------------------------------------------------------------------- ChArUco


def _charuco_view(rig, c, board, *, ppm=24.0, oversample=4):
    """cv2's own ChArUco image warped into camera ``c`` (board = world frame)."""
    nsx, nsy = board.squares
    size = (int(round(nsx * board.square_mm * ppm)), int(round(nsy * board.square_mm * ppm)))
    texture = board.charuco_board().generateImage(size, marginSize=0, borderBits=1)
    half = board.half_extent_mm()
    # board-image pixel (u, v) -> world (x, y): pixel centres at (u + 0.5) / ppm mm.
    px, py = size[0] / (2 * half[0]), size[1] / (2 * half[1])  # exact after rounding
    T = np.array([[1 / px, 0, 0.5 / px - half[0]], [0, 1 / py, 0.5 / py - half[1]],
                  [0, 0, 1]])
    R, t, K = rig.R_cam_world[c], rig.t_cam_world[c], rig.K[c].copy()
    S = np.diag([oversample, oversample, 1.0])
    # Oversampled image: pixel edges scale, u_s + 0.5 = s (u + 0.5).
    S[:2, 2] = 0.5 * (oversample - 1)
    H = S @ K @ np.column_stack([R[:, 0], R[:, 1], t]) @ T
    w, h = (int(v) * oversample for v in rig.image_size[c])
    big = cv2.warpPerspective(texture, H, (w, h), flags=cv2.INTER_LINEAR, borderValue=40)
    small = cv2.resize(big, (w // oversample, h // oversample), interpolation=cv2.INTER_AREA)
    return np.repeat(small[:, :, None], 3, axis=2)


def test_charuco_board_is_unambiguous_from_both_sides():
    rig = cameras.paper_rig(scale=0.5)
    board = Board(kind="charuco", inner_corners=(7, 5))
    views = {name: [_charuco_view(rig, c, board)] for c, name in enumerate(rig.names)}
    res = calibrate_views(views, board=board, progress=False)
    assert {o.source for o in res.orders} == {"unique"}
    corners = board.object_points()
    for c in range(len(rig)):
        uv = cameras.project(rig, c, corners)[0]
        assert np.abs(res.image_points[c][0] - uv).max() < 0.35
    err = np.linalg.norm(res.calibration.centers() - rig.centers(), axis=1)
    # Measured at 680 px: 0.05-0.15 mm, RMS 0.08-0.12 px.
    assert err.max() < 0.5, err


# ------------------------------------------------------------------ detectors


def test_every_detector_that_finds_the_board_gives_accurate_corners(paper_full):
    # The rescaled detectors map corners back to full resolution before refining: a
    # mapping error of half a pixel would show here.
    from vessel4d.calibrate.detect import (_SUBPIX_CRITERIA, DETECTORS, _detectors,
                                           checker_consistent)

    rig, views, _ = paper_full
    corners = render.board_inner_corners()
    found = set()
    for c in (1, 7):  # one camera above, one below the board
        gray = cv2.cvtColor(views[rig.names[c]][0], cv2.COLOR_RGB2GRAY)
        uv = cameras.project(rig, c, corners)[0]
        for name, find in _detectors():
            ok, pts = find(gray, (7, 5))
            if not ok:
                continue
            found.add(name)
            grid = pts.reshape(5, 7, 2).astype(np.float64)
            raw = min(np.abs(apply_order(grid, o).reshape(-1, 2) - uv).max() for o in ORDERS)
            assert raw < 4.0, (name, raw)  # a quarter-size detection is ~1 px there
            refined = cv2.cornerSubPix(gray, grid.reshape(-1, 1, 2).astype(np.float32),
                                       (15, 15), (-1, -1), _SUBPIX_CRITERIA).reshape(5, 7, 2)
            err = np.abs(apply_order(refined, true_order(refined, uv)).reshape(-1, 2) - uv)
            assert err.max() < 0.3, (name, err.max())
            assert checker_consistent(gray, grid)
    assert {"sb", "sb-half", "classic-half", "sb-quarter"} <= found, found
    assert set(DETECTORS) >= found


def test_a_grid_shifted_off_the_squares_fails_the_checker_test(paper_full):
    from vessel4d.calibrate.detect import checker_consistent

    rig, views, _ = paper_full
    image = views[rig.names[4]][0]
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    grid = detect_corners(image).grid
    assert checker_consistent(gray, grid)
    # Half a square along the rows: every "square" is half black, half white.
    half = 0.5 * (grid[:, 1:2] - grid[:, 0:1])
    assert not checker_consistent(gray, grid + half)
    # Glare: a bright gradient that makes some black squares lighter than some white
    # ones elsewhere does not fail it.
    ramp = np.linspace(0, 160, gray.shape[1])[None, :]
    lit = np.clip(gray.astype(float) * 0.35 + ramp, 0, 255).astype(np.uint8)
    assert checker_consistent(lit, grid)


# ------------------------------------------------------------------ plausibility


def _symmetric_rig():
    """Three cameras, cam1 and cam2 opposite each other (rot180 about the normal)."""
    centres = np.array([[120.0, 60.0, 200.0], [-120.0, -60.0, 200.0], [0.0, 150.0, 190.0]])
    K = np.array([[1600.0, 0, 339.5], [0, 1600.0, 339.5], [0, 0, 1]])
    poses = [cameras.look_at(c) for c in centres]
    return cameras.Rig(("cam1", "cam2", "cam3"), np.broadcast_to(K, (3, 3, 3)),
                       np.stack([R for R, _ in poses]), np.stack([t for _, t in poses]),
                       np.full((3, 2), 680))


def test_the_twin_onto_another_camera_is_an_error_with_the_fix():
    from vessel4d.calibrate import ImplausibleRigError

    rig = _symmetric_rig()
    views = {n: [render.render_chessboard(rig, c, marker=MARKER, supersample=2)]
             for c, n in enumerate(rig.names)}
    truth = true_orders(rig, views)
    twin = {"identity": "rot180", "rot180": "identity", "flip_lr": "flip_ud",
            "flip_ud": "flip_lr"}
    wrong = dict(truth, cam2=twin[truth["cam2"]])
    with pytest.raises(ImplausibleRigError) as info:
        calibrate_views(views, order_overrides=wrong, progress=False)
    (problem,) = info.value.problems
    assert problem.check == "coincident" and problem.cameras == ("cam1", "cam2")
    # Re-posing each of the two with its other orders: the true one fixes the rig.
    assert f"cam2={truth['cam2']}" in problem.suggestion
    assert "cam1 at (" in str(info.value) and "cam2 at (" in str(info.value)
    # With the mark the rig is right and plausible.
    ok = calibrate_views(views, board=Board(marker="blue"), progress=False)
    assert [o.order for o in ok.orders] == [truth[n] for n in rig.names]
    assert ok.problems == ()


def test_a_view_off_the_shared_model_is_an_rms_problem():
    from vessel4d.calibrate import ImplausibleRigError

    rig = cameras.paper_rig(scale=0.5)
    views = {n: [render.render_chessboard(rig, c, marker=MARKER, supersample=2)]
             for c, n in enumerate(rig.names)}
    # cam3 sees a board stretched by 25 % along x (another board, or a tile rescaled in
    # one direction): no camera model shared with the others fits it.
    views["cam3"] = [render.render_chessboard(rig, 2, board_R=np.diag([1.25, 1.0, 1.0]),
                                              marker=MARKER, supersample=2)]
    with pytest.raises(ImplausibleRigError) as info:
        calibrate_views(views, board=Board(marker="blue"), progress=False)
    checks = {(p.check, p.cameras) for p in info.value.problems}
    assert checks == {("rms", ("cam3",))}, checks
    kept = calibrate_views(views, board=Board(marker="blue"), accept_implausible=True,
                           progress=False)
    assert kept.rms_px[2] > 3 * np.median(kept.rms_px)
    assert [p.check for p in kept.problems] == ["rms"]


def test_the_other_renderers_board_a_small_round_dot_near_the_corner():
    # The case of issue 15: 7 mm squares and a round blue dot whose centre is 3 mm
    # beyond a corner (here radius 2 mm); the old fixed-offset search scored it just
    # under its threshold and the prior then put two cameras in one place.
    rig = cameras.paper_rig(scale=0.5)
    board = Board(square_mm=7.0, marker="blue", marker_corner="x_end")
    half = board.half_extent_mm()
    dot = (MARKER_RGB, (half[0] + 3.0, -(half[1] + 3.0)), 2.0)
    views = {n: [render.render_chessboard(rig, c, square_mm=7.0, marker=dot, supersample=2)]
             for c, n in enumerate(rig.names)}
    res = calibrate_views(views, board=board, progress=False)
    corners = render.board_inner_corners(square_mm=7.0)
    for c, name in enumerate(rig.names):
        assert res.orders[c].source == "marker", (name, res.orders[c].marker.message)
        uv = cameras.project(rig, c, corners)[0]
        assert np.abs(res.image_points[c][0] - uv).max() < 0.5, name  # right order
    err = np.linalg.norm(res.calibration.centers() - rig.centers(), axis=1)
    assert err.max() < 2.0, err
    assert res.problems == () and res.board.first_square == "black"
