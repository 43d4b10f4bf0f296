"""Is a solved rig physically possible? Checks after solving, with suggested fixes.

A wrong corner order reprojects perfectly; it only shows in where it puts the camera.
The checks, per camera:

``coincident``
    Two camera centres closer than ``min_separation_mm``: two cameras cannot share a
    place. Typical cause: the 180-degree twin of a camera placed opposite another
    (rot180 maps a centre (x, y, z) onto (-x, -y, z)).
``side``
    Where the square colours say which side of the board a camera sees (a board whose
    both inner-corner counts are odd, like the paper's 7 x 5: a mirror swaps the
    colours), the solved centre must be on that side: +z for an unmirrored view, -z
    for a view mirrored through a translucent board.
``rms``
    In a shared-intrinsics solve, a view whose RMS reprojection error is more than
    ``rms_ratio`` times the median of all views (and above ``rms_floor_px``) does not
    fit the common camera model: a wrong detection, a different lens or a different
    image scale.
``colours``
    A camera whose mark or override gives an order under which the board's first
    square has the other colour than in the rest of the rig (the board is the same in
    every view).

Every problem names its camera(s) and, for ``coincident`` and ``side``, the order
overrides that would make the rig plausible (each alternative order is re-posed with
the camera's calibrated intrinsics, ``cv2.solvePnP`` IPPE, and the rig re-checked).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from vessel4d.calibrate.order import ORDERS, apply_order, order_handedness
from vessel4d.calibrate.settings import CalibrationSettings

__all__ = ["MIN_SEPARATION_MM", "RMS_FLOOR_PX", "RMS_RATIO", "RigProblem", "check_rig"]

#: Defaults of :func:`check_rig` (the separation is the study's setting, so that the CLI
#: and the config read it without loading OpenCV).
MIN_SEPARATION_MM = CalibrationSettings.min_camera_separation_mm
RMS_RATIO = 3.0
RMS_FLOOR_PX = 1.0


@dataclass(frozen=True)
class RigProblem:
    """One implausibility of a solved rig.

    Attributes
    ----------
    check : {"coincident", "side", "rms", "colours"}
    cameras : tuple of str
        The camera(s) concerned.
    message : str
        What is wrong, with the numbers.
    suggestion : str
        What would fix it (an ``order_overrides`` entry, or what to look at).
    """

    check: str
    cameras: tuple
    message: str
    suggestion: str

    def as_dict(self) -> dict:
        """JSON-ready form (stored in ``calibration.h5``)."""
        return {"check": self.check, "cameras": list(self.cameras), "message": self.message,
                "suggestion": self.suggestion}


def _pose_centre(obj, uv, K, dist) -> np.ndarray:
    ok, rvec, tvec = cv2.solvePnP(obj, uv, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return np.full(3, np.nan)
    R = cv2.Rodrigues(rvec)[0]
    return -R.T @ tvec.ravel()


def _expected_side(grid: np.ndarray, candidates: Sequence[str]) -> int | None:
    """+1 / -1 when every colour-consistent order puts the camera on one side."""
    sides = {order_handedness(grid, o) for o in candidates}
    return sides.pop() if len(sides) == 1 and len(candidates) < len(ORDERS) else None


def check_rig(
    names: Sequence[str],
    centres: np.ndarray,
    grids: Sequence[np.ndarray],
    orders: Sequence[str],
    candidates: Sequence[Sequence[str]],
    object_points: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    *,
    view_rms_px: Sequence[Sequence[float]] | None = None,
    shared: bool = True,
    colour_conflicts: Sequence[str] = (),
    first_square: str = "black",
    min_separation_mm: float = MIN_SEPARATION_MM,
    rms_ratio: float = RMS_RATIO,
    rms_floor_px: float = RMS_FLOOR_PX,
) -> list[RigProblem]:
    """Check a solved rig for physically impossible results.

    Parameters
    ----------
    names : sequence (C) of str
    centres : ndarray, shape (C, 3)
        Camera centres in the board frame, mm.
    grids : sequence (C) of ndarray, shape (ny, nx, 2)
        Reference-view corners in detection order, px.
    orders : sequence (C) of str
        Applied orders.
    candidates : sequence (C) of tuple of str
        Colour-consistent orders per camera.
    object_points : ndarray, shape (N, 3)
        Board corners, mm.
    K : ndarray, shape (C, 3, 3)
    dist : ndarray, shape (C, D)
    view_rms_px : sequence (C) of sequence of float, optional
        RMS error of every view of every camera (for the ``rms`` check).
    shared : bool
        Whether the intrinsics are shared (the ``rms`` check needs it).
    colour_conflicts : sequence of str
        Cameras whose marked or overridden order contradicts the rig's first-square
        colour (:func:`vessel4d.calibrate.stage.calibrate_views` finds them).
    first_square : str
        The rig's first-square colour (for the message).
    min_separation_mm, rms_ratio, rms_floor_px : float
        Thresholds (module docstring).

    Returns
    -------
    list of RigProblem
        Empty when the rig is plausible.
    """
    names = [str(n) for n in names]
    centres = np.asarray(centres, dtype=np.float64)
    obj = np.asarray(object_points, dtype=np.float64)
    problems: list[RigProblem] = []
    expected = [_expected_side(np.asarray(g, dtype=np.float64), cand)
                for g, cand in zip(grids, candidates)]

    def side_ok(c: int, centre: np.ndarray) -> bool:
        return expected[c] is None or np.sign(centre[2]) == expected[c]

    def separated(c: int, centre: np.ndarray) -> bool:
        others = np.delete(centres, c, axis=0)
        return bool(np.all(np.linalg.norm(others - centre, axis=1) >= min_separation_mm))

    def fixes(c: int) -> list[str]:
        """Other orders of camera c that make it plausible on its own."""
        good = []
        for alt in ORDERS:
            if alt == orders[c]:
                continue
            uv = apply_order(np.asarray(grids[c], dtype=np.float64), alt).reshape(-1, 2)
            centre = _pose_centre(obj, uv, K[c], dist[c])
            if np.all(np.isfinite(centre)) and side_ok(c, centre) and separated(c, centre):
                good.append(f"{names[c]}={alt}")
        return good

    def suggestion(cams: Sequence[int]) -> str:
        options = [f for c in cams for f in fixes(c)]
        if not options:
            return ("no single order override fixes it; check the detections in "
                    "corners.png")
        return "order_overrides: " + " or ".join(options)

    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            gap = float(np.linalg.norm(centres[a] - centres[b]))
            if gap < min_separation_mm:
                problems.append(RigProblem(
                    "coincident", (names[a], names[b]),
                    f"cameras {names[a]} and {names[b]} are {gap:.2f} mm apart (< "
                    f"{min_separation_mm:g} mm): two cameras cannot share one place; one of "
                    f"them has the wrong corner order",
                    suggestion((a, b))))
    for c, name in enumerate(names):
        if not side_ok(c, centres[c]):
            seen = "unmirrored (from +z)" if expected[c] > 0 else "mirrored (from -z)"
            problems.append(RigProblem(
                "side", (name,),
                f"camera {name}: the square colours say it sees the board {seen}, but "
                f"order {orders[c]!r} puts it at z = {centres[c][2]:.1f} mm, on the other "
                f"side",
                suggestion((c,))))
    sided = {n for p in problems if p.check == "side" for n in p.cameras}
    for name in colour_conflicts:
        if name in sided:  # the side problem already says it, with a fix
            continue
        problems.append(RigProblem(
            "colours", (name,),
            f"camera {name}: its order gives board square (0, 0) the other colour than "
            f"the rest of the rig ({first_square}); the board is the same in every view",
            "check its mark in corners.png, or set its order with order_overrides"))
    if shared and view_rms_px is not None:
        flat = np.array([r for cam in view_rms_px for r in cam], dtype=np.float64)
        if len(flat) >= 3:
            median = float(np.median(flat))
            limit = max(rms_ratio * median, rms_floor_px)
            for c, name in enumerate(names):
                worst = float(np.max(view_rms_px[c]))
                if worst > limit:
                    problems.append(RigProblem(
                        "rms", (name,),
                        f"camera {name}: a view's RMS reprojection error is {worst:.2f} px, "
                        f"{worst / max(median, 1e-12):.1f} x the median of all views "
                        f"({median:.2f} px; limit {limit:.2f} px): its corners do not fit "
                        f"the shared camera model",
                        "check its detection in corners.png (another board, a partial or "
                        "mislabelled grid, blur), or give it its own intrinsics "
                        "(intrinsics: per-camera, >= 2 views per camera)"))
    return problems
