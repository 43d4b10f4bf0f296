"""The paper's synthetic-validation tables from per-trial validation results.

Inputs are the per-trial tables written by :func:`vessel4d.stages.validate_trial`
(one row per trial; one row per ROI). Every table keeps a ``source`` column: the
``oracle`` rows are a diagnostic of the analysis alone, never reconstruction results.

- Table 1 (:func:`synthetic_validation`): CD, CD_norm, Delta CD_rel, precision at
  1 mm, displacement error (mm, %) and stress bias per condition (mean absolute over the
  ROIs, as the paper, then the signed means).
- Table S1 (:func:`synthetic_validation_supp`): directed and symmetric CD, CD_norm,
  Delta CD (mm, rel) and P/R/F at tau = 1, 2, 3 mm.
- Table S2 (:func:`regional_summary`): GT vs ours max-median displacement and stress
  per ROI and pull magnitude.
- Table S3 (:func:`scf_ablation`): agreement (OLS slope, intercept, R^2; Bland-Altman
  bias and limits) with and without spatial coherence filtering, against the paper's
  ground truth and against the ground truth on the reconstruction's own graph.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from vessel4d.validation import bland_altman, linear_agreement

TAUS_MM = (1.0, 2.0, 3.0)

#: Table 1's ROI error columns: the paper's (mean absolute over the ROIs) first, then the
#: signed means (see :func:`vessel4d.validation.roi_errors`).
ROI_ERROR_COLUMNS = ("displacement_error_mm_abs", "displacement_error_pct_abs",
                     "stress_bias_mpa_abs", "strain_error_abs", "displacement_error_mm_signed",
                     "displacement_error_pct_signed", "stress_bias_mpa_signed",
                     "strain_error_signed")

_MAX_MEDIAN = ("max-median ROI {quantity}: the largest over frames of the median over the "
               "ROI's {members} (paper Eq. 11)")
#: What every column of the validation tables means: written under each LaTeX table and
#: to ``tables/columns.csv``. Table S2's per-pull columns are keyed by their prefix.
COLUMN_DEFINITIONS: dict[str, str] = {
    "source": "what was analysed: reconstruction (the 4DGS trajectories) or oracle (the "
              "true surface points with noise, a diagnostic of the analysis alone)",
    "trial": "trial name (trial sheet)",
    "condition": "Tables 1, S1: deformation (Bulk = rigid translation; n mm = nominal "
                 "pull); Table S3: the tracks (with or without SCF) and the ground truth "
                 "they are compared with (the paper's, on its mesh's edges, or 'GT on the "
                 "graph': the true motion of the reconstruction's own vertices, on its own "
                 "edges)",
    "n_frames": "frames of the trial; the temporal terms (delta_cd_mm, delta_cd_rel) are "
                "means over frame-to-frame steps and depend on the step size, so compare "
                "them at equal frame counts (the paper: about 111 per view, ~1000 frames "
                "over nine views)",
    "cd_p2g_mm": "mean distance from each reconstructed point to the nearest ground-truth "
                 "point at the last frame (mm)",
    "cd_g2p_mm": "mean distance from each ground-truth point to the nearest reconstructed "
                 "point at the last frame (mm)",
    "cd_mm": "symmetric Chamfer distance at the last frame, cd_p2g_mm + cd_g2p_mm (mm, "
             "paper Eq. 9)",
    "cd_norm": "cd_mm divided by the median nearest-neighbour spacing of the ground-truth "
               "surface samples at frame 0, gt_spacing_mm (dimensionless; the paper's "
               "definition, but our ground truth is sampled far more densely than the "
               "paper's, so the values are not comparable with its Table 1)",
    "cd_norm_recon": "cd_mm divided by the median nearest-neighbour spacing of the "
                     "reconstructed points at frame 0, recon_spacing_mm (dimensionless; "
                     "independent of the ground truth's sampling, the variant to read next "
                     "to the paper's CD_norm)",
    "gt_spacing_mm": "median nearest-neighbour spacing of the ground-truth surface samples "
                     "at frame 0 (mm)",
    "recon_spacing_mm": "median nearest-neighbour spacing of the reconstructed points at "
                        "frame 0 (mm)",
    "gap_max_mm": "largest distance from a ground-truth point to the nearest reconstructed "
                  "point at the last frame (mm; directed Hausdorff distance): 3 mm or more "
                  "means a patch of the vessel, a lost segment, without tracked vertices",
    "delta_cd_mm": "mean over frames t of |CD(P_t, P_t+1) - CD(G_t, G_t+1)|: temporal "
                   "Chamfer disagreement (mm)",
    "delta_cd_rel": "delta_cd_mm divided by the median ground-truth frame-to-frame CD "
                    "(dimensionless)",
    "precision": "fraction of reconstructed points closer than 1 mm (strict d < tau) to the "
                 "ground truth at the last frame",
    "tau_mm": "distance tolerance of precision, recall and F-score (mm)",
    "recall": "fraction of ground-truth points closer than tau_mm to the reconstruction at "
              "the last frame",
    "fscore": "harmonic mean of precision and recall at tau_mm",
    "displacement_error_mm_abs": "regional displacement error (paper Table 1): mean over "
                                 "the ROIs of |d_ours - d_GT|, d = "
                                 + _MAX_MEDIAN.format(quantity="displacement",
                                                      members="vertices") + " (mm)",
    "displacement_error_pct_abs": "mean over the ROIs that move in the ground truth of "
                                  "|d_ours - d_GT| / d_GT (%)",
    "stress_bias_mpa_abs": "stress bias (paper Table 1): mean over the ROIs of |s_ours - "
                           "s_GT|, s = " + _MAX_MEDIAN.format(
                               quantity="stress proxy", members="edges' |sigma|") + " (MPa)",
    "displacement_error_mm_signed": "mean over the ROIs of d_ours - d_GT (mm); errors of "
                                    "opposite sign cancel",
    "displacement_error_pct_signed": "mean over the moving ROIs of (d_ours - d_GT) / d_GT (%)",
    "stress_bias_mpa_signed": "mean over the ROIs of s_ours - s_GT (MPa); errors of opposite "
                              "sign cancel",
    "strain_error_abs": "surface-strain error (ours, not in the paper): mean over the ROIs "
                        "of |e_ours - e_GT|, e = " + _MAX_MEDIAN.format(
                            quantity="strain", members="triangles' maximum principal "
                            "Green-Lagrange strain E1") + ", GT on its mesh's triangles "
                        "(dimensionless)",
    "strain_error_signed": "mean over the ROIs of e_ours - e_GT (dimensionless); errors of "
                           "opposite sign cancel",
    "region": "ROI (R1-R5, docs/synthetic.md)",
    "method": "GT = ground-truth mesh graph; Ours = the analysed trajectories (SCF tracks)",
    "displacement_mm_": "max-median ROI displacement at the pull in the column name (mm)",
    "stress_mpa_": "max-median ROI stress proxy |sigma| at the pull in the column name (MPa)",
    "metric": "the agreed quantity: max-median ROI displacement, stress proxy or maximum "
              "principal surface strain E1",
    "n_pairs": "ROI x pull pairs in the agreement",
    "slope": "ordinary least-squares slope of Ours against GT",
    "intercept": "ordinary least-squares intercept of Ours against GT (units of the metric)",
    "r2": "coefficient of determination of that fit",
    "ba_bias": "Bland-Altman bias: mean of Ours - GT over the pairs",
    "lower_loa": "Bland-Altman lower limit of agreement: bias - 1.96 SD",
    "upper_loa": "Bland-Altman upper limit of agreement: bias + 1.96 SD",
}


def column_definition(column: str) -> str:
    """The definition of a validation-table column (KeyError: none written yet)."""
    if column in COLUMN_DEFINITIONS:
        return COLUMN_DEFINITIONS[column]
    for prefix in ("displacement_mm_", "stress_mpa_"):
        if column.startswith(prefix):
            return COLUMN_DEFINITIONS[prefix]
    raise KeyError(f"validation table column {column!r} has no definition "
                   "(vessel4d.tables.COLUMN_DEFINITIONS)")


def column_definitions(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """``table, column, definition`` for every column of ``tables`` (name -> table)."""
    return pd.DataFrame([{"table": name, "column": column,
                          "definition": column_definition(column)}
                         for name, table in tables.items() for column in table.columns])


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
        "n_frames": rows["n_frames"],
        "cd_mm": rows["cd_mm"], "cd_norm": rows["cd_norm"],
        "cd_norm_recon": rows["cd_norm_recon"], "delta_cd_rel": rows["delta_cd_rel"],
        "precision": rows["precision_1mm"],
        **{name: rows[name] for name in ROI_ERROR_COLUMNS},
    })


def synthetic_validation_supp(rows: pd.DataFrame, *, taus_mm=TAUS_MM) -> pd.DataFrame:
    """Table S1: three rows (tau = 1, 2, 3 mm) per trial."""
    out = []
    for _, row in _ordered(rows).iterrows():
        for tau in taus_mm:
            out.append({
                "source": row["source"], "trial": row["trial"],
                "condition": condition_label(row["condition"], row["magnitude_mm"]),
                "n_frames": row["n_frames"], "cd_p2g_mm": row["cd_p2g_mm"], "cd_g2p_mm": row["cd_g2p_mm"],
                "cd_mm": row["cd_mm"], "cd_norm": row["cd_norm"],
                "cd_norm_recon": row["cd_norm_recon"], "gt_spacing_mm": row["gt_spacing_mm"],
                "recon_spacing_mm": row["recon_spacing_mm"], "gap_max_mm": row["gap_max_mm"],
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


def agreement_pairs(roi_rows: pd.DataFrame, *, variant: str, quantity: str,
                    reference: str = "gt"):
    """(reference, measured, labels) over every ROI x pull of the pull trials.

    ``reference`` is ``"gt"`` (the ground truth on its mesh's edges, the paper's) or
    ``"graph_gt"`` (the ground truth carried by the reconstruction's own graph).
    """
    pulls = _pulls(roi_rows).sort_values(["magnitude_mm", "roi"], kind="stable")
    column = AGREEMENT_COLUMNS[quantity]
    labels = [f"{r} {m:g}mm" for r, m in zip(pulls["roi"], pulls["magnitude_mm"])]
    return (pulls[f"{reference}_{column}"].to_numpy(), pulls[f"{variant}_{column}"].to_numpy(),
            labels)


#: Table S3's references: column prefix -> condition suffix. The paper's is the ground
#: truth on its mesh's edges; the second, ours, is the true motion of the graph's own
#: vertices on its own edges (vessel4d.validation.trial.gt_on_graph_roi_max_medians), so
#: its agreement measures the reconstruction alone, without the edge-set difference.
AGREEMENT_REFERENCES = {"gt": "", "graph_gt": ", GT on the graph"}

#: Table S3's quantities: name -> (per-ROI column suffix, the metric column's label).
AGREEMENT_QUANTITIES = {"displacement": ("displacement_mm", "Displacement (mm)"),
                        "stress": ("stress_mpa", "Stress (MPa)"),
                        "strain": ("strain", "Strain E1 (-)")}
AGREEMENT_COLUMNS = {name: column for name, (column, _) in AGREEMENT_QUANTITIES.items()}


def scf_ablation(roi_rows: pd.DataFrame, *, ddof: int = 0) -> pd.DataFrame:
    """Table S3: agreement of max-median ROI values (displacement, stress proxy and, ours,
    surface strain) with and without SCF, against the paper's ground truth and (where the rows carry it, ``graph_gt_*``) against the ground
    truth on the reconstruction's own graph (:data:`AGREEMENT_REFERENCES`).

    ``ddof`` is the Bland-Altman SD's delta degrees of freedom (the paper's numbers
    use the population SD, 0).
    """
    out = []
    pulls = _pulls(roi_rows)

    def complete(reference, quantities):
        columns = [f"{prefix}_{AGREEMENT_COLUMNS[quantity]}" for quantity in quantities
                   for prefix in (reference, "scf", "raw")]
        return set(columns) <= set(pulls.columns) and pulls[columns].notna().to_numpy().all()

    def available(reference, quantity):
        # A reference some pair lacks (older rows; NaN: motion not known off the surface)
        # is left out as a whole, and the strain where an ROI has no triangle, rather
        # than compared over fewer pairs.
        return complete(reference, ("displacement", "stress")) and complete(reference,
                                                                            (quantity,))

    for source, group in pulls.groupby("source", sort=True):
        for reference in AGREEMENT_REFERENCES:
            for quantity, (_, metric) in AGREEMENT_QUANTITIES.items():
                if not available(reference, quantity):
                    continue
                for variant, label in (("scf", "w/ SCF"), ("raw", "w/o SCF")):
                    ref, meas, _ = agreement_pairs(group, variant=variant, quantity=quantity,
                                                   reference=reference)
                    slope, intercept, r2 = linear_agreement(ref, meas)
                    bias, lower, upper = bland_altman(ref, meas, ddof=ddof)
                    out.append({"source": source,
                                "metric": metric,
                                "condition": label + AGREEMENT_REFERENCES[reference],
                                "n_pairs": len(ref), "slope": slope, "intercept": intercept,
                                "r2": r2, "ba_bias": bias, "lower_loa": lower,
                                "upper_loa": upper})
    return pd.DataFrame(out)


# Text-mode LaTeX for every character that is special or that the default (OT1) font
# would print as another glyph (| as a dash, < and > as inverted punctuation).
_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#",
                  "$": r"\$", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                  "^": r"\textasciicircum{}", "|": r"\textbar{}", "<": r"\textless{}",
                  ">": r"\textgreater{}"}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(char, char) for char in str(text))


def to_booktabs(table: pd.DataFrame, *, caption: str, label: str, digits: int = 3,
                definitions: bool = False) -> str:
    """LaTeX ``table`` with a booktabs ``tabular`` (numbers to ``digits`` decimals) and,
    with ``definitions``, every column's definition (:func:`column_definition`) in a
    note under it."""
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
    lines += [r"    \bottomrule", r"  \end{tabular}"]
    if definitions:
        notes = "; ".join(f"{_latex_escape(c)}: {_latex_escape(column_definition(c))}"
                          for c in table.columns)
        lines += [r"  \par\smallskip", rf"  {{\footnotesize {notes}.\par}}"]
    lines += [r"\end{table}", ""]
    return "\n".join(lines)
