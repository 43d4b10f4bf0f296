"""The paper's published synthetic-validation numbers, for side-by-side comparison.

Transcribed from the paper: Table 1 (synthetic validation metrics by condition),
Table S2 ("Regional summary statistics (median) for displacement and stress across
sweep settings", ground-truth rows: max-median ROI displacement, mm, and stress proxy,
MPa, of the five ROIs for the 1-5 mm lattice pulls) and Table S3 (agreement with and
without SCF). They are *reference values*: the synthetic phantom's pull is fitted to
Table S2's ground-truth response (docs/synthetic.md), the generated docs set our results
beside Tables 1 and S3 (docs/benchmark.md); never results of ours.
"""

from __future__ import annotations

import numpy as np

ROI_NAMES = ("R1", "R2", "R3", "R4", "R5")
PULL_MAGNITUDES_MM = (1.0, 2.0, 3.0, 4.0, 5.0)

#: Table S2, GT rows: max-median displacement (mm), shape (ROI, pull magnitude).
TABLE_S2_GT_DISPLACEMENT_MM = np.array([
    [1.023, 2.046, 3.068, 4.091, 5.114],
    [0.956, 1.912, 2.868, 3.823, 4.779],
    [0.302, 0.604, 0.906, 1.208, 1.510],
    [0.596, 1.193, 1.789, 2.385, 2.981],
    [0.821, 1.642, 2.463, 3.284, 4.105],
])
#: Table S2, GT rows: max-median stress proxy (MPa), shape (ROI, pull magnitude).
TABLE_S2_GT_STRESS_MPA = np.array([
    [0.005, 0.009, 0.014, 0.018, 0.023],
    [0.007, 0.015, 0.022, 0.029, 0.036],
    [0.010, 0.021, 0.031, 0.042, 0.052],
    [0.010, 0.022, 0.034, 0.046, 0.059],
    [0.008, 0.016, 0.024, 0.033, 0.041],
])
#: Table S2, "Ours" rows (the paper's reconstruction): displacement (mm), (ROI, pull).
TABLE_S2_OURS_DISPLACEMENT_MM = np.array([
    [0.999, 2.040, 3.074, 4.116, 5.079],
    [0.922, 1.925, 2.791, 3.731, 4.750],
    [0.275, 0.507, 0.789, 1.004, 1.458],
    [0.639, 1.114, 1.847, 2.416, 2.999],
    [0.724, 1.400, 2.250, 3.021, 3.507],
])
#: Table S2, "Ours" rows: stress proxy (MPa), shape (ROI, pull magnitude).
TABLE_S2_OURS_STRESS_MPA = np.array([
    [0.006, 0.010, 0.016, 0.017, 0.022],
    [0.009, 0.015, 0.025, 0.037, 0.034],
    [0.015, 0.023, 0.038, 0.045, 0.058],
    [0.016, 0.026, 0.040, 0.052, 0.064],
    [0.012, 0.021, 0.033, 0.042, 0.052],
])
for _table in (TABLE_S2_GT_DISPLACEMENT_MM, TABLE_S2_GT_STRESS_MPA, TABLE_S2_OURS_DISPLACEMENT_MM,
               TABLE_S2_OURS_STRESS_MPA):
    _table.setflags(write=False)


def gt_displacement_per_mm() -> np.ndarray:
    """Table S2's GT displacement per mm of nominal pull (its 1 mm column), shape (5,)."""
    return TABLE_S2_GT_DISPLACEMENT_MM[:, 0].copy()


def gt_stress_at(magnitude_mm: float) -> np.ndarray:
    """Table S2's GT stress proxy (MPa), shape (5,), at one of the tabulated pulls (mm)."""
    try:
        column = PULL_MAGNITUDES_MM.index(float(magnitude_mm))
    except ValueError:
        raise ValueError(f"Table S2 tabulates pulls of {PULL_MAGNITUDES_MM} mm, "
                         f"not {magnitude_mm}") from None
    return TABLE_S2_GT_STRESS_MPA[:, column].copy()


