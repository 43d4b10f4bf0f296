"""Workflow stages: read artifacts, call the array core, write artifacts.

Each function here is what one Snakemake rule (through its thin ``script:``
adapter) and the CLI call. They take paths and keyword parameters, do all file
access through :mod:`vessel4d.io`, and record their parameters and the SHA-256 of
their inputs in the artifacts they write.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from vessel4d import graph, metrics
from vessel4d.errors import InputError
from vessel4d.io import atomic_path, read_artifact, write_artifact
from vessel4d.io.importers import load_trajectories
from vessel4d.io.regions import read_curation, read_rois

log = logging.getLogger("vessel4d")

PathLike = str | os.PathLike

#: Name of the whole-vessel row in the metrics and summary tables.
WHOLE_VESSEL = "whole_vessel"
VARIANTS = ("raw", "scf")


def import_trajectories(
    source: PathLike,
    out: PathLike,
    *,
    source_format: str,
    mm_per_unit: float = 1.0,
    fps: float | None = None,
) -> None:
    """Import a reconstruction export into a ``trajectories`` artifact.

    Parameters
    ----------
    source : path-like
        File or folder, as ``source_format`` requires.
    out : path-like
        Destination ``trajectories.h5``.
    source_format : {"trajectories-h5", "ply-4dgs", "npy-xyzrgb"}
    mm_per_unit : float
        World units -> mm.
    fps : float, optional
        Frame rate (Hz); required by the formats that carry no frame times.
    """
    data = load_trajectories(source, source_format, mm_per_unit=mm_per_unit, fps=fps)
    n_frames, n_points, _ = data["positions"].shape
    log.info("imported %s (%s): %d frames x %d primitives", source, source_format,
             n_frames, n_points)
    write_artifact(
        out, "trajectories", data,
        params={"source_format": source_format, "mm_per_unit": mm_per_unit, "fps": fps},
        inputs={"source": source},
        attrs={"source_format": source_format},
    )


def _primitives_at_t0(trajectories: PathLike) -> dict:
    """Frame 0 of a ``trajectories`` artifact, read without loading the other frames.

    Returns ``positions`` (N, 3) mm, ``colors`` (N, 3), and ``opacity`` (N,) and
    ``valid`` (N,) or None where the file has none.
    """
    from vessel4d.io import open_artifact

    with open_artifact(trajectories, "trajectories") as traj:
        opacity, valid = traj.get("opacity"), traj.get("valid")
        return {"positions": traj["positions"][0], "colors": traj["colors"][:],
                "opacity": None if opacity is None else opacity[:],
                "valid": None if valid is None else valid[0].astype(bool)}


def cluster_trajectories(
    trajectories: PathLike,
    out: PathLike,
    *,
    min_radius_mm: float = 0.07,
    min_opacity: float = 0.05,
    min_rgb_std: float = 0.05,
    per_frame_filter: bool = False,
    n_color_groups: int = 5,
    eps_mm: float = 0.7,
    min_samples: int = 3,
    seed: int = 0,
) -> None:
    """Filter primitives and cluster them at t = 0 into a ``clusters`` artifact.

    Filters whose input is absent from the trajectories (opacity and scales of an
    XYZRGB export) are skipped and the skip is logged and recorded. With
    ``per_frame_filter`` and per-frame scales, a primitive failing the filter in a
    frame is treated as missing in that frame during tracking; membership is
    always decided at t = 0.
    """
    traj = read_artifact(trajectories, "trajectories")
    positions, colors = traj["positions"], traj["colors"]
    n_frames, n_points, _ = positions.shape
    scales, opacity = traj.get("scales"), traj.get("opacity")
    skipped = [name for name, value in (("min_radius_mm", scales), ("min_opacity", opacity))
               if value is None]
    applied = [name for name in ("min_radius_mm", "min_opacity") if name not in skipped]
    applied.append("min_rgb_std")
    if skipped:
        log.warning("%s holds no %s: filters %s skipped", trajectories,
                    " or ".join(n.removeprefix("min_").removesuffix("_mm") for n in skipped),
                    skipped)
    passed = graph.filter_primitives(scales, opacity, colors, min_radius_mm=min_radius_mm,
                                     min_opacity=min_opacity, min_rgb_std=min_rgb_std)
    valid = traj.get("valid")
    valid = np.ones((n_frames, n_points), bool) if valid is None else valid.astype(bool)
    if passed.ndim == 2:
        keep = passed[0] & valid[0]
        if per_frame_filter:
            valid = valid & passed
    else:
        keep = passed & valid[0]
    log.info("filters kept %d of %d primitives at t = 0", keep.sum(), n_points)
    if keep.sum() < 3:
        raise InputError(f"{trajectories}: only {int(keep.sum())} primitives pass the filters "
                         f"(min_radius_mm={min_radius_mm}, min_opacity={min_opacity}, "
                         f"min_rgb_std={min_rgb_std}); nothing to cluster")
    kept = np.flatnonzero(keep)
    groups, centers = graph.kmeans_color_groups(colors[kept], n_color_groups=n_color_groups,
                                                seed=seed)
    kept_labels = graph.dbscan_within_groups(positions[0, kept], groups, eps_mm=eps_mm,
                                             min_samples=min_samples)
    color_group = np.full(n_points, -1, dtype=np.int64)
    color_group[kept] = groups
    labels = np.full(n_points, -1, dtype=np.int64)
    labels[kept] = kept_labels
    n_clusters = int(labels.max()) + 1
    if n_clusters < 5:
        raise InputError(f"{trajectories}: DBSCAN (eps_mm={eps_mm}, min_samples={min_samples}) "
                         f"found {n_clusters} clusters; at least 5 are needed for a graph")
    log.info("%d colour groups, %d clusters, %d noise primitives", len(centers), n_clusters,
             int((kept_labels < 0).sum()))
    write_artifact(
        out, "clusters",
        {"keep": keep, "color_group": color_group, "labels": labels,
         "color_centers": centers, "cluster_sizes": np.bincount(labels[labels >= 0]),
         "valid": valid},
        params={"min_radius_mm": min_radius_mm, "min_opacity": min_opacity,
                "min_rgb_std": min_rgb_std, "per_frame_filter": per_frame_filter,
                "n_color_groups": n_color_groups, "eps_mm": eps_mm,
                "min_samples": min_samples, "seed": seed},
        inputs={"trajectories": trajectories},
        attrs={"filters_applied": applied, "filters_skipped": skipped},
    )


def build_graph(trajectories: PathLike, clusters: PathLike, out: PathLike, *,
                gamma: float = 0.25) -> None:
    """Cluster centroids at t = 0 and their pruned Delaunay graph (``graph`` artifact)."""
    positions = _primitives_at_t0(trajectories)["positions"]
    cl = read_artifact(clusters, "clusters")
    rest, _ = graph.track_clusters(positions[None], cl["labels"], valid=cl["valid"][:1])
    rest = rest[0]
    pruning = graph.prune_edges(rest, graph.delaunay_candidates(rest), gamma=gamma)
    log.info("Delaunay: %d candidate edges, kept %d (d <= %.3f mm)", pruning.n_candidates,
             len(pruning.edges), pruning.threshold_mm)
    _write_graph(out, rest, np.arange(len(rest)), pruning.edges,
                 params={"gamma": gamma}, inputs={"trajectories": trajectories,
                                                  "clusters": clusters},
                 attrs={"candidate_edges": pruning.n_candidates,
                        "length_mean_mm": pruning.mean_mm, "length_std_mm": pruning.std_mm,
                        "length_threshold_mm": pruning.threshold_mm, "curated": False})


def _write_graph(out, rest, cluster_ids, edges, *, params, inputs, attrs):
    edges = np.asarray(edges, dtype=np.int64)
    write_artifact(
        out, "graph",
        {"rest_positions": rest, "cluster_ids": cluster_ids, "edges": edges,
         "rest_lengths": np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)},
        params=params, inputs=inputs, attrs=attrs,
    )


def curate_graph(graph_path: PathLike, out: PathLike, *, curation: PathLike | None = None) -> None:
    """Apply a position-keyed curation file once at t = 0 (or none) and lock the topology."""
    g = read_artifact(graph_path, "graph")
    rest, edges, cluster_ids = g["rest_positions"], g["edges"], g["cluster_ids"]
    inputs = {"graph": graph_path}
    attrs = {key: g.attrs[key] for key in
             ("candidate_edges", "length_mean_mm", "length_std_mm", "length_threshold_mm")}
    if curation:
        result = graph.apply_curation(rest, edges, read_curation(curation))
        log.info("curation %s: %s", curation, result.summary)
        kept, edges, summary = result.kept_vertices, result.edges, result.summary
        inputs["curation"] = curation
    else:
        log.info("no curation file: graph used as built")
        kept, summary = np.arange(len(rest)), {}
    attrs.update(curated=bool(curation), curation_summary=summary)
    _write_graph(out, rest[kept], cluster_ids[kept], edges,
                 params={"curation": os.fspath(curation) if curation else None},
                 inputs=inputs, attrs=attrs)


def suggest_curation(graph_path: PathLike, trajectories: PathLike, out: PathLike, *,
                     views: PathLike | None = None, min_opacity: float = 0.05,
                     **options) -> None:
    """Automatic curation suggestions for the t = 0 graph, written as a curation file.

    Parameters
    ----------
    graph_path : path-like
        The uncurated ``graph`` artifact.
    trajectories : path-like
        The reconstruction: its t = 0 primitive centres (opacity >= ``min_opacity``,
        valid at t = 0) sample the surface.
    out : path-like
        The suggestion file (``curation_suggested.yaml``), readable by
        :func:`vessel4d.io.regions.read_curation`.
    views : path-like, optional
        The trial's ``views`` artifact: its t = 0 masks and cameras give the
        silhouette test of spanning edges. Without it no edge is proposed as
        spanning (see :func:`vessel4d.graph.autocurate.suggest_curation`).
    **options
        Keyword arguments of :func:`vessel4d.graph.autocurate.suggest_curation`.
    """
    from vessel4d.graph import autocurate
    from vessel4d.io import open_artifact
    from vessel4d.io.regions import write_curation

    g = read_artifact(graph_path, "graph")
    t0 = _primitives_at_t0(trajectories)
    rest, edges = g["rest_positions"], g["edges"]
    keep = np.ones(len(t0["positions"]), dtype=bool)
    if t0["opacity"] is not None:
        keep &= t0["opacity"] >= min_opacity
    if t0["valid"] is not None:
        keep &= t0["valid"]
    outside = None
    if views:
        with open_artifact(views, "views") as v:
            # Sampled like the surface gaps (autocurate.suggest_curation's defaults).
            outside = autocurate.edge_silhouette_excess(
                rest, edges, v["masks"][:, 0], v["K"][:], v["R_cam_world"][:],
                v["t_cam_world"][:], spacing_mm=options.get("sample_spacing_mm", 0.1),
                end_margin_mm=options.get("end_margin_mm", 0.0))
    else:
        log.warning("%s: no views, so no spanning-edge suggestions (the silhouette test "
                    "needs the masks)", graph_path)
    crop = {key: (None if options.get(key) is None else np.asarray(options[key], float))
            for key in ("crop_box_mm", "crop_center_mm", "crop_axis")}
    result = autocurate.suggest_curation(
        rest, edges, t0["positions"][keep], outside_px=outside,
        **{**options, **crop})
    summary = result.summary
    log.info("curation suggestions: %s", summary)
    header = "\n".join([
        "Automatic curation suggestions (vessel4d suggest_curation), position-keyed.",
        f"graph: {os.fspath(graph_path)}",
        f"{summary['spanning_edges']} spanning edges ({summary['spanning_test']}), "
        f"{summary['extraneous_clusters']} extraneous clusters of {summary['vertices']} "
        f"vertices / {summary['edges']} edges.",
        "Review them with `vessel4d curate TRIAL`; they are applied only with",
        "auto_curation.apply: true, where a trial has no curation file of its own.",
    ])
    write_curation(out, result.curation, header=header)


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
    result = graph.apply_curation(rest, edges, read_curation(suggestions))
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


def track_graph(
    trajectories: PathLike,
    clusters: PathLike,
    graph_path: PathLike,
    out: PathLike,
    *,
    alpha: float = 0.1,
    kappa: float = 2.5,
    iterations: int = 1,
    robust: bool = True,
    eps: float = 1e-12,
) -> None:
    """Track the locked graph's vertices in every frame, raw and coherence-filtered."""
    traj = read_artifact(trajectories, "trajectories")
    cl = read_artifact(clusters, "clusters")
    g = read_artifact(graph_path, "graph")
    cluster_ids, edges = g["cluster_ids"], g["edges"]
    labels = cl["labels"]
    vertex_of_cluster = np.full(int(labels.max()) + 1, -1, dtype=np.int64)
    vertex_of_cluster[cluster_ids] = np.arange(len(cluster_ids))
    vertex_labels = np.where(labels >= 0, vertex_of_cluster[np.maximum(labels, 0)], -1)
    raw, present = graph.track_clusters(traj["positions"], vertex_labels, valid=cl["valid"])
    absent = int((~present).sum())
    if absent:
        log.warning("%d vertex-frames had no valid member (previous position kept)", absent)
    filtered = graph.spatial_coherence_filter(raw, edges, present=present, alpha=alpha,
                                              kappa=kappa, iterations=iterations,
                                              robust=robust, eps=eps)
    log.info("tracked %d vertices over %d frames", raw.shape[1], raw.shape[0])
    write_artifact(
        out, "tracks",
        {"time_s": traj["time_s"], "raw/vertices": raw, "scf/vertices": filtered,
         "present": present, "edges": edges, "cluster_ids": cluster_ids},
        params={"alpha": alpha, "kappa": kappa, "iterations": iterations, "robust": robust,
                "eps": eps},
        inputs={"trajectories": trajectories, "clusters": clusters, "graph": graph_path},
    )


