"""Calibration on the three real photographs of the paper's rig (resources/real_calibration).

Nothing here was tuned on synthetic renders: the views are real, with glare, paper
texture, uneven light and a hand-drawn ink blob, one of them cut by the image border.
The checks are independent of the code under test: the three cameras must see the
same physical blob at the same place on the board, the second detector must agree
with the first, and the rig's pairwise camera distances must be one scale of the
authors' own measured camera centres.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from vessel4d.calibrate import (
    Board,
    ImplausibleRigError,
    calibrate_folder,
    calibrate_views,
    colour_candidates,
    detect_corners,
    find_marker,
    planarity_residual,
)
from vessel4d.calibrate.detect import subpixel_window
from vessel4d.io import read_artifact
from vessel4d.io.stills import camera_sources, read_rgb_image
from vessel4d.synthetic.cameras import PAPER_CAMERA_CENTERS_MM

FOLDER = Path(__file__).resolve().parents[1] / "resources" / "real_calibration"
CAMERAS = ("cam1", "cam2", "cam8")


@pytest.fixture(scope="module")
def views():
    return {name: read_rgb_image(path) for name, path in camera_sources(FOLDER).items()}


@pytest.fixture(scope="module")
def result(views):
    return calibrate_views({n: [v] for n, v in views.items()}, board=Board(marker="blue"),
                           progress=False)


def test_the_folder_is_the_three_cameras(views):
    assert tuple(views) == CAMERAS
    assert {v.shape for v in views.values()} == {(1360, 1360, 3)}


def test_every_board_is_detected_planar_and_agrees_with_a_second_detector(views):
    for name, image in views.items():
        det = detect_corners(image)
        assert det is not None, name
        assert det.method == "classic", (name, det.method)
        assert planarity_residual(det.grid) < 0.03, name
        # Independent estimate: the SB detector on the half-size image (it finds these
        # boards only downscaled), refined with the same full-resolution cornerSubPix.
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        small = cv2.resize(gray, (680, 680), interpolation=cv2.INTER_AREA)
        found, sb = cv2.findChessboardCornersSB(small, (7, 5), flags=cv2.CALIB_CB_EXHAUSTIVE)
        if not found:
            continue  # SB misses this view even downscaled: nothing to compare
        sb = (sb.reshape(-1, 2).astype(np.float64) + 0.5) * 2 - 0.5
        # The two detectors may start at different corners: match nearest neighbours.
        raw = np.linalg.norm(det.corners[:, None] - sb[None], axis=2).min(axis=1)
        assert raw.max() < 3.0, (name, raw.max())  # measured 0.8-2.4 px before refinement
        w = subpixel_window(det.grid)
        sb = cv2.cornerSubPix(gray, sb.reshape(-1, 1, 2).astype(np.float32), (w, w), (-1, -1),
                              (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
        d = np.linalg.norm(det.corners[:, None] - sb.reshape(-1, 2)[None], axis=2).min(axis=1)
        # From either start the refinement settles on the same saddle points.
        assert d.max() < 0.01, (name, d.max())


def test_the_ink_blob_is_found_and_assigned_in_every_view(result):
    expected = {"cam1": "flip_ud", "cam2": "identity", "cam8": "flip_ud"}
    board = result.board
    positions = []
    for name, order in zip(result.names, result.orders):
        mark = order.marker
        assert mark.status == "found", (name, mark.message)
        assert (order.order, order.source) == (expected[name], "marker")
        assert mark.distance_squares < 1.0
        # In board coordinates (grid units of the resolved order) the same physical blob
        # must sit at the same place in all three views, whatever the perspective.
        nx, ny = board.inner_corners
        g = np.array([b.centroid_grid for b in mark.blobs]).mean(axis=0)
        a, b = g
        flips = {"identity": (False, False), "rot180": (True, True),
                 "flip_lr": (True, False), "flip_ud": (False, True)}[order.order]
        positions.append([nx + 1 - a if flips[0] else a, ny + 1 - b if flips[1] else b])
    positions = np.array(positions)
    # Beyond the board's first corner (0, 0), i.e. at negative grid units.
    assert (positions < 0.1).all(), positions
    spread = np.linalg.norm(positions - positions.mean(axis=0), axis=1)
    # cam2 sees only the part of the blob inside the image: its centroid is biased.
    assert spread.max() < 0.35, positions
    touching = {n: any(b.touches_border for b in o.marker.blobs)
                for n, o in zip(result.names, result.orders)}
    assert touching == {"cam1": False, "cam2": True, "cam8": False}


def test_square_colours_agree_with_the_mark(result, views):
    # The board's first square (at the blob) is white: every view says so.
    assert result.board.first_square == "white"
    assert result.first_square_source == "inferred"
    assert result.first_square_votes == {n: "white" for n in CAMERAS}
    for name, order in zip(result.names, result.orders):
        assert order.order in order.candidates and not order.colour_conflict
        cands, contrast = colour_candidates(views[name], result.grids[CAMERAS.index(name)],
                                            result.board)
        assert abs(contrast) > 80, (name, contrast)  # black ink on paper: clearly read
        assert len(cands) == 2


def test_shared_model_reprojects_within_the_known_error_and_the_rig_is_plausible(result):
    assert result.calibration.mode == "shared"
    assert result.problems == ()
    assert (result.rms_px < 1.1).all(), result.rms_px
    assert (result.rms_px > 0.3).all(), result.rms_px  # real corners are not exact
    centres = result.calibration.centers()
    # cam1 and cam8 see the board from one side, cam2 from the other.
    assert np.sign(centres[:, 2]).tolist() == [1.0, -1.0, 1.0]
    # Pairwise distances are frame-free: they must be one scale of the authors'
    # measured centres (measured: 0.80-0.81 for the three pairs). A wrong order changes
    # them: the 180-degree twin of any one camera gives ratios from 0.25 to 1.23.
    measured = np.array([PAPER_CAMERA_CENTERS_MM[k] for k in (1, 2, 8)])
    ratios = []
    for a, b in ((0, 1), (0, 2), (1, 2)):
        ratios.append(np.linalg.norm(centres[a] - centres[b])
                      / np.linalg.norm(measured[a] - measured[b]))
    ratios = np.array(ratios)
    assert np.ptp(ratios) / ratios.mean() < 0.03, ratios
    f = result.calibration.K[0][0, 0]
    assert 2900 < f < 3400, f


def test_a_wrong_first_square_is_an_error_naming_every_camera(views):
    board = Board(marker="blue", first_square="black")
    with pytest.raises(ImplausibleRigError) as info:
        calibrate_views({n: [v] for n, v in views.items()}, board=board,
                        infer_first_square=False, progress=False)
    message = str(info.value)
    for name in CAMERAS:
        assert f"camera {name}: the square colours say" in message
    assert "first_square: auto" in message and "accept_implausible" in message
    assert {p.check for p in info.value.problems} == {"side"}
    # Accepted explicitly, it goes through with the problems recorded.
    kept = calibrate_views({n: [v] for n, v in views.items()}, board=board,
                           infer_first_square=False, accept_implausible=True, progress=False)
    assert {p.cameras for p in kept.problems} == {(n,) for n in CAMERAS}


def test_a_wrong_override_is_caught_with_the_fix(views):
    # cam2 forced to its 180-degree twin: same side, so only the rig geometry could tell;
    # forced mirrored instead, the colours say it and the error names the fix.
    with pytest.raises(ImplausibleRigError) as info:
        calibrate_views({n: [v] for n, v in views.items()}, board=Board(marker="blue"),
                        order_overrides={"cam2": "flip_lr"}, progress=False)
    (problem,) = [p for p in info.value.problems if p.check == "side"]
    assert problem.cameras == ("cam2",)
    assert "cam2=identity" in problem.suggestion


def test_marker_search_ignores_blobs_on_the_board_and_far_away(views):
    board = Board(marker="blue")
    image = views["cam1"].copy()
    det = detect_corners(image)
    # Paint a blue patch inside the squared area and one far from every corner.
    centre = det.grid[2, 3].astype(int)
    image[centre[1] - 15:centre[1] + 15, centre[0] - 15:centre[0] + 15] = (20, 60, 230)
    image[40:90, 600:650] = (20, 60, 230)
    mark = find_marker(image, det.grid, board)
    assert mark.status == "found" and mark.order == "flip_ud"
    assert mark.rejected["on_board"] >= 1 and mark.rejected["far"] >= 1
    # A second blob as large as the ink, beside another corner: the mark cannot decide.
    jj, ii = np.mgrid[0:5, 0:7]
    H, _ = cv2.findHomography(np.column_stack([ii.ravel() + 1.0, jj.ravel() + 1.0]),
                              det.grid.reshape(-1, 2))
    x0, y0 = cv2.perspectiveTransform(np.array([[[-0.45, -0.3]]]), H)[0, 0].astype(int)
    ys, xs = np.mgrid[-40:41, -70:71]
    disc = (xs / 65.0) ** 2 + (ys / 35.0) ** 2 <= 1
    image[y0 + ys[disc], x0 + xs[disc]] = (20, 60, 230)
    tied = find_marker(image, det.grid, board)
    assert tied.status == "ambiguous" and tied.order is None, tied.message
    assert "compete" in tied.message and len(tied.ignored) == 1


def test_the_session_folder_calibrates_with_defaults_and_reports(tmp_path, result, views):
    out = tmp_path / "calibration.h5"
    from vessel4d.calibrate.report import calibration_figures

    calibrate_folder(FOLDER, out, marker="blue", report_csv=tmp_path / "cameras.csv",
                     progress=False)
    calibration_figures(out, FOLDER, corners_figure=tmp_path / "corners.png",
                        rig_figure=tmp_path / "rig.png")
    cal = read_artifact(out, "calibration")
    assert [s.decode() if isinstance(s, bytes) else s for s in cal["detector"]] == \
        ["classic"] * 3
    assert np.isfinite(cal["marker/centroid_uv"]).all()
    assert cal.attrs["first_square_source"] == "inferred"
    assert cal.attrs["plausibility"] == "[]"
    rows = list(csv.DictReader(open(tmp_path / "cameras.csv")))
    assert [r["marker"] for r in rows] == ["found"] * 3
    assert [r["first_square_seen"] for r in rows] == ["white"] * 3
    assert all(float(r["rms_px"]) < 1.1 for r in rows)
    for png in ("corners.png", "rig.png"):
        assert (tmp_path / png).stat().st_size > 50_000
    # Drawn from calibration.h5 and the photographs: the figures of the calibration.
    from vessel4d.calibrate.report import session_figures

    session_figures(result, [views[n] for n in result.names],
                    corners_figure=tmp_path / "memory" / "corners.png",
                    rig_figure=tmp_path / "memory" / "rig.png")
    for png in ("corners.png", "rig.png"):
        assert (tmp_path / png).read_bytes() == (tmp_path / "memory" / png).read_bytes()


# ----------------------------------------------------------- the documented numbers

DOC = Path(__file__).resolve().parents[1] / "docs" / "calibration.md"
BEGIN = "<!-- BEGIN GENERATED: real rig (tests/test_calibrate_real.py) -->\n"
END = "<!-- END GENERATED -->"


def _pair_ratios(centres: np.ndarray) -> np.ndarray:
    measured = np.array([PAPER_CAMERA_CENTERS_MM[k] for k in (1, 2, 8)])
    return np.array([np.linalg.norm(centres[a] - centres[b])
                     / np.linalg.norm(measured[a] - measured[b])
                     for a, b in ((0, 1), (0, 2), (1, 2))])


def _documented_block(result, views) -> str:
    from vessel4d.calibrate import camera_rows
    from vessel4d.calibrate.table import cameras_markdown

    K = result.calibration.K[0]
    ratios = _pair_ratios(result.calibration.centers())
    twins = []
    for name in CAMERAS:
        orders = {n: o.order for n, o in zip(result.names, result.orders)}
        orders[name] = {"identity": "rot180", "rot180": "identity", "flip_lr": "flip_ud",
                        "flip_ud": "flip_lr"}[orders[name]]
        twin = calibrate_views({n: [v] for n, v in views.items()}, board=Board(marker="blue"),
                               order_overrides=orders, accept_implausible=True, progress=False)
        twins.append(_pair_ratios(twin.calibration.centers()))
    twins = np.concatenate(twins)
    return (cameras_markdown(camera_rows(result)) + "\n"
            f"Shared model ({result.calibration.distortion}): f = {K[0, 0]:.1f} px, principal "
            f"point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) px; the first square is "
            f"{result.board.first_square} ({result.first_square_source}). Pairwise camera "
            f"distances over those of the authors' measured centres (cam1-cam2, cam1-cam8, "
            f"cam2-cam8): {', '.join(f'{r:.3f}' for r in ratios)}; with the 180-degree twin "
            f"of any one camera instead: {twins.min():.2f} to {twins.max():.2f}.\n")


def test_the_documented_real_rig_is_what_the_calibration_gives(result, views, tmp_path):
    import os
    import shutil

    from vessel4d.calibrate.report import session_figures

    block = _documented_block(result, views)
    text = DOC.read_text(encoding="utf-8")
    start, stop = text.index(BEGIN) + len(BEGIN), text.index(END)
    figure = tmp_path / "corners.png"
    session_figures(result, [views[n] for n in result.names], corners_figure=figure)
    if os.environ.get("VESSEL4D_UPDATE_DOCS"):
        DOC.write_text(text[:start] + block + text[stop:], encoding="utf-8")
        shutil.copy(figure, DOC.parent / "images" / "real_calibration_corners.png")
        return
    assert text[start:stop] == block, (
        "docs/calibration.md is stale: VESSEL4D_UPDATE_DOCS=1 python -m pytest "
        "tests/test_calibrate_real.py regenerates it")
    assert (DOC.parent / "images" / "real_calibration_corners.png").is_file()


def test_the_command_line_stops_on_an_implausible_rig_unless_accepted(tmp_path):
    import subprocess
    import sys

    images = [f"{n}={FOLDER / (n + '.png')}" for n in CAMERAS]
    base = [sys.executable, "-m", "vessel4d.cli", "calibrate", "--images", *images,
            "--marker", "blue", "--first-square", "black"]
    bad = subprocess.run(base + ["--out", str(tmp_path / "bad.h5")], capture_output=True,
                         text=True)
    assert bad.returncode == 1
    assert "the solved rig is implausible" in bad.stderr and "first_square: auto" in bad.stderr
    assert not (tmp_path / "bad.h5").exists()
    kept = subprocess.run(base + ["--accept-implausible", "--out", str(tmp_path / "kept.h5")],
                          capture_output=True, text=True)
    assert kept.returncode == 0, kept.stderr[-2000:]
    assert "ACCEPTED explicitly" in kept.stderr
    cal = read_artifact(tmp_path / "kept.h5", "calibration")
    assert len(json.loads(cal.attrs["plausibility"])) == 3
