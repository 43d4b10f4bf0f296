"""Tests of vessel4d.validation: Chamfer / F-score / temporal metrics and agreement.

Expected values come from brute force (full pairwise distance matrices with
scipy.spatial.distance.cdist), scipy.stats.linregress, or hand cases with
exactly representable distances.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from scipy.stats import linregress

from vessel4d.validation import (
    bland_altman,
    chamfer,
    directed_distances,
    frame_to_frame_cd,
    linear_agreement,
    median_spacing,
    precision_recall_fscore,
    temporal_cd_disagreement,
)

# ----------------------------------------------------------------------- helpers


def plane_grid(n: int = 6, pitch: float = 1.0, z: float = 0.0) -> np.ndarray:
    """An n x n grid in the plane z = const with the given pitch (mm)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return np.column_stack([pitch * i.ravel(), pitch * j.ravel(), np.full(n * n, z)]).astype(float)


def brute_directed(p: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = cdist(p, g)
    return d.min(axis=1), d.min(axis=0)


def brute_cd(p: np.ndarray, g: np.ndarray) -> float:
    a, b = brute_directed(p, g)
    return a.mean() + b.mean()


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


# -------------------------------------------------------------------- distances


def test_directed_and_chamfer_match_brute_force(rng):
    for n_p, n_g in [(1, 1), (1, 40), (37, 53), (200, 150)]:
        p = rng.normal(size=(n_p, 3)) * 3.0
        g = rng.normal(size=(n_g, 3)) * 3.0 + 0.5
        d_pg, d_gp = directed_distances(p, g)
        ref_pg, ref_gp = brute_directed(p, g)
        assert d_pg.shape == (n_p,) and d_gp.shape == (n_g,)
        np.testing.assert_allclose(d_pg, ref_pg, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d_gp, ref_gp, rtol=1e-12, atol=1e-12)
        cd = chamfer(p, g)
        assert set(cd) == {"p2g", "g2p", "symmetric"}
        assert all(isinstance(v, float) for v in cd.values())
        assert cd["p2g"] == pytest.approx(ref_pg.mean(), rel=1e-12)
        assert cd["g2p"] == pytest.approx(ref_gp.mean(), rel=1e-12)
        # Eq. 9 is the SUM of the directed means, not their average.
        assert cd["symmetric"] == pytest.approx(ref_pg.mean() + ref_gp.mean(), rel=1e-12)


def test_chamfer_is_symmetric_in_its_arguments(rng):
    p, g = rng.normal(size=(30, 3)), rng.normal(size=(45, 3))
    a, b = chamfer(p, g), chamfer(g, p)
    assert a["p2g"] == pytest.approx(b["g2p"])
    assert a["symmetric"] == pytest.approx(b["symmetric"])


def test_chamfer_shifted_plane_grid():
    # Grid pitch 1 mm shifted 0.3 mm along the plane normal: every nearest
    # neighbour is the point straight across.
    g = plane_grid(6, 1.0)
    p = g + np.array([0.0, 0.0, 0.3])
    cd = chamfer(p, g)
    assert cd["p2g"] == pytest.approx(0.3, abs=1e-12)
    assert cd["g2p"] == pytest.approx(0.3, abs=1e-12)
    assert cd["symmetric"] == pytest.approx(0.6, abs=1e-12)


def test_identical_sets_give_zero_cd_and_perfect_fscore(rng):
    g = rng.normal(size=(80, 3))
    cd = chamfer(g, g.copy())
    assert cd == {"p2g": 0.0, "g2p": 0.0, "symmetric": 0.0}
    assert precision_recall_fscore(g, g) == (1.0, 1.0, 1.0)


def test_accepts_lists_and_integer_arrays():
    cd = chamfer([[0, 0, 0], [1, 0, 0]], np.array([[0, 0, 2]], dtype=np.int32))
    # p2g: (2 + sqrt 5) / 2; g2p: 2.
    assert cd["symmetric"] == pytest.approx((2 + np.sqrt(5)) / 2 + 2)


def test_large_chamfer_matches_brute_force_on_a_subsample(rng):
    p = rng.uniform(0, 50, size=(50_000, 3))
    g = rng.uniform(0, 50, size=(50_000, 3))
    cd = chamfer(p, g)
    # Cross-check a subsample against brute force.
    sub = p[:500]
    d_pg, _ = directed_distances(sub, g)
    np.testing.assert_allclose(d_pg, cdist(sub, g).min(axis=1), rtol=1e-12)
    assert cd["symmetric"] > 0


# ------------------------------------------------------- precision / recall / F


def test_fscore_matches_brute_force(rng):
    p = rng.normal(size=(120, 3)) * 2.0
    g = rng.normal(size=(90, 3)) * 2.0
    for tau in (0.3, 0.7, 1.0, 2.5):
        ref_pg, ref_gp = brute_directed(p, g)
        prec, rec = np.mean(ref_pg < tau), np.mean(ref_gp < tau)
        f = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
        got = precision_recall_fscore(p, g, tau_mm=tau)
        assert got == pytest.approx((prec, rec, f), abs=1e-12)


def test_precision_threshold_is_strict():
    # Distances 0.25 and 0.5 are exact in binary floating point.
    g = np.array([[0.0, 0.0, 0.0]])
    p = np.array([[0.0, 0.0, 0.25], [0.0, 0.0, 0.5]])
    d_pg, d_gp = directed_distances(p, g)
    assert d_pg.tolist() == [0.25, 0.5] and d_gp.tolist() == [0.25]
    prec, rec, f = precision_recall_fscore(p, g, tau_mm=0.5)
    assert prec == 0.5  # the point at exactly tau does not count
    assert rec == 1.0
    assert f == pytest.approx(2 * 0.5 * 1.0 / 1.5)
    # At tau = 0.25 nothing counts: P + R = 0 -> F = 0 (no division by zero).
    assert precision_recall_fscore(p, g, tau_mm=0.25) == (0.0, 0.0, 0.0)


def test_fscore_zero_when_far_apart():
    g = plane_grid(4)
    p = g + np.array([0.0, 0.0, 5.0])
    assert precision_recall_fscore(p, g) == (0.0, 0.0, 0.0)


def test_subsampled_prediction_has_lower_recall_than_precision():
    # Paper's explanation of recall < precision: an accurate but sparse
    # reconstruction (every fourth GT point, pitch 0.25 mm grid, tau 0.2 mm).
    g = plane_grid(20, 0.25)
    p = g[::4]
    prec, rec, f = precision_recall_fscore(p, g, tau_mm=0.2)
    assert prec == 1.0
    assert rec == pytest.approx(0.25)
    assert rec < prec
    assert f == pytest.approx(2 * 0.25 / 1.25)


def test_default_tau_is_1mm(rng):
    p, g = rng.normal(size=(50, 3)), rng.normal(size=(60, 3))
    assert precision_recall_fscore(p, g) == precision_recall_fscore(p, g, tau_mm=1.0)


@pytest.mark.parametrize("tau", [0.0, -1.0, np.nan, np.inf])
def test_fscore_rejects_bad_tau(tau):
    with pytest.raises(ValueError, match="tau_mm"):
        precision_recall_fscore(plane_grid(2), plane_grid(2), tau_mm=tau)


# ------------------------------------------------------------------- spacing


def test_median_spacing_regular_grid_equals_pitch():
    assert median_spacing(plane_grid(7, 0.8)) == pytest.approx(0.8, abs=1e-12)
    i, j, k = np.meshgrid(*[np.arange(4)] * 3, indexing="ij")
    cube = 1.5 * np.column_stack([i.ravel(), j.ravel(), k.ravel()]).astype(float)
    assert median_spacing(cube) == pytest.approx(1.5, abs=1e-12)


def test_median_spacing_matches_brute_force(rng):
    x = rng.normal(size=(101, 3))
    d = cdist(x, x)
    np.fill_diagonal(d, np.inf)  # nearest OTHER point
    assert median_spacing(x) == pytest.approx(np.median(d.min(axis=1)), rel=1e-12)


def test_median_spacing_duplicates_count_as_zero():
    x = np.array([[0.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [5.0, 0, 0], [7.0, 0, 0]])
    # Nearest-other distances: 0, 0, 0, 2, 2 -> median 0.
    assert median_spacing(x) == 0.0
    assert median_spacing([[0.0, 0, 0], [0.0, 0, 0]]) == 0.0


def test_median_spacing_needs_two_points():
    with pytest.raises(ValueError, match="at least 2"):
        median_spacing([[0.0, 0.0, 0.0]])


# ------------------------------------------------------------------ temporal


def moving_frames(base: np.ndarray, steps: list[float]) -> list[np.ndarray]:
    """Frames of ``base`` translated along z by the cumulative ``steps`` (mm)."""
    offsets = np.concatenate([[0.0], np.cumsum(steps)])
    return [base + np.array([0.0, 0.0, o]) for o in offsets]


def test_frame_to_frame_cd_matches_brute_force(rng):
    frames = [rng.normal(size=(n, 3)) for n in (20, 35, 28, 40)]  # N varies per frame
    cd = frame_to_frame_cd(frames)
    assert cd.shape == (3,)
    ref = [brute_cd(frames[t], frames[t + 1]) for t in range(3)]
    np.testing.assert_allclose(cd, ref, rtol=1e-12)
    stacked = rng.normal(size=(5, 30, 3))
    np.testing.assert_allclose(
        frame_to_frame_cd(stacked), [brute_cd(stacked[t], stacked[t + 1]) for t in range(4)],
        rtol=1e-12,
    )


def test_temporal_identical_motion_gives_zero():
    g = moving_frames(plane_grid(5), [0.1, 0.2, 0.05])
    delta, rel = temporal_cd_disagreement(g, [f.copy() for f in g])
    assert delta == 0.0 and rel == 0.0
    # A constant offset of the reconstruction leaves its motion unchanged.
    p = [f + np.array([10.0, 0.0, 0.0]) for f in g]
    delta, rel = temporal_cd_disagreement(np.stack(p), np.stack(g))
    assert delta == pytest.approx(0.0, abs=1e-12)


def test_temporal_two_frames_hand_case():
    base = plane_grid(5)  # pitch 1 mm: a 0.25 / 0.125 mm normal shift keeps straight-across NNs
    gt = moving_frames(base, [0.25])  # CD_gt = 0.5
    pred = moving_frames(base, [0.125])  # CD_pred = 0.25
    delta, rel = temporal_cd_disagreement(pred, gt)
    assert delta == pytest.approx(abs(0.25 - 0.5), abs=1e-12)
    assert rel == pytest.approx(0.25 / 0.5, abs=1e-12)


def test_temporal_matches_definition(rng):
    gt = [rng.normal(size=(40, 3)) for _ in range(6)]
    pred = [f + rng.normal(scale=0.1, size=f.shape) for f in gt]
    cd_p = np.array([brute_cd(pred[t], pred[t + 1]) for t in range(5)])
    cd_g = np.array([brute_cd(gt[t], gt[t + 1]) for t in range(5)])
    delta, rel = temporal_cd_disagreement(pred, gt)
    assert delta == pytest.approx(np.abs(cd_p - cd_g).sum() / 5, rel=1e-12)
    assert rel == pytest.approx(delta / np.median(cd_g), rel=1e-12)


def test_temporal_static_gt_raises():
    g = [plane_grid(3)] * 3
    p = moving_frames(plane_grid(3), [0.1, 0.1])
    with pytest.raises(ValueError, match="median frame-to-frame Chamfer.*gt_frames"):
        temporal_cd_disagreement(p, g)


def test_temporal_input_errors():
    g = moving_frames(plane_grid(3), [0.1, 0.1])
    with pytest.raises(ValueError, match="at least 2 frames"):
        temporal_cd_disagreement(g[:1], g[:1])
    with pytest.raises(ValueError, match="same number of frames"):
        temporal_cd_disagreement(g[:2], g)
    bad = [f.copy() for f in g]
    bad[1][0, 2] = np.nan
    with pytest.raises(ValueError, match=r"pred_frames\[1\].*NaN"):
        temporal_cd_disagreement(bad, g)
    with pytest.raises(ValueError, match=r"gt_frames\[2\] is empty"):
        temporal_cd_disagreement(g, [g[0], g[1], np.empty((0, 3))])
    with pytest.raises(ValueError, match=r"gt_frames must be a \(T, N, 3\) array"):
        temporal_cd_disagreement(g, plane_grid(3))  # a single (N, 3) array is not T frames
    with pytest.raises(ValueError, match="frames"):
        frame_to_frame_cd(g[:1])


# ----------------------------------------------------------- point-set errors


@pytest.mark.parametrize(
    "bad, what",
    [
        (np.empty((0, 3)), "empty"),
        (np.zeros((4, 2)), "shape"),
        (np.zeros(3), "shape"),
        (np.zeros((2, 4, 3)), "shape"),
        (np.array([[0.0, np.nan, 0.0]]), "NaN"),
        (np.array([[0.0, np.inf, 0.0]]), "NaN or inf"),
        ("abc", "array of points"),
    ],
)
def test_point_set_errors_name_the_argument(bad, what):
    good = plane_grid(2)
    with pytest.raises(ValueError, match=rf"^pred\b.*{what}"):
        chamfer(bad, good)
    with pytest.raises(ValueError, match=rf"^gt\b.*{what}"):
        directed_distances(good, bad)
    with pytest.raises(ValueError, match=r"^pred\b"):
        precision_recall_fscore(bad, good)
    with pytest.raises(ValueError, match=r"^points\b"):
        median_spacing(bad)


# ----------------------------------------------------------------- agreement


def test_linear_agreement_matches_linregress(rng):
    x = rng.uniform(0, 5, size=25)
    y = 0.9 * x + 0.3 + rng.normal(scale=0.2, size=25)
    slope, intercept, r2 = linear_agreement(x, y)
    ref = linregress(x, y)
    assert slope == pytest.approx(ref.slope, rel=1e-12)
    assert intercept == pytest.approx(ref.intercept, rel=1e-10, abs=1e-12)
    assert r2 == pytest.approx(ref.rvalue**2, rel=1e-12)
    # r2 = 1 - SS_res / SS_tot, by hand.
    res = y - (intercept + slope * x)
    assert r2 == pytest.approx(1 - (res @ res) / ((y - y.mean()) @ (y - y.mean())), rel=1e-12)


def test_linear_agreement_perfect_line():
    x = [0.5, 1.0, 2.0, 3.5, 4.0]
    slope, intercept, r2 = linear_agreement(x, list(x))
    assert slope == pytest.approx(1.0, abs=1e-14)
    assert intercept == pytest.approx(0.0, abs=1e-14)
    assert r2 == pytest.approx(1.0, abs=1e-14)
    assert linear_agreement([1.0, 2.0, 3.0], [3.0, 5.0, 7.0]) == pytest.approx((2.0, 1.0, 1.0))


def test_linear_agreement_errors():
    with pytest.raises(ValueError, match="at least 2"):
        linear_agreement([1.0], [1.0])
    with pytest.raises(ValueError, match="reference is constant"):
        linear_agreement([0.1, 0.1, 0.1], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="measured is constant"):
        linear_agreement([1.0, 2.0, 3.0], [0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match="same length"):
        linear_agreement([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="measured contains NaN"):
        linear_agreement([1.0, 2.0], [1.0, np.nan])
    with pytest.raises(ValueError, match="reference must be a 1-D"):
        linear_agreement(np.ones((2, 2)), [1.0, 2.0])


def test_bland_altman_hand_case():
    ref = np.array([10.0, 20.0, 30.0])
    meas = ref + np.array([1.0, 2.0, 3.0])  # differences 1, 2, 3
    bias, lo, hi = bland_altman(ref, meas, ddof=0)
    sd0 = np.sqrt(2.0 / 3.0)
    assert bias == pytest.approx(2.0)
    assert (lo, hi) == pytest.approx((2.0 - 1.96 * sd0, 2.0 + 1.96 * sd0))
    bias, lo, hi = bland_altman(ref, meas, ddof=1)  # SD = 1
    assert (bias, lo, hi) == pytest.approx((2.0, 2.0 - 1.96, 2.0 + 1.96))
    assert bland_altman(ref, meas) == bland_altman(ref, meas, ddof=1)  # default: textbook


def test_bland_altman_sign_and_random(rng):
    ref = rng.normal(size=40)
    meas = ref - 0.5 + rng.normal(scale=0.1, size=40)
    bias, lo, hi = bland_altman(ref, meas, ddof=0)
    d = meas - ref  # measured - reference
    assert bias == pytest.approx(d.mean()) and bias < 0
    assert hi - bias == pytest.approx(1.96 * d.std()) and bias - lo == pytest.approx(1.96 * d.std())


def test_bland_altman_errors():
    with pytest.raises(ValueError, match="ddof"):
        bland_altman([1.0, 2.0], [1.0, 2.5], ddof=2)
    with pytest.raises(ValueError, match="ddof"):
        bland_altman([1.0, 2.0], [1.0, 2.5], ddof=-1)
    with pytest.raises(ValueError, match="ddof"):
        bland_altman([1.0, 2.0, 3.0], [1.0, 2.5, 3.0], ddof=0.5)
    with pytest.raises(ValueError, match="reference contains NaN"):
        bland_altman([np.nan, 2.0], [1.0, 2.5])
    with pytest.raises(ValueError, match="at least 2"):
        bland_altman([], [])


def test_math_core_imports_nothing_heavy():
    import subprocess
    import sys

    code = (
        "import sys, vessel4d.validation;"
        "bad = [m for m in ('torch', 'cv2', 'h5py', 'snakemake', 'vessel4d.reconstruct')"
        " if m in sys.modules]; print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