def export_paraview(tracks: PathLike, metrics_path: PathLike, trajectories: PathLike,
                    clusters: PathLike, out_dir: PathLike, out_ply: PathLike, *,
                    variant: str = "scf") -> None:
    """The tracked graph as a ParaView time series, and the t = 0 cluster cloud as PLY.

    Parameters
    ----------
    tracks, metrics_path : path-like
        The trial's ``tracks`` and ``metrics`` artifacts (same locked graph).
    trajectories, clusters : path-like
        The primitives and their t = 0 clustering (the PLY: kept primitives at t = 0,
        their colour and cluster id, -1 for DBSCAN noise).
    out_dir : path-like
        Folder of ``graph.pvd`` + ``graph_NN.vtp`` (:func:`vessel4d.io.vtk.write_vtk_series`):
        points = tracked vertices (mm); lines = edges; point data ``displacement_mm``
        (x(t) - x(0), vector) and ``displacement_magnitude_mm``; cell data ``stretch``,
        ``stress_mpa`` (signed sigma_e) and ``abs_stress_mpa``.
    out_ply : path-like
        The cluster cloud.
    variant : {"scf", "raw"}
        Which tracks.
    """
    from vessel4d.io.vtk import write_point_cloud_ply, write_vtk_series

    if variant not in VARIANTS:
        raise InputError(f"export_paraview: variant must be one of {VARIANTS}, got {variant!r}")
    tr = read_artifact(tracks, "tracks")
    m = read_artifact(metrics_path, "metrics")
    vertices = tr[f"{variant}/vertices"]
    if not np.array_equal(tr["edges"], m["edges"]) or vertices.shape[1] != len(m["rest_positions"]):
        raise InputError(f"{metrics_path}: its graph is not the one of {tracks} "
                         f"(rerun the metrics stage)")
    stress = m[f"{variant}/edge_stress_mpa"]
    write_vtk_series(
        out_dir, tr["time_s"], vertices, tr["edges"],
        point_data={"displacement_mm": vertices - vertices[:1],
                    "displacement_magnitude_mm": m[f"{variant}/vertex_displacement_mm"]},
        cell_data={"stretch": m[f"{variant}/edge_stretch"], "stress_mpa": stress,
                   "abs_stress_mpa": np.abs(stress)},
    )
    t0 = _primitives_at_t0(trajectories)
    cl = read_artifact(clusters, "clusters")
    keep = cl["keep"].astype(bool)
    write_point_cloud_ply(out_ply, t0["positions"][keep],
                          colors=np.clip(t0["colors"][keep], 0.0, 1.0),
                          scalars={"cluster": cl["labels"][keep].astype(np.float32)})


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
    youngs_modulus_mpa: float = 1.15,
    poisson_ratio: float = 0.5,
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