#: Table 1: condition -> (CD mm, CD_norm, Delta CD_rel, precision at 1 mm, displacement
#: error mm, displacement error %, stress bias MPa); the errors are mean absolute values.
TABLE_1 = {
    "Bulk": (1.881, 3.152, 0.085, 0.919, 0.091, 0.64, 0.018),
    "1 mm": (1.815, 3.041, 0.139, 0.970, 0.047, 7.17, 0.004),
    "2 mm": (1.752, 2.937, 0.100, 0.967, 0.094, 7.82, 0.004),
    "3 mm": (1.738, 2.912, 0.114, 0.964, 0.087, 4.98, 0.007),
    "4 mm": (1.745, 2.924, 0.100, 0.972, 0.164, 7.38, 0.007),
    "5 mm": (1.714, 2.872, 0.105, 0.968, 0.190, 5.28, 0.006),
}
TABLE_1_COLUMNS = ("cd_mm", "cd_norm", "delta_cd_rel", "precision", "displacement_error_mm_abs",
                   "displacement_error_pct_abs", "stress_bias_mpa_abs")

#: Table S3: (metric, condition) -> (slope, intercept, R^2, BA bias, lower LoA, upper LoA),
#: over the 25 pull ROI pairs; units mm or MPa as the metric says (keys as in our
#: tables/scf_ablation.csv; the paper labels the second metric "Stress proxy (MPa)").
TABLE_S3 = {
    ("Displacement (mm)", "w/ SCF"): (0.987, -0.112, 0.992, -0.142, -0.385, 0.100),
    ("Displacement (mm)", "w/o SCF"): (0.986, -0.108, 0.991, -0.140, -0.388, 0.107),
    ("Stress (MPa)", "w/ SCF"): (1.068, 0.002, 0.969, 0.004, -0.002, 0.010),
    ("Stress (MPa)", "w/o SCF"): (1.083, 0.008, 0.964, 0.010, 0.003, 0.016),
}
TABLE_S3_COLUMNS = ("slope", "intercept", "r2", "ba_bias", "lower_loa", "upper_loa")


def table_s2_gt(rois, magnitudes_mm) -> dict[str, np.ndarray]:
    """Table S2's GT rows for the given ROIs and pulls.

    Parameters
    ----------
    rois : sequence of str, length R
    magnitudes_mm : sequence of float, length M

    Returns
    -------
    reference : dict
        ``"displacement"`` (mm) and ``"stress"`` (MPa), each shape (R, M); NaN for an
        ROI or pull the paper does not tabulate.
    """
    out = {}
    for key, table in (("displacement", TABLE_S2_GT_DISPLACEMENT_MM),
                       ("stress", TABLE_S2_GT_STRESS_MPA)):
        values = np.full((len(rois), len(magnitudes_mm)), np.nan)
        for i, roi in enumerate(rois):
            for j, m in enumerate(magnitudes_mm):
                if roi in ROI_NAMES and float(m) in PULL_MAGNITUDES_MM:
                    values[i, j] = table[ROI_NAMES.index(roi), PULL_MAGNITUDES_MM.index(float(m))]
        out[key] = values
    return out


def gt_pull_response(per_roi, rois=None) -> tuple[list[float], list[str], dict[str, np.ndarray]]:
    """Our ground-truth response to the pull sweep, from the per-ROI validation rows.

    Parameters
    ----------
    per_roi : pandas.DataFrame
        Rows of ``validation/<trial>_rois.csv`` (``condition``, ``magnitude_mm``, ``roi``,
        ``gt_displacement_mm``, ``gt_stress_mpa``); only ``condition == "pull"`` is used.
    rois : sequence of str, optional
        Row order; default the order the ROIs first appear in.

    Returns
    -------
    magnitudes_mm : list of float
        The sweep's pulls, increasing (empty without pull rows).
    rois : list of str
    response : dict
        ``"displacement"`` (mm) and ``"stress"`` (MPa), each shape (R, M); NaN where a
        pull lacks the ROI.
    """
    pulls = per_roi[per_roi["condition"] == "pull"]
    pulls = pulls.assign(magnitude_mm=pulls["magnitude_mm"].astype(float))
    magnitudes = sorted(set(pulls["magnitude_mm"]))
    rois = list(dict.fromkeys(pulls["roi"])) if rois is None else list(rois)
    response = {key: pulls.pivot_table(index="roi", columns="magnitude_mm", values=column,
                                       aggfunc="first").reindex(index=rois, columns=magnitudes)
                .to_numpy(dtype=np.float64)
                for key, column in (("displacement", "gt_displacement_mm"),
                                    ("stress", "gt_stress_mpa"))}
    return magnitudes, rois, response
