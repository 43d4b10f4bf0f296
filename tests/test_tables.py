"""Validation tables from per-trial rows: layout, values, agreement, LaTeX."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from vessel4d import tables


def _trial_rows():
    rows = []
    for condition, magnitude in (("pull", 2.0), ("bulk", 14.0), ("pull", 1.0)):
        row = {"trial": f"t_{condition}_{magnitude:g}", "condition": condition,
               "magnitude_mm": magnitude, "source": "oracle", "variant": "scf", "n_frames": 12,
               "cd_p2g_mm": 0.1, "cd_g2p_mm": 0.6, "cd_mm": 0.7, "cd_norm": 7.0,
               "cd_norm_recon": 2.0, "gt_spacing_mm": 0.1, "recon_spacing_mm": 0.35,
               "gap_max_mm": 1.2, "delta_cd_mm": 0.01, "delta_cd_rel": 0.5, "displacement_error_mm_signed": 0.01,
               "displacement_error_mm_abs": 0.02, "displacement_error_pct_signed": 1.0,
               "displacement_error_pct_abs": 2.0, "stress_bias_mpa_signed": -0.01,
               "stress_bias_mpa_abs": 0.01, "strain_error_abs": 0.003,
               "strain_error_signed": -0.002}
        for tau in (1, 2, 3):
            row.update({f"precision_{tau}mm": 0.9 + tau / 100, f"recall_{tau}mm": 0.5 + tau / 10,
                        f"fscore_{tau}mm": 0.6})
        rows.append(row)
    return pd.DataFrame(rows)


def _roi_rows():
    rng = np.random.default_rng(0)
    rows = []
    for magnitude in (1.0, 2.0, 3.0):
        for roi in ("R1", "R2"):
            gt_d, gt_s = magnitude * (1 if roi == "R1" else 0.5), 0.01 * magnitude
            rows.append({"trial": f"p{magnitude:g}", "condition": "pull", "magnitude_mm": magnitude,
                         "source": "oracle", "roi": roi, "gt_displacement_mm": gt_d,
                         "scf_displacement_mm": gt_d + rng.normal(0, 0.01),
                         "raw_displacement_mm": gt_d + rng.normal(0, 0.02),
                         "gt_stress_mpa": gt_s, "scf_stress_mpa": gt_s * 1.1,
                         "raw_stress_mpa": gt_s * 1.2 + 0.001,
                         "gt_strain": 0.02 * gt_d, "scf_strain": 0.02 * gt_d * 0.9 + 0.001,
                         "raw_strain": 0.02 * gt_d * 0.8})
    return pd.DataFrame(rows)


def test_table1_orders_bulk_first_then_pulls():
    t1 = tables.synthetic_validation(_trial_rows())
    assert list(t1["condition"]) == ["Bulk", "1 mm", "2 mm"]
    assert t1["precision"].tolist() == pytest.approx([0.91] * 3)
    # The paper's columns (mean absolute over the ROIs) before the signed means.
    assert list(t1.columns[-8:]) == ["displacement_error_mm_abs", "displacement_error_pct_abs",
                                     "stress_bias_mpa_abs", "strain_error_abs",
                                     "displacement_error_mm_signed",
                                     "displacement_error_pct_signed", "stress_bias_mpa_signed",
                                     "strain_error_signed"]
    assert t1["stress_bias_mpa_signed"].tolist() == pytest.approx([-0.01] * 3)


def test_every_column_of_every_table_is_defined():
    built = {"synthetic_validation": tables.synthetic_validation(_trial_rows()),
             "synthetic_validation_supp": tables.synthetic_validation_supp(_trial_rows()),
             "regional_summary": tables.regional_summary(_roi_rows()),
             "scf_ablation": tables.scf_ablation(_roi_rows())}
    defs = tables.column_definitions(built)
    assert len(defs) == sum(len(t.columns) for t in built.values())
    assert defs["definition"].str.len().min() > 10
    row = defs[(defs.table == "regional_summary") & (defs.column == "stress_mpa_3mm")].iloc[0]
    assert "stress proxy" in row["definition"]
    assert "mean over the ROIs of |d_ours - d_GT|" in tables.column_definition(
        "displacement_error_mm_abs")
    with pytest.raises(KeyError, match="no definition"):
        tables.column_definition("mystery")


def test_table_s1_has_three_taus_per_trial():
    s1 = tables.synthetic_validation_supp(_trial_rows())
    assert len(s1) == 9 and s1["tau_mm"].tolist()[:3] == [1.0, 2.0, 3.0]
    assert s1["recall"].tolist()[:3] == pytest.approx([0.6, 0.7, 0.8])


def test_regional_summary_pivots_gt_and_ours():
    s2 = tables.regional_summary(_roi_rows())
    assert list(s2["method"]) == ["GT", "Ours", "GT", "Ours"]
    assert s2.loc[0, "displacement_mm_3mm"] == pytest.approx(3.0)
    assert s2.loc[2, "stress_mpa_2mm"] == pytest.approx(0.02)


def test_scf_ablation_matches_scipy_and_hand_bland_altman():
    rows = _roi_rows()
    s3 = tables.scf_ablation(rows, ddof=0)
    assert list(s3["condition"]) == ["w/ SCF", "w/o SCF"] * 3
    assert list(s3["metric"]) == (["Displacement (mm)"] * 2 + ["Stress (MPa)"] * 2
                                  + ["Strain E1 (-)"] * 2)
    strain = s3[(s3.metric == "Strain E1 (-)") & (s3.condition == "w/ SCF")].iloc[0]
    # scf = 0.9 gt + 0.001 exactly.
    assert strain["slope"] == pytest.approx(0.9) and strain["intercept"] == pytest.approx(0.001)
    assert strain["r2"] == pytest.approx(1.0)
    raw_stress = s3[(s3.metric == "Stress (MPa)") & (s3.condition == "w/o SCF")].iloc[0]
    ref, meas = rows["gt_stress_mpa"].to_numpy(), rows["raw_stress_mpa"].to_numpy()
    fit = stats.linregress(ref, meas)
    assert raw_stress["slope"] == pytest.approx(fit.slope) and raw_stress["r2"] == pytest.approx(fit.rvalue**2)
    d = meas - ref
    assert raw_stress["ba_bias"] == pytest.approx(d.mean())
    assert raw_stress["upper_loa"] == pytest.approx(d.mean() + 1.96 * d.std(ddof=0))
    assert raw_stress["n_pairs"] == 6


def test_scf_ablation_against_the_ground_truth_on_the_graph():
    """Rows with the graph's own ground truth get four more agreement rows, each fitted
    against that column; rows where it is missing (NaN) get none."""
    rows = _roi_rows()
    rows["graph_gt_displacement_mm"] = rows["gt_displacement_mm"] * 0.9
    rows["graph_gt_stress_mpa"] = rows["gt_stress_mpa"] * 2.0
    s3 = tables.scf_ablation(rows, ddof=0)
    # No graph_gt_strain column: the graph's reference gets no strain rows.
    assert list(s3["condition"]) == (["w/ SCF", "w/o SCF"] * 3
                                     + ["w/ SCF, GT on the graph", "w/o SCF, GT on the graph"] * 2)
    row = s3[(s3.metric == "Stress (MPa)") & (s3.condition == "w/ SCF, GT on the graph")].iloc[0]
    # scf = 1.1 gt = 0.55 graph_gt: slope 0.55 exactly, R^2 1.
    assert row["slope"] == pytest.approx(0.55) and row["r2"] == pytest.approx(1.0)
    ref, meas = rows["graph_gt_displacement_mm"].to_numpy(), rows["raw_displacement_mm"].to_numpy()
    row = s3[(s3.metric == "Displacement (mm)") & (s3.condition == "w/o SCF, GT on the graph")].iloc[0]
    assert row["slope"] == pytest.approx(stats.linregress(ref, meas).slope)
    assert row["ba_bias"] == pytest.approx((meas - ref).mean())
    rows["graph_gt_strain"] = rows["gt_strain"]
    assert len(tables.scf_ablation(rows)) == 12
    rows.loc[1, "scf_strain"] = np.nan  # an ROI without triangles: no strain rows at all
    assert "Strain E1 (-)" not in set(tables.scf_ablation(rows)["metric"])
    rows.loc[0, "graph_gt_stress_mpa"] = np.nan
    assert list(tables.scf_ablation(rows)["condition"]) == ["w/ SCF", "w/o SCF"] * 2


def test_booktabs_latex():
    tex = tables.to_booktabs(tables.synthetic_validation(_trial_rows()), caption="Table 1 & more",
                             label="tab:x", definitions=True)
    assert r"\toprule" in tex and r"\midrule" in tex and r"\bottomrule" in tex
    assert r"Table 1 \& more" in tex and r"\label{tab:x}" in tex
    assert "0.700" in tex and r"cd\_mm" in tex
    # Every column's definition in a note under the table.
    assert r"cd\_norm: cd\_mm divided by the median nearest-neighbour spacing" in tex
    note = tex.index(r"stress\_bias\_mpa\_abs: stress bias (paper Table 1)")
    assert tex.index(r"\bottomrule") < note < tex.index(r"\end{table}")
    assert r"{\footnotesize " in tex


def test_validation_tables_stage_writes_the_definitions(tmp_path):
    from vessel4d.stages.validate import validation_tables

    trials, rois = tmp_path / "t.csv", tmp_path / "r.csv"
    _trial_rows().to_csv(trials, index=False)
    _roi_rows().to_csv(rois, index=False)
    validation_tables([trials], [rois], tmp_path / "tables")
    columns = pd.read_csv(tmp_path / "tables" / "columns.csv")
    table1 = pd.read_csv(tmp_path / "tables" / "synthetic_validation.csv")
    assert list(columns[columns.table == "synthetic_validation"]["column"]) == list(table1.columns)
    assert set(columns["table"]) == {"synthetic_validation", "synthetic_validation_supp",
                                     "regional_summary", "scf_ablation"}
    tex = (tmp_path / "tables" / "scf_ablation.tex").read_text()
    assert "ba\\_bias: Bland-Altman bias" in tex and "SYNTHETIC data" in tex


def test_latex_escape_of_every_special_character():
    assert tables._latex_escape(r"a\b & |x| < 3 {y} 50% _ ~^$#>") == (
        r"a\textbackslash{}b \& \textbar{}x\textbar{} \textless{} 3 \{y\} 50\% \_ "
        r"\textasciitilde{}\textasciicircum{}\$\#\textgreater{}")