def write_csv(table: pd.DataFrame, path: PathLike) -> None:
    """Write a table atomically with a fixed float format (deterministic bytes)."""
    with atomic_path(path) as tmp:
        table.to_csv(tmp, index=False, float_format="%.9g", lineterminator="\n")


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


def make_example(out: PathLike, *, condition: str = "pull", magnitude_mm: float = 2.0,
                 n_frames: int = 12, seed: int = 0) -> None:
    """Write the bundled deforming-tube example as a (T, N, 6) XYZRGB ``.npy`` file."""
    from vessel4d.examples import make_tube_example

    array = make_tube_example(condition=condition, magnitude_mm=magnitude_mm,
                              n_frames=n_frames, seed=seed)
    out = Path(out)
    with atomic_path(out) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, array, allow_pickle=False)
    log.info("wrote %s: %s example, %.1f mm, %s", out, condition, magnitude_mm, array.shape)


def synthesize_trial(out_dir: PathLike, *, progress: bool = True, **options) -> None:
    """Generate a synthetic trial (recording, calibration, ROIs, ``gt.h5``, previews).

    ``options`` are the fields of :class:`vessel4d.synthetic.generate.SynthesisConfig`
    (``condition``, ``magnitude_mm``, ``n_frames``, ``fps``, ``scale``, ``seed``, ...).
    """
    from vessel4d.synthetic.generate import SynthesisConfig, synthesize

    try:
        config = SynthesisConfig(**options).resolved()
    except (TypeError, ValueError) as exc:
        raise InputError(f"synthetic trial options: {exc}") from None
    synthesize(out_dir, config, progress=progress)



