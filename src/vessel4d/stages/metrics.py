"""Metrics stages: per-ROI displacement and stress proxy (``metrics.h5``, ``metrics.csv``,
``summary.csv``) and the study summary.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from vessel4d import metrics
from vessel4d.metrics import OnsetSettings, StressSettings
from vessel4d.errors import InputError
from vessel4d.io import read_artifact, write_artifact
from vessel4d.io.regions import read_rois
from vessel4d.stages.common import VARIANTS, WHOLE_VESSEL, PathLike, log, write_csv


def _roi_indices(rest, rois, rois_path, edges):
    indices = []
    for roi in rois:
        if roi.name == WHOLE_VESSEL:
            raise InputError(f"{rois_path}: ROI name {WHOLE_VESSEL!r} is reserved")
        if roi.is_vertex_set:
            members, distances = metrics.vertex_set_roi(rest, roi.vertices_mm,
                                                        tolerance_mm=roi.tolerance_mm)
            far = np.flatnonzero(distances > roi.tolerance_mm)
            if far.size:
                k = int(far[0])
                raise InputError(
                    f"{rois_path}: ROI {roi.name!r}: vertices_mm[{k}] "
                    f"{list(roi.vertices_mm[k])} is {distances[k]:.2f} mm from the nearest "
                    f"graph vertex (tolerance_mm {roi.tolerance_mm}); {far.size} of "
                    f"{len(distances)} positions match no vertex: was the ROI picked on "
                    f"another trial's graph?")
        else:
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
    auto_onset: bool = OnsetSettings.auto_onset,
    baseline_frames: int = OnsetSettings.baseline_frames,
    noise_k: float = OnsetSettings.noise_k,
    min_frames: int = OnsetSettings.min_frames,
    primary_variant: str = "scf",
) -> None:
    """Edge stretch, stress proxy, surface strain and their ROI summaries.

    Writes ``metrics.h5`` (both variants) and, for ``primary_variant``, the tables
    ``metrics.csv`` (roi, frame, time_s, displacement_median_mm, stress_median_mpa,
    strain_median) and ``summary.csv`` (one row per ROI plus the ``whole_vessel`` row).
    The strain of an ROI is the median over its triangles (all three vertices inside)
    of the maximum principal Green-Lagrange strain E1; an ROI without a triangle has
    no strain (NaN, peak frame -1, a warning).

    With ``auto_onset`` the pullback onset (:func:`vessel4d.metrics.pullback_onset` on the
    primary variant's whole-vessel median displacement) is logged, stored in
    ``metrics.h5`` (attributes ``onset_frame``, ``onset_s``) and added to every row of
    ``summary.csv`` (``onset_frame``, ``onset_s``; -1 and empty when not found). Nothing
    is cut or shifted: the ROI series keep frame 0 as their reference.
    """
    if primary_variant not in VARIANTS:
        raise InputError(f"primary_variant must be one of {VARIANTS}, got {primary_variant!r}")
    tr = read_artifact(tracks, "tracks")
    rois = read_rois(rois_path)
    edges, faces, time_s = tr["edges"], tr["faces"], tr["time_s"]
    rest = tr["raw/vertices"][0]
    members = _roi_indices(rest, rois, rois_path, edges)
    face_counts = [int(metrics.roi_face_mask(faces, m).sum()) for m in members]
    for roi, count in zip(rois, face_counts):
        if count == 0:
            log.warning("%s: ROI %r has no surface triangle with all three vertices inside: "
                        "no strain for it (enlarge radius_mm)", rois_path, roi.name)
    data = {
        "time_s": time_s, "edges": edges, "rest_positions": rest,
        "roi_names": [r.name for r in rois], "roi_labels": [r.label for r in rois],
        "roi_centers_mm": np.array([r.center_mm for r in rois]),
        "roi_is_vertex_set": [r.is_vertex_set for r in rois],
        "roi_radius_mm": np.array([r.radius_mm for r in rois]),
        "roi_membership": np.stack([np.isin(np.arange(len(rest)), m) for m in members]),
        "roi_edge_counts": [int(metrics.roi_edge_mask(edges, m).sum()) for m in members],
        "faces": faces, "roi_face_counts": face_counts,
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
        principal, area_ratio = metrics.surface_strain(vertices, faces)
        roi_e = np.stack([metrics.roi_strain(principal[..., 0], faces, m) for m in members])
        e_peaks = [metrics.max_median_or_nan(series) for series in roi_e]
        whole_e = (np.median(principal[..., 0], axis=1) if len(faces)
                   else np.full(len(time_s), np.nan))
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
            f"{variant}/principal_strains": principal,
            f"{variant}/area_ratio": area_ratio,
            f"{variant}/strain_median": roi_e,
            f"{variant}/max_median_max_principal_strain": [v for v, _ in e_peaks],
            f"{variant}/strain_peak_frame": [f for _, f in e_peaks],
            f"{variant}/whole_strain_median": whole_e,
        })
    peak_value, peak_frame = metrics.max_median(
        data[f"{primary_variant}/whole_displacement_median_mm"])
    log.info("whole-vessel peak frame %d (median displacement %.3f mm)", peak_frame, peak_value)
    onset = {}
    if auto_onset:
        frame = metrics.pullback_onset(
            data[f"{primary_variant}/whole_displacement_median_mm"],
            baseline_frames=baseline_frames, noise_k=noise_k, min_frames=min_frames)
        if frame is None:
            log.warning("%s: no pullback onset found (the whole-vessel median displacement "
                        "never leaves the noise band of frames 1..%d)", tracks, baseline_frames)
            onset = {"onset_frame": -1, "onset_s": float("nan")}
        else:
            onset = {"onset_frame": frame, "onset_s": float(time_s[frame])}
            log.info("pullback onset: frame %d (t = %.3f s)", frame, time_s[frame])
    write_artifact(
        out_h5, "metrics", data,
        params={"youngs_modulus_mpa": youngs_modulus_mpa, "poisson_ratio": poisson_ratio,
                "primary_variant": primary_variant, "auto_onset": auto_onset,
                "baseline_frames": baseline_frames, "noise_k": noise_k,
                "min_frames": min_frames},
        inputs={"tracks": tracks, "rois": rois_path},
        attrs={"primary_variant": primary_variant, "peak_frame": peak_frame, **onset},
    )
    _write_tables(data, primary_variant, time_s, out_csv, out_summary, onset)


def _write_tables(data, variant, time_s, out_csv, out_summary, onset):
    names = list(data["roi_names"]) + [WHOLE_VESSEL]
    labels = list(data["roi_labels"]) + ["whole vessel"]
    disp = np.vstack([data[f"{variant}/displacement_median_mm"],
                      data[f"{variant}/whole_displacement_median_mm"]])
    stress = np.vstack([data[f"{variant}/stress_median_mpa"],
                        data[f"{variant}/whole_stress_median_mpa"]])
    strain = np.vstack([data[f"{variant}/strain_median"],
                        data[f"{variant}/whole_strain_median"]])
    n_frames = len(time_s)
    per_frame = pd.DataFrame({
        "roi": np.repeat(names, n_frames),
        "frame": np.tile(np.arange(n_frames), len(names)),
        "time_s": np.tile(time_s, len(names)),
        "displacement_median_mm": disp.ravel(),
        "stress_median_mpa": stress.ravel(),
        "strain_median": strain.ravel(),
    })
    d_peaks = [metrics.max_median(series) for series in disp]
    s_peaks = [metrics.max_median(series) for series in stress]
    e_peaks = [metrics.max_median_or_nan(series) for series in strain]
    summary = pd.DataFrame({
        "roi": names,
        "max_median_displacement_mm": [v for v, _ in d_peaks],
        "displacement_peak_frame": [f for _, f in d_peaks],
        "max_median_stress_mpa": [v for v, _ in s_peaks],
        "stress_peak_frame": [f for _, f in s_peaks],
        "max_median_max_principal_strain": [v for v, _ in e_peaks],
        "strain_peak_frame": [f for _, f in e_peaks],
        "label": labels,
        "n_vertices": [int(m.sum()) for m in data["roi_membership"]]
        + [len(data["rest_positions"])],
        "n_edges": list(data["roi_edge_counts"]) + [len(data["edges"])],
        "n_faces": list(data["roi_face_counts"]) + [len(data["faces"])],
        "variant": variant,
    })
    for key, value in onset.items():
        summary[key] = value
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
