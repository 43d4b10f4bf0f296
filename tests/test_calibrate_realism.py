"""A sweep of random boards and rigs photographed realistically (vessel4d.synthetic.realism).

Every rig has its own board (4 to 10 inner corners a side, squares of 5-12 mm, either
colour at the first square, blue, red or green ink at any corner, an irregular blob
0.3-2 squares away) and three cameras around it, on both sides of the translucent
paper, with random lenses, light, glare, blur, noise, JPEG and occluders. The
calibration runs with its defaults (the colour of the first square inferred) and is
scored against the truth: detection, corner order, corner error, the plausibility
check (no false alarm) and the camera centres. ``python -m pytest
tests/test_calibrate_realism.py -n 0 -s`` prints the report.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from vessel4d.calibrate import ORDERS, Board, ImplausibleRigError, apply_order, calibrate_views
from vessel4d.errors import InputError
from vessel4d.synthetic.realism import random_rig_photos

RIGS = 104  # 312 views
# Seeds never looked at while the method was developed (on seeds 1000-3149 and
# 7000-7103; the last of those showed the dark-occluder case and was then spent).
FIRST_SEED = 9000
CAMERAS = 3
SIZE = (640, 480)


def _calibrate(photos, names, **options):
    board = Board(inner_corners=photos.board.inner_corners, square_mm=photos.board.square_mm,
                  marker=photos.board.marker, marker_corner=photos.board.marker_corner)
    views = {n: [photos.images[int(n[3:])]] for n in names}
    return calibrate_views(views, board=board, progress=False, **options)


def _true_order(photos, result, c):
    """The order whose grid is nearest, corner for corner, to the true corners."""
    truth = photos.true_corners(int(result.names[c][3:]))
    return min(ORDERS, key=lambda o: float(np.abs(apply_order(result.grids[c], o)
                                                  - truth).max()))


def _score_rig(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    photos = random_rig_photos(rng, n_cameras=CAMERAS, size=SIZE, round_dot=seed % 5 == 0)
    names = [f"cam{k}" for k in range(CAMERAS)]
    row = {"seed": seed, "views": CAMERAS, "undetected": 0, "correct": 0, "wrong": 0,
           "sources": Counter(), "detectors": Counter(), "corner_rms_px": [],
           "false_alarm": False, "caught": False, "first_square_ok": None,
           "centre_error_mm": np.nan}
    while True:
        try:
            result = _calibrate(photos, names)
            break
        except ImplausibleRigError as exc:
            # An alarm is right when the rig it stopped has a wrong order.
            kept = _calibrate(photos, names, accept_implausible=True)
            if all(_true_order(photos, kept, c) == o.order for c, o in enumerate(kept.orders)):
                row["false_alarm"] = str(exc)
            else:
                row["caught"] = True
            return row
        except InputError as exc:
            missing = [n for n in names if f"camera {n}: no " in str(exc)]
            if not missing:
                raise
            names.remove(missing[0])
            row["undetected"] += 1
            if len(names) < 2:
                return row
    for c, name in enumerate(result.names):
        truth = photos.true_corners(int(name[3:]))
        if _true_order(photos, result, c) == result.orders[c].order:
            row["correct"] += 1
        else:
            row["wrong"] += 1
        err = np.linalg.norm(apply_order(result.grids[c], result.orders[c].order) - truth,
                             axis=-1)
        row["corner_rms_px"].append(float(np.sqrt(np.mean(err ** 2))))
        row["sources"][result.orders[c].source] += 1
        row["detectors"][result.view_detectors[c][0]] += 1
    row["first_square_ok"] = result.board.first_square == photos.board.first_square
    true_centres = np.array([photos.cameras[int(n[3:])].centre for n in result.names])
    row["centre_error_mm"] = float(np.linalg.norm(result.calibration.centers() - true_centres,
                                                  axis=1).max())
    row["distance_mm"] = float(np.linalg.norm(true_centres, axis=1).min())
    return row


def test_random_boards_and_rigs():
    rows = [_score_rig(FIRST_SEED + i) for i in range(RIGS)]
    views = sum(r["views"] for r in rows)
    detected = views - sum(r["undetected"] for r in rows)
    correct = sum(r["correct"] for r in rows)
    wrong = sum(r["wrong"] for r in rows)
    alarms = [(r["seed"], r["false_alarm"]) for r in rows if r["false_alarm"]]
    caught = [r["seed"] for r in rows if r["caught"]]
    sources = sum((r["sources"] for r in rows), Counter())
    detectors = sum((r["detectors"] for r in rows), Counter())
    rms = np.concatenate([r["corner_rms_px"] for r in rows])
    colour_ok = [r["first_square_ok"] for r in rows if r["first_square_ok"] is not None]
    # Centres of the rigs whose orders are all right (a wrong one is counted above).
    rel = np.array([r["centre_error_mm"] / r["distance_mm"] for r in rows
                    if np.isfinite(r["centre_error_mm"]) and not r["wrong"]])
    print(f"\nrealism sweep: {len(rows)} rigs, {views} views; detected "
          f"{detected} ({detected / views:.1%}); orders correct {correct} of {detected} "
          f"({correct / max(detected, 1):.1%}), wrong {wrong}; order sources {dict(sources)}; "
          f"detectors {dict(detectors)}; corner RMS vs truth median {np.median(rms):.3f} px "
          f"(p95 {np.percentile(rms, 95):.3f}); first square inferred right in "
          f"{sum(colour_ok)} of {len(colour_ok)} rigs; camera centre error / distance median "
          f"{np.median(rel):.4f} (max {rel.max():.4f}); rigs with a wrong order stopped by the "
          f"plausibility check {caught}; false alarms {alarms}")
    assert detected / views >= 0.95
    assert correct >= 0.99 * detected, [r for r in rows if r["wrong"]]
    assert not alarms
    assert all(colour_ok)
    assert np.median(rms) < 0.3
    # Right orders put every camera near where it is: a wrong order moves it by about its
    # distance to the board. (Three single views of a small board pin the focal length,
    # and with it the distance, only loosely: errors of a few % are normal, up to ~25 %
    # were seen.)
    assert np.median(rel) < 0.05 and rel.max() < 0.5, rel
