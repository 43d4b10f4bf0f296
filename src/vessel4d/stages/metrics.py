"""Metrics stages: per-ROI displacement and stress proxy (``metrics.h5``, ``metrics.csv``,
``summary.csv``) and the study summary.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from vessel4d import metrics
from vessel4d.metrics import StressSettings
from vessel4d.errors import InputError
from vessel4d.io import read_artifact, write_artifact
from vessel4d.io.regions import read_rois
from vessel4d.stages.common import VARIANTS, WHOLE_VESSEL, PathLike, log, write_csv


def _roi_indices(rest, rois, rois_path, edges):
    indices = []
    for roi in rois:
        if roi.name == WHOLE_VESSEL:
            raise InputError(f"{rois_path}: ROI name {WHOLE_VESSEL!r} is reserved")
        members = metrics.sphere_roi(rest, roi.center_mm, roi.radius_mm)
        if members.size == 0:
            nearest = float(np.min(np.linalg.norm(rest - np.asarray(roi.center_mm), axis=1)))
            raise InputError(
                f"{rois_path}: ROI {roi.name!r} (centre {list(roi.center_mm)} mm, radius "
                f"{roi.radius_mm} mm) contains no graph vertex; the nearest vertex is "
                f"{nearest:.2f} mm from its centre: is the ROI outside the vessel?")
        if not metrics.roi_edge_mask(edges, members).any():
            raise InputError(
                f"{rois_path}: ROI {roi.name!r} contains {members.size} vertices but no edge "
                f"with both endpoints inside; enlarge radius_mm")
        indices.append(members)
    return indices


def compute_metrics(
    tracks: PathLike,
    rois_path: PathLike,
    out_h5: PathLike,
    out_csv: PathLike,
    out_summary: PathLike,
    *,
    youngs_modulus_mpa: float = StressSettings.youngs_modulus_mpa,
    poisson_ratio: float = StressSettings.poisson_ratio,
    primary_variant: str = "scf",
) -> None:
    """Edge stretch, stress proxy and ROI displacement/stress summaries.

    Writes ``metrics.h5`` (both variants) and, for ``primary_variant``, the tables
    ``metrics.csv`` (roi, frame, time_s, displacement_median_mm, stress_median_mpa)
    and ``summary.csv`` (one row per ROI plus the ``whole_vessel`` row).
    """
    if primary_variant not in VARIANTS:
        raise InputError(f"primary_variant must be one of {VARIANTS}, got {primary_variant!r}")
    tr = read_artifact(tracks, "tracks")
    rois = read_rois(rois_path)
    edges, time_s = tr["edges"], tr["time_s"]
    rest = tr["raw/vertices"][0]
    members = _roi_indices(rest, rois, rois_path, edges)
    data = {
        "time_s": time_s, "edges": edges, "rest_positions": rest,
        "roi_names": [r.name for r in rois], "roi_labels": [r.label for r in rois],
        "roi_centers_mm": np.array([r.center_mm for r in rois]),
        "roi_radius_mm": np.array([r.radius_mm for r in rois]),
        "roi_membership": np.stack([np.isin(np.arange(len(rest)), m) for m in members]),
        "roi_edge_counts": [int(metrics.roi_edge_mask(edges, m).sum()) for m in members],
    }
    for variant in VARIANTS:
        vertices = tr[f"{variant}/vertices"]
        stretch = metrics.edge_stretch(vertices, edges)
        stress = metrics.neo_hookean_stress(stretch, youngs_modulus_mpa=youngs_modulus_mpa,
                                            poisson_ratio=poisson_ratio)
        disp = np.stack([metrics.roi_displacement(vertices, m, name=r.name)
                         for r, m in zip(rois, members)])
        roi_s = np.stack([metrics.roi_stress(stress, edges, m, name=r.name)
                          for r, m in zip(rois, members)])
        d_peaks = [metrics.max_median(series) for series in disp]
        s_peaks = [metrics.max_median(series) for series in roi_s]
        vertex_disp = metrics.vertex_displacement(vertices)
        data.update({
            f"{variant}/vertex_displacement_mm": vertex_disp,
            f"{variant}/edge_stretch": stretch,
            f"{variant}/edge_stress_mpa": stress,
            f"{variant}/displacement_median_mm": disp,
            f"{variant}/stress_median_mpa": roi_s,
            f"{variant}/max_median_displacement_mm": [v for v, _ in d_peaks],
            f"{variant}/displacement_peak_frame": [f for _, f in d_peaks],
            f"{variant}/max_median_stress_mpa": [v for v, _ in s_peaks],
            f"{variant}/stress_peak_frame": [f for _, f in s_peaks],
            f"{variant}/whole_displacement_median_mm": np.median(vertex_disp, axis=1),
            f"{variant}/whole_stress_median_mpa": np.median(np.abs(stress), axis=1),
        })
    peak_value, peak_frame = metrics.max_median(
        data[f"{primary_variant}/whole_displacement_median_mm"])
    log.info("whole-vessel peak frame %d (median displacement %.3f mm)", peak_frame, peak_value)
    write_artifact(
        out_h5, "metrics", data,
        params={"youngs_modulus_mpa": youngs_modulus_mpa, "poisson_ratio": poisson_ratio,
                "primary_variant": primary_variant},
        inputs={"tracks": tracks, "rois": rois_path},
        attrs={"primary_variant": primary_variant, "peak_frame": peak_frame},
    )
    _write_tables(data, primary_variant, time_s, out_csv, out_summary)


def _write_tables(data, variant, time_s, out_csv, out_summary):
    names = list(data["roi_names"]) + [WHOLE_VESSEL]
    labels = list(data["roi_labels"]) + ["whole vessel"]
    disp = np.vstack([data[f"{variant}/displacement_median_mm"],
                      data[f"{variant}/whole_displacement_median_mm"]])
    stress = np.vstack([data[f"{variant}/stress_median_mpa"],
                        data[f"{variant}/whole_stress_median_mpa"]])
    n_frames = len(time_s)
    per_frame = pd.DataFrame({
        "roi": np.repeat(names, n_frames),
        "frame": np.tile(np.arange(n_frames), len(names)),
        "time_s": np.tile(time_s, len(names)),
        "displacement_median_mm": disp.ravel(),
        "stress_median_mpa": stress.ravel(),
    })
    d_peaks = [metrics.max_median(series) for series in disp]
    s_peaks = [metrics.max_median(series) for series in stress]
    summary = pd.DataFrame({
        "roi": names,
        "max_median_displacement_mm": [v for v, _ in d_peaks],
        "displacement_peak_frame": [f for _, f in d_peaks],
        "max_median_stress_mpa": [v for v, _ in s_peaks],
        "stress_peak_frame": [f for _, f in s_peaks],
        "label": labels,
        "n_vertices": [int(m.sum()) for m in data["roi_membership"]]
        + [len(data["rest_positions"])],
        "n_edges": list(data["roi_edge_counts"]) + [len(data["edges"])],
        "variant": variant,
    })
    write_csv(per_frame, out_csv)
    write_csv(summary, out_summary)


def study_summary(summaries: Sequence[PathLike], trials: Iterable[str],
                  conditions: Iterable[str], out: PathLike) -> None:
    """Concatenate per-trial ``summary.csv`` tables with trial and condition columns."""
    tables = []
    for path, trial, condition in zip(summaries, trials, conditions, strict=True):
        table = pd.read_csv(path)
        table.insert(0, "condition", condition)
        table.insert(0, "trial", trial)
        tables.append(table)
    write_csv(pd.concat(tables, ignore_index=True), out)