def oracle_source(gt_path: PathLike, out: PathLike, *, n_primitives: int = 60_000,
                  noise_mm: float = 0.01, seed: int = 0) -> None:
    """Write the ``oracle`` diagnostic source of a synthetic trial as ``trajectories.h5``.

    Primitives sampled on the ground-truth surface follow the true motion (plus
    ``noise_mm``): a diagnostic of the analysis' own error, never a reconstruction.
    """
    from vessel4d.synthetic.oracle import oracle_trajectories

    gt = read_artifact(gt_path, "synthetic-gt")
    bead_radius = gt.params.get("bead_radius_mm")
    if bead_radius is None:
        raise InputError(f"{gt_path}: params hold no bead_radius_mm (not written by synthesize?)")
    data = oracle_trajectories(
        gt["mesh/vertices"], gt["mesh/faces"], gt["beads/positions"][0], gt["beads/colors"],
        gt["time_s"], bead_radius_mm=bead_radius, n_primitives=n_primitives,
        noise_mm=noise_mm, seed=seed)
    log.info("oracle (diagnostic) source from %s: %d primitives, noise %.3f mm", gt_path,
             n_primitives, noise_mm)
    write_artifact(out, "trajectories", data,
                   params={"source_format": "oracle", "n_primitives": n_primitives,
                           "noise_mm": noise_mm, "seed": seed},
                   inputs={"gt": gt_path}, attrs={"source_format": "oracle"})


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
    youngs_modulus_mpa: float = 1.15,
    poisson_ratio: float = 0.5,
) -> None:
    """Validate one trial against its synthetic ground truth.

    Writes one row (``out_csv``: condition, magnitude, geometric metrics at the last
    frame, temporal disagreement, P/R/F at 1, 2, 3 mm, ROI errors of the primary
    variant, median and 90th percentile of its |sigma_e| over the graph edges at the
    last frame) and the per-ROI max-median table (``out_rois_csv``: GT, raw and SCF).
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
    if len(tr["time_s"]) != len(gt["time_s"]):
        raise InputError(f"{tracks}: {len(tr['time_s'])} frames, but {gt_path} has "
                         f"{len(gt['time_s'])}")
    variant = result.attrs["primary_variant"]
    row = {"trial": trial, "condition": gt.attrs["condition"],
           "magnitude_mm": gt.attrs["magnitude_mm"], "source": source, "variant": variant}
    row.update(vt.geometric_metrics(tr[f"{variant}/vertices"], gt["surface/points"]))
    gt_disp, gt_stress = vt.gt_roi_max_medians(
        gt["mesh/vertices"], gt["mesh/edges"], rois, youngs_modulus_mpa=youngs_modulus_mpa,
        poisson_ratio=poisson_ratio)
    row.update(vt.roi_errors(gt_disp, result[f"{variant}/max_median_displacement_mm"],
                             gt_stress, result[f"{variant}/max_median_stress_mpa"]))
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
    })
    log.info("validation (%s, %s tracks): CD %.3f mm, precision@1mm %.3f, displacement "
             "error %.3f mm", source, variant, row["cd_mm"], row["precision_1mm"],
             row["displacement_error_mm"])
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
    """Tables 1, S1, S2 and S3 as CSV and LaTeX (booktabs) in ``out_dir``.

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
    for stem, table in built.items():
        _, caption, label = _TABLES[stem]
        write_csv(table, out / f"{stem}.csv")
        caption = f"{caption}; SYNTHETIC data, reconstruction source: {sources}"
        if "oracle" in sources:
            caption += " (oracle = diagnostic of the analysis alone, not a reconstruction)"
        with atomic_path(out / f"{stem}.tex") as tmp:
            Path(tmp).write_text(tables.to_booktabs(table, caption=caption, label=label),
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


def _robust_vmax(panels, *, percentile: float = 99.0) -> float:
    """Shared colour-scale top: a high percentile over every panel's values.

    A few short mesh edges or outlier graph edges would otherwise set the scale and
    leave every map dark; values above it show the top colour.
    """
    values = np.concatenate([np.ravel(p.get("vertex_values", p.get("edge_values")))
                             for p in panels])
    return max(float(np.percentile(values, percentile)), 1e-9)


def _last_frame_maps(metrics_path, gt_path, variant):
    """(ours, gt) panel data at the last frame: positions, edges, |u| and |sigma|."""
    result = read_artifact(metrics_path, "metrics")
    gt = read_artifact(gt_path, "synthetic-gt")
    ours = {"points": result["rest_positions"], "edges": result["edges"],
            "displacement": result[f"{variant}/vertex_displacement_mm"][-1],
            "stress": np.abs(result[f"{variant}/edge_stress_mpa"][-1])}
    mesh, mesh_edges = gt["mesh/vertices"], gt["mesh/edges"]
    gt_stress = metrics.neo_hookean_stress(metrics.edge_stretch(mesh[[0, -1]], mesh_edges))
    truth = {"points": mesh[0], "edges": mesh_edges,
             "displacement": np.linalg.norm(mesh[-1] - mesh[0], axis=1),
             "stress": np.abs(gt_stress[-1])}
    return ours, truth, gt.attrs


def validation_figures(metrics_paths: Sequence[PathLike], gt_paths: Sequence[PathLike],
                       roi_tables: Sequence[PathLike], heatmap_csv: PathLike,
                       out_dir: PathLike, *, ddof: int = 0) -> None:
    """The synthetic-validation figures (paper Figs. 5-9, S1-S2) into ``out_dir``.

    ``metrics_paths``, ``gt_paths`` and ``roi_tables`` are aligned per validated
    trial; the sweep must contain one bulk trial and at least one pull trial. All
    figures are titled SYNTHETIC and name the reconstruction source.
    """
    from vessel4d import figures, tables

    out = Path(out_dir)
    per_roi = pd.concat([pd.read_csv(p) for p in roi_tables], ignore_index=True)
    source = ", ".join(sorted(set(per_roi["source"])))
    for quantity, unit in (("displacement", "mm"), ("stress", "MPa")):
        for variant, suffix, label in (("scf", "scf", "with SCF"), ("raw", "no_scf", "without SCF")):
            ref, meas, labels = tables.agreement_pairs(per_roi, variant=variant, quantity=quantity)
            figures.plot_agreement(
                ref, meas, labels, out / f"agreement_{quantity}_{suffix}.png",
                quantity=f"max-median {quantity}", unit=unit, ddof=ddof,
                title=f"{quantity} agreement, {label} ({source})")

    heat = pd.read_csv(heatmap_csv)
    order = list(dict.fromkeys(heat["ground_truth"]))
    matrices = {name: heat.pivot(index="reconstruction", columns="ground_truth",
                                 values=column).loc[order, order].to_numpy()
                for name, column in (("CD (mm)", "cd_mm"), ("ΔCD (mm)", "delta_cd_mm"),
                                     ("F-score (1 mm)", "fscore_1mm"))}
    figures.plot_heatmaps(order, matrices, out / "heatmaps.png",
                          title=f"reconstruction (rows) vs GT (columns), {source}")

    maps = [_last_frame_maps(m, g, "scf") + (m, g) for m, g in zip(metrics_paths, gt_paths)]
    bulk = [x for x in maps if x[2]["condition"] == "bulk"]
    pulls = sorted((x for x in maps if x[2]["condition"] == "pull"),
                   key=lambda x: x[2]["magnitude_mm"])
    if not bulk or not pulls:
        raise InputError("validation figures need one bulk and at least one pull trial")
    ours, truth, attrs, *_ = bulk[0]
    # The bulk stress map shares the pulling maps' scale: its noise floor then looks
    # as small as it is next to real deformation.
    pull_stress_vmax = _robust_vmax([{"edge_values": d["stress"]} for x in pulls for d in x[:2]])
    for quantity, unit, key in (("displacement", "mm", "vertex"), ("stress proxy |σ|", "MPa", "edge")):
        field = "displacement" if key == "vertex" else "stress"
        panels = [{"title": f"{who}", "points": d["points"], "edges": d["edges"],
                   f"{key}_values": d[field]} for who, d in (("GT", truth), ("Ours", ours))]
        vmax = _robust_vmax(panels) if field == "displacement" else pull_stress_vmax
        figures.plot_graph_maps(panels, out / f"bulk_control_{field}.png", quantity=quantity,
                                unit=unit, vmax=vmax, title=f"bulk translation {attrs['magnitude_mm']:g} mm, "
                                                 f"last frame ({source})")
    figures.plot_stress_histogram(ours["stress"], out / "bulk_stress_histogram.png",
                                  title=f"bulk control: |σ_e| at the last frame ({source})")
    for field, quantity, unit, key in (("displacement", "displacement", "mm", "vertex"),
                                       ("stress", "stress proxy |σ|", "MPa", "edge")):
        # One row of GT maps above one row of ours, a column per pull magnitude.
        panels = [{"title": f"{who} {attrs_p['magnitude_mm']:g} mm", "points": d["points"],
                   "edges": d["edges"], f"{key}_values": d[field]}
                  for who, index in (("GT", 1), ("Ours", 0))
                  for d, attrs_p in ((x[index], x[2]) for x in pulls)]
        figures.plot_graph_maps(panels, out / f"pulling_maps_{field}.png", quantity=quantity,
                                unit=unit, ncols=len(pulls), vmax=_robust_vmax(panels),
                                title=f"pulling, last frame ({source})")
    pull_rows = per_roi[per_roi["condition"] == "pull"].sort_values(["magnitude_mm", "roi"])
    rois = list(dict.fromkeys(pull_rows["roi"]))
    for field, column, quantity, unit in (("displacement", "displacement_mm", "max-median displacement", "mm"),
                                          ("stress", "stress_mpa", "max-median stress proxy", "MPa")):
        groups = {}
        for magnitude, group in pull_rows.groupby("magnitude_mm", sort=True):
            group = group.set_index("roi").loc[rois]
            groups[f"GT {magnitude:g} mm"] = group[f"gt_{column}"].to_numpy()
            groups[f"Ours {magnitude:g} mm"] = group[f"scf_{column}"].to_numpy()
        figures.plot_regional_bars(rois, groups, out / f"regional_bars_{field}.png",
                                   quantity=quantity, unit=unit,
                                   title=f"regional max-median {field} ({source})")
    ours_scf, truth_p, attrs_p, metrics_path, gt_path = pulls[-1]
    ours_raw = _last_frame_maps(metrics_path, gt_path, "raw")[0]
    panels = [{"title": title, "points": d["points"], "edges": d["edges"], "edge_values": d["stress"]}
              for title, d in (("GT", truth_p), ("Ours with SCF", ours_scf),
                               ("Ours without SCF", ours_raw))]
    figures.plot_graph_maps(panels, out / "scf_stress_maps.png", quantity="stress proxy |σ|",
                            unit="MPa", vmax=_robust_vmax(panels), title=f"{attrs_p['magnitude_mm']:g} mm pull, last frame, "
                                              f"with and without SCF ({source})")


def trial_videos(tracks: PathLike, metrics_path: PathLike, out_displacement: PathLike,
                 out_stress: PathLike, *, synthetic: bool, fps: float = 10.0) -> None:
    """The tracked graph coloured by displacement and by |sigma_e| over time (MP4).

    Colour scales are fixed over the sequence: [0, max |u|] and [0, 99th percentile
    of |sigma_e| over all frames] (a few outlier edges would otherwise wash out the
    map; edges above it show the top colour).
    """
    from vessel4d.videos import write_graph_video

    result = read_artifact(metrics_path, "metrics")
    tr = read_artifact(tracks, "tracks")
    variant = result.attrs["primary_variant"]
    points, edges, time_s = tr[f"{variant}/vertices"], result["edges"], result["time_s"]
    displacement = result[f"{variant}/vertex_displacement_mm"]
    stress = np.abs(result[f"{variant}/edge_stress_mpa"])
    write_graph_video(points, edges, displacement, out_displacement, quantity="displacement",
                      unit="mm", vmax=max(float(displacement.max()), 1e-6), fps=fps,
                      time_s=time_s, title=f"{Path(tracks).parent.name}: displacement ({variant})",
                      synthetic=synthetic, kind="vertex")
    write_graph_video(points, edges, stress, out_stress, quantity="stress proxy |σ|", unit="MPa",
                      vmax=max(float(np.percentile(stress, 99)), 1e-9), fps=fps, time_s=time_s,
                      title=f"{Path(tracks).parent.name}: stress proxy ({variant})",
                      synthetic=synthetic, kind="edge")


def condition_comparison(study_csv: PathLike, metrics_paths: Sequence[PathLike],
                         trials: Sequence[str], tables_dir: PathLike, figures_dir: PathLike,
                         *, conditions: Sequence[str], replicates: dict | None = None,
                         synthetic: Sequence[bool] | None = None,
                         confidence: float = 0.95) -> None:
    """Compare conditions (paper Figs. 10-11): ROI statistics, bars and peak maps.

    Parameters
    ----------
    study_csv : path-like
        ``study_summary.csv`` (max-median values per trial and ROI).
    metrics_paths : sequence of path-like
        ``metrics.h5`` of ``trials`` (same order).
    trials : sequence of str
        The trials of the compared conditions.
    tables_dir, figures_dir : path-like
        Destinations of ``condition_summary.csv``/``.tex`` and ``condition_pairs.csv``,
        and of ``condition_bars_{displacement,stress}.png`` and
        ``condition_maps_{displacement,stress}.png``.
    conditions : sequence of str, keyword-only
        Conditions in display order; the first is the reference of the paired differences.
    replicates : dict, optional, keyword-only
        trial -> replicate label (the sheet's ``replicate`` column) for the paired
        comparison; without it ``condition_pairs.csv`` has no rows.
    synthetic : sequence of bool, optional, keyword-only
        Per trial: synthetic data (marked in the tables and every figure title).
    confidence : float, keyword-only
        Level of the confidence intervals.
    """
    from vessel4d import conditions as cmp
    from vessel4d import figures, tables

    trials = list(trials)
    replicates = dict(replicates or {})
    synthetic = [False] * len(trials) if synthetic is None else list(synthetic)
    study = pd.read_csv(study_csv)
    study = study[study["trial"].isin(trials) & (study["roi"] != WHOLE_VESSEL)]
    summary = cmp.condition_summary(study, conditions, confidence=confidence)
    synthetic_of = dict(zip(trials, synthetic, strict=True))
    condition_synthetic = {c: any(synthetic_of[t] for t in study.loc[study["condition"] == c,
                                                                       "trial"])
                           for c in conditions}
    summary.insert(1, "synthetic", summary["condition"].map(condition_synthetic))
    pairs = cmp.paired_comparison(study, conditions, replicates, confidence=confidence)
    any_synthetic = any(synthetic)
    tables_dir, figures_dir = Path(tables_dir), Path(figures_dir)
    write_csv(summary, tables_dir / "condition_summary.csv")
    write_csv(pairs, tables_dir / "condition_pairs.csv")
    caption = (f"Max-median ROI values per condition: mean over trials and "
               f"{confidence:.0%} Student-t interval (n = 1: none)"
               + ("; SYNTHETIC data" if any_synthetic else ""))
    with atomic_path(tables_dir / "condition_summary.tex") as tmp:
        Path(tmp).write_text(tables.to_booktabs(summary, caption=caption,
                                                label="tab:condition_summary"),
                             encoding="utf-8")

    rois = list(dict.fromkeys(study["roi"]))
    for column, (quantity, unit) in cmp.QUANTITIES.items():
        rows = summary[summary["quantity"] == quantity].set_index(["condition", "roi"])
        groups = {c: rows.loc[c].loc[rois, "mean"].to_numpy() for c in conditions}
        intervals = {c: rows.loc[c].loc[rois, ["ci_low", "ci_high"]].to_numpy()
                     for c in conditions}
        dots = {}
        for condition in conditions:
            group = study[study["condition"] == condition]
            dots[condition] = {
                str(replicates.get(trial, trial)):
                    group[group["trial"] == trial].set_index("roi").loc[rois, column].to_numpy()
                for trial in dict.fromkeys(group["trial"])}
        figures.plot_regional_bars(
            rois, groups, figures_dir / f"condition_bars_{quantity}.png",
            quantity=f"max-median {quantity}", unit=unit, intervals=intervals, trials=dots,
            synthetic=any_synthetic,
            title=f"{quantity}: mean, {confidence:.0%} CI, trials")

    panels = {"displacement": [], "stress": []}
    for path, trial in zip(metrics_paths, trials, strict=True):
        result = read_artifact(path, "metrics")
        variant = result.attrs["primary_variant"]
        peak = int(np.argmax(result[f"{variant}/whole_displacement_median_mm"]))
        condition = study.loc[study["trial"] == trial, "condition"].iloc[0]
        common = {"title": f"{trial}\n{condition}, frame {peak}",
                  "points": result["rest_positions"], "edges": result["edges"]}
        panels["displacement"].append(
            {**common, "vertex_values": result[f"{variant}/vertex_displacement_mm"][peak]})
        panels["stress"].append(
            {**common, "edge_values": np.abs(result[f"{variant}/edge_stress_mpa"][peak])})
    for field, quantity, unit in (("displacement", "displacement", "mm"),
                                  ("stress", "stress proxy |σ|", "MPa")):
        figures.plot_graph_maps(panels[field], figures_dir / f"condition_maps_{field}.png",
                                quantity=quantity, unit=unit, vmax=_robust_vmax(panels[field]),
                                synthetic=any_synthetic,
                                title=f"{field} at peak deformation (whole-vessel median), "
                                      f"by condition")
