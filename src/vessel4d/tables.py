"""The paper's synthetic-validation tables from per-trial validation results.

Inputs are the per-trial tables written by :func:`vessel4d.stages.validate_trial`
(one row per trial; one row per ROI). Every table keeps a ``source`` column: the
``oracle`` rows are a diagnostic of the analysis alone, never reconstruction results.

- Table 1 (:func:`synthetic_validation`): CD, CD_norm, Delta CD_rel, precision at
  1 mm, displacement error (mm, %) and stress bias per condition.
- Table S1 (:func:`synthetic_validation_supp`): directed and symmetric CD, CD_norm,
  Delta CD (mm, rel) and P/R/F at tau = 1, 2, 3 mm.
- Table S2 (:func:`regional_summary`): GT vs ours max-median displacement and stress
  per ROI and pull magnitude.
- Table S3 (:func:`scf_ablation`): agreement (OLS slope, intercept, R^2; Bland-Altman
  bias and limits) with and without spatial coherence filtering.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from vessel4d.validation import bland_altman, linear_agreement

TAUS_MM = (1.0, 2.0, 3.0)


def condition_label(condition: str, magnitude_mm: float) -> str:
    """``Bulk`` for the translation control, ``n mm`` for pulls, else the name."""
    if condition == "bulk":
        return "Bulk"
    if condition == "pull":
        return f"{magnitude_mm:g} mm"
    return f"{condition} {magnitude_mm:g} mm"


def _ordered(rows: pd.DataFrame) -> pd.DataFrame:
    rank = rows["condition"].map({"bulk": 0, "pull": 1}).fillna(2)
    rows = rows.assign(_rank=rank).sort_values(["source", "_rank", "condition", "magnitude_mm",
                                               "trial"], kind="stable")
    return rows.drop(columns="_rank").reset_index(drop=True)


def synthetic_validation(rows: pd.DataFrame) -> pd.DataFrame:
    """Table 1: one row per trial (sources kept apart)."""
    rows = _ordered(rows)
    return pd.DataFrame({
        "source": rows["source"], "trial": rows["trial"],
        "condition": [condition_label(c, m) for c, m in zip(rows["condition"], rows["magnitude_mm"])],
        "cd_mm": rows["cd_mm"], "cd_norm": rows["cd_norm"], "delta_cd_rel": rows["delta_cd_rel"],
        "precision": rows["precision_1mm"],
        "displacement_error_mm": rows["displacement_error_mm"],
        "displacement_error_pct": rows["displacement_error_pct"],
        "stress_bias_mpa": rows["stress_bias_mpa"],
        "displacement_error_mm_abs": rows["displacement_error_mm_abs"],
        "stress_bias_mpa_abs": rows["stress_bias_mpa_abs"],
    })


def synthetic_validation_supp(rows: pd.DataFrame, *, taus_mm=TAUS_MM) -> pd.DataFrame:
    """Table S1: three rows (tau = 1, 2, 3 mm) per trial."""
    out = []
    for _, row in _ordered(rows).iterrows():
        for tau in taus_mm:
            out.append({
                "source": row["source"], "trial": row["trial"],
                "condition": condition_label(row["condition"], row["magnitude_mm"]),
                "cd_p2g_mm": row["cd_p2g_mm"], "cd_g2p_mm": row["cd_g2p_mm"],
                "cd_mm": row["cd_mm"], "cd_norm": row["cd_norm"],
                "delta_cd_mm": row["delta_cd_mm"], "delta_cd_rel": row["delta_cd_rel"],
                "tau_mm": tau, "precision": row[f"precision_{tau:g}mm"],
                "recall": row[f"recall_{tau:g}mm"], "fscore": row[f"fscore_{tau:g}mm"],
            })
    return pd.DataFrame(out)


def _pulls(roi_rows: pd.DataFrame) -> pd.DataFrame:
    pulls = roi_rows[roi_rows["condition"] == "pull"]
    if pulls.empty:
        raise ValueError("no pull-condition trials: the regional and agreement tables need them")
    return pulls


def regional_summary(roi_rows: pd.DataFrame, *, variant: str = "scf") -> pd.DataFrame:
    """Table S2: rows ROI x method (GT, Ours), columns displacement and stress per pull."""
    pulls = _pulls(roi_rows)
    out = []
    for (source, roi), group in pulls.groupby(["source", "roi"], sort=True):
        group = group.sort_values("magnitude_mm")
        for method, prefix in (("GT", "gt"), ("Ours", variant)):
            record = {"source": source, "region": roi, "method": method}
            for _, r in group.iterrows():
                record[f"displacement_mm_{r['magnitude_mm']:g}mm"] = r[f"{prefix}_displacement_mm"]
            for _, r in group.iterrows():
                record[f"stress_mpa_{r['magnitude_mm']:g}mm"] = r[f"{prefix}_stress_mpa"]
            out.append(record)
    return pd.DataFrame(out)


def agreement_pairs(roi_rows: pd.DataFrame, *, variant: str, quantity: str):
    """(reference, measured, labels) over every ROI x pull of the pull trials."""
    pulls = _pulls(roi_rows).sort_values(["magnitude_mm", "roi"], kind="stable")
    column = {"displacement": "displacement_mm", "stress": "stress_mpa"}[quantity]
    labels = [f"{r} {m:g}mm" for r, m in zip(pulls["roi"], pulls["magnitude_mm"])]
    return (pulls[f"gt_{column}"].to_numpy(), pulls[f"{variant}_{column}"].to_numpy(), labels)


def scf_ablation(roi_rows: pd.DataFrame, *, ddof: int = 0) -> pd.DataFrame:
    """Table S3: agreement of max-median ROI values with and without SCF.

    ``ddof`` is the Bland-Altman SD's delta degrees of freedom (the paper's numbers
    use the population SD, 0).
    """
    out = []
    for source, group in _pulls(roi_rows).groupby("source", sort=True):
        for quantity, unit in (("displacement", "mm"), ("stress", "MPa")):
            for variant, label in (("scf", "w/ SCF"), ("raw", "w/o SCF")):
                ref, meas, _ = agreement_pairs(group, variant=variant, quantity=quantity)
                slope, intercept, r2 = linear_agreement(ref, meas)
                bias, lower, upper = bland_altman(ref, meas, ddof=ddof)
                out.append({"source": source, "metric": f"{quantity.capitalize()} ({unit})",
                            "condition": label, "n_pairs": len(ref), "slope": slope,
                            "intercept": intercept, "r2": r2, "ba_bias": bias,
                            "lower_loa": lower, "upper_loa": upper})
    return pd.DataFrame(out)


def _latex_escape(text: str) -> str:
    return (str(text).replace("\\", r"\textbackslash{}").replace("&", r"\&").replace("%", r"\%")
            .replace("_", r"\_").replace("#", r"\#"))


def to_booktabs(table: pd.DataFrame, *, caption: str, label: str, digits: int = 3) -> str:
    """LaTeX ``table`` with a booktabs ``tabular`` (numbers to ``digits`` decimals)."""
    def cell(value):
        if isinstance(value, (float, np.floating)):
            return "--" if not np.isfinite(value) else f"{value:.{digits}f}"
        return _latex_escape(value)

    columns = "".join("r" if pd.api.types.is_numeric_dtype(t) else "l" for t in table.dtypes)
    lines = [r"\begin{table}[htbp]", r"  \centering",
             f"  \\caption{{{_latex_escape(caption)}}}", f"  \\label{{{label}}}",
             f"  \\begin{{tabular}}{{{columns}}}", r"    \toprule",
             "    " + " & ".join(_latex_escape(c) for c in table.columns) + r" \\",
             r"    \midrule"]
    lines += ["    " + " & ".join(cell(v) for v in row) + r" \\"
              for row in table.itertuples(index=False)]
    lines += [r"    \bottomrule", r"  \end{tabular}", r"\end{table}", ""]
    return "\n".join(lines)
