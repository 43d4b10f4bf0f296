"""Validation stages: a trial and its curation suggestions against the ground truth, the
validation tables and the cross-condition heatmap table.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from vessel4d.errors import InputError
from vessel4d.graph.curation import apply_curation
from vessel4d.io import atomic_path, read_artifact
from vessel4d.io.regions import read_rois
from vessel4d.metrics import StressSettings
from vessel4d.stages.common import PathLike, log, write_csv


def validate_trial(
    tracks: PathLike,
    metrics_path: PathLike,
    gt_path: PathLike,
    rois_path: PathLike,
    out_csv: PathLike,
    out_rois_csv: PathLike,
    *,
    trial: str,
    source: str,
    youngs_modulus_mpa: float = StressSettings.youngs_modulus_mpa,
    poisson_ratio: float = StressSettings.poisson_ratio,
) -> None:
    """Validate one trial against its synthetic ground truth.

    Writes one row (``out_csv``: condition, magnitude, geometric metrics at the last
    frame, temporal disagreement, P/R/F at 1, 2, 3 mm, ROI errors of the primary
    variant (displacement, stress proxy, surface strain), median and 90th percentile
    of its |sigma_e| over the graph edges at the last frame) and the per-ROI max-median table (``out_rois_csv``: displacement, stress
    proxy and max principal strain of GT (its mesh's triangles), raw and SCF, and
    the ground truth on the graph's own vertices and edges, ``graph_gt_*``:
    :func:`vessel4d.validation.trial.gt_on_graph_roi_max_medians`; NaN where the trial's
    true motion is not known away from its surface samples).
    ``source`` names the reconstruction source (e.g. ``oracle``) in both tables.
    """
    from vessel4d.validation import trial as vt

    tr = read_artifact(tracks, "tracks")
    result = read_artifact(metrics_path, "metrics")
    gt = read_artifact(gt_path, "synthetic-gt")
    rois = read_rois(rois_path)
    names = list(result["roi_names"])
    if names != [r.name for r in rois]:
        raise InputError(f"{metrics_path}: ROIs {names} differ from {rois_path}")
    listed = [r.name for r in rois if r.is_vertex_set]
    if listed:
        raise InputError(f"{rois_path}: ROIs {listed} are vertex sets; the ground truth on "
                         f"the phantom's mesh needs sphere ROIs (center_mm, radius_mm)")
    if len(tr["time_s"]) != len(gt["time_s"]):
        raise InputError(f"{tracks}: {len(tr['time_s'])} frames, but {gt_path} has "
                         f"{len(gt['time_s'])}")
    variant = result.attrs["primary_variant"]
    row = {"trial": trial, "condition": gt.attrs["condition"],
           "magnitude_mm": gt.attrs["magnitude_mm"], "source": source, "variant": variant,
           "n_frames": len(gt["time_s"])}
    row.update(vt.geometric_metrics(tr[f"{variant}/vertices"], gt["surface/points"]))
    gt_disp, gt_stress = vt.gt_roi_max_medians(
        gt["mesh/vertices"], gt["mesh/edges"], rois, youngs_modulus_mpa=youngs_modulus_mpa,
        poisson_ratio=poisson_ratio)
    true_vertices = vt.true_trajectories(result["rest_positions"], gt.attrs["condition"],
                                         gt.attrs["magnitude_mm"], gt["surface/points"])
    gt_strain = vt.gt_roi_max_median_strains(gt["mesh/vertices"], gt["mesh/faces"], rois)
    if true_vertices is None:
        log.warning("%s: the condition's known motion does not reproduce the ground truth's "
                    "samples: no ground truth on the graph (graph_gt_* columns NaN)", gt_path)
        graph_disp = graph_stress = graph_strain = np.full(len(names), np.nan)
    else:
        graph_disp, graph_stress = vt.gt_on_graph_roi_max_medians(
            true_vertices, result["edges"], result["roi_membership"],
            youngs_modulus_mpa=youngs_modulus_mpa, poisson_ratio=poisson_ratio)
        graph_strain = vt.roi_max_median_strains(true_vertices, result["faces"],
                                                 result["roi_membership"])
    row.update(vt.roi_errors(gt_disp, result[f"{variant}/max_median_displacement_mm"],
                             gt_stress, result[f"{variant}/max_median_stress_mpa"],
                             gt_strain=gt_strain,
                             strain=result[f"{variant}/max_median_max_principal_strain"]))
    # The bulk control's statistic (Fig. 5): a rigid motion should leave every edge unloaded.
    last_stress = np.abs(result[f"{variant}/edge_stress_mpa"][-1])
    row.update({"edge_stress_median_mpa": float(np.median(last_stress)),
                "edge_stress_p90_mpa": float(np.percentile(last_stress, 90))})
    per_roi = pd.DataFrame({
        "trial": trial, "condition": row["condition"], "magnitude_mm": row["magnitude_mm"],
        "source": source,
        "roi": names,
        "gt_displacement_mm": gt_disp,
        "scf_displacement_mm": result["scf/max_median_displacement_mm"],
        "raw_displacement_mm": result["raw/max_median_displacement_mm"],
        "gt_stress_mpa": gt_stress,
        "scf_stress_mpa": result["scf/max_median_stress_mpa"],
        "raw_stress_mpa": result["raw/max_median_stress_mpa"],
        "graph_gt_displacement_mm": graph_disp,
        "graph_gt_stress_mpa": graph_stress,
        "gt_strain": gt_strain,
        "scf_strain": result["scf/max_median_max_principal_strain"],
        "raw_strain": result["raw/max_median_max_principal_strain"],
        "graph_gt_strain": graph_strain,
    })
    log.info("validation (%s, %s tracks): CD %.3f mm, precision@1mm %.3f, displacement "
             "error %.3f mm (mean absolute over the ROIs)", source, variant, row["cd_mm"],
             row["precision_1mm"], row["displacement_error_mm_abs"])
    write_csv(pd.DataFrame([row]), out_csv)
    write_csv(per_roi, out_rois_csv)


#: Tables of the synthetic validation: file stem -> (builder, caption, label).
_TABLES = {
    "synthetic_validation": ("synthetic_validation", "Synthetic validation metrics by "
                             "deformation condition (Table 1)", "tab:synthetic_validation"),
    "synthetic_validation_supp": ("synthetic_validation_supp", "Directed and symmetric "
                                  "Chamfer terms, temporal disagreement and overlap "
                                  "statistics (Table S1)", "tab:synthetic_validation_supp"),
    "regional_summary": ("regional_summary", "Max-median ROI displacement (mm) and stress "
                         "proxy (MPa), GT vs ours, per pull (Table S2)", "tab:regional_summary"),
    "scf_ablation": ("scf_ablation", "Agreement with and without spatial coherence "
                     "filtering (Table S3)", "tab:scf_ablation_compare"),
}


def validation_tables(rows: Sequence[PathLike], roi_rows: Sequence[PathLike], out_dir: PathLike,
                      *, ddof: int = 0) -> None:
    """Tables 1, S1, S2 and S3 as CSV and LaTeX (booktabs) in ``out_dir``, and
    ``columns.csv`` (table, column, definition) for every column of them.

    ``ddof`` is the Bland-Altman SD's delta degrees of freedom (paper: 0).
    """
    from vessel4d import tables

    trials = pd.concat([pd.read_csv(p) for p in rows], ignore_index=True)
    per_roi = pd.concat([pd.read_csv(p) for p in roi_rows], ignore_index=True)
    sources = ", ".join(sorted(set(trials["source"])))
    built = {
        "synthetic_validation": tables.synthetic_validation(trials),
        "synthetic_validation_supp": tables.synthetic_validation_supp(trials),
        "regional_summary": tables.regional_summary(per_roi),
        "scf_ablation": tables.scf_ablation(per_roi, ddof=ddof),
    }
    out = Path(out_dir)
    write_csv(tables.column_definitions(built), out / "columns.csv")
    for stem, table in built.items():
        _, caption, label = _TABLES[stem]
        write_csv(table, out / f"{stem}.csv")
        caption = f"{caption}; SYNTHETIC data, reconstruction source: {sources}"
        if "oracle" in sources:
            caption += " (oracle = diagnostic of the analysis alone, not a reconstruction)"
        with atomic_path(out / f"{stem}.tex") as tmp:
            Path(tmp).write_text(tables.to_booktabs(table, caption=caption, label=label,
                                                    definitions=True),
                                 encoding="utf-8")


def cross_condition_metrics(tracks: Sequence[PathLike], gts: Sequence[PathLike],
                            labels: Sequence[str], out_csv: PathLike) -> None:
    """Reconstruction of condition i against the ground truth of condition j.

    For every pair (i, j): symmetric CD and F-score at 1 mm at the last frame and
    the temporal Chamfer disagreement over all frames (the paper's Fig. 7 heatmaps;
    the diagonal is the matched comparison).
    """
    from vessel4d.validation import (chamfer, precision_recall_fscore,
                                     temporal_cd_disagreement)

    preds = [read_artifact(path, "tracks")["scf/vertices"] for path in tracks]
    truths = [read_artifact(path, "synthetic-gt")["surface/points"] for path in gts]
    rows = []
    for i, pred in enumerate(preds):
        for j, truth in enumerate(truths):
            if len(pred) != len(truth):
                raise InputError(f"{tracks[i]} and {gts[j]} have different frame counts "
                                 f"({len(pred)} vs {len(truth)})")
            rows.append({"reconstruction": labels[i], "ground_truth": labels[j],
                         "cd_mm": chamfer(pred[-1], truth[-1])["symmetric"],
                         "delta_cd_mm": temporal_cd_disagreement(pred, truth)[0],
                         "fscore_1mm": precision_recall_fscore(pred[-1], truth[-1])[2]})
    write_csv(pd.DataFrame(rows), out_csv)


def validate_curation(graph_path: PathLike, suggestions: PathLike, gt_path: PathLike,
                      out_csv: PathLike, *, trial: str, outside_tolerance_mm: float = 0.5,
                      lumen_tolerance_mm: float = 0.5) -> None:
    """Score automatic curation suggestions against a synthetic trial's true surface.

    Each edge of the uncurated graph is labelled from the true t = 0 phantom
    (:func:`vessel4d.validation.curation.label_edges`) and the suggestions are
    applied exactly as the curate stage would; the CSV gives, per label, how many
    edges there are and how many the suggestions remove.
    """
    from vessel4d.io.regions import read_curation
    from vessel4d.validation.curation import curation_scores, face_normals, label_edges

    g = read_artifact(graph_path, "graph")
    gt = read_artifact(gt_path, "synthetic-gt")
    rest, edges = g["rest_positions"], np.sort(g["edges"].astype(np.int64), axis=1)
    normals = face_normals(gt["mesh/vertices"][0], gt["mesh/faces"])[gt["surface/face_index"]]
    labels = label_edges(rest, edges, gt["surface/points"][0], normals,
                         outside_tolerance_mm=outside_tolerance_mm,
                         lumen_tolerance_mm=lumen_tolerance_mm)
    result = apply_curation(rest, edges, read_curation(suggestions))
    # The curated edges in the uncurated graph's vertex indices.
    kept = {tuple(e) for e in np.sort(result.kept_vertices[result.edges], axis=1).tolist()}
    removed = np.array([tuple(e) not in kept for e in edges.tolist()], dtype=bool)
    table = curation_scores(labels, removed)
    table.insert(0, "trial", trial)
    table["vertices"] = len(rest)
    table["vertices_removed"] = len(rest) - len(result.kept_vertices)
    write_csv(table, out_csv)


def auto_curation_table(tables: Sequence[PathLike], out_csv: PathLike) -> None:
    """Stack the per-trial curation scores (:func:`validate_curation`) into one table."""
    if not tables:
        raise InputError("auto_curation_table: no per-trial curation scores given")
    write_csv(pd.concat([pd.read_csv(path) for path in tables], ignore_index=True), out_csv)
