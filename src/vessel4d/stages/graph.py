"""Graph stages: filter + cluster at t = 0 (``clusters.h5``), the Delaunay graph
(``graph.h5``) and its curation (``graph_curated.h5``).
"""

from __future__ import annotations

import os

import numpy as np

from vessel4d.errors import InputError
from vessel4d.graph.clustering import ClusterSettings, dbscan_within_groups, kmeans_color_groups
from vessel4d.graph.curation import apply_curation
from vessel4d.graph.delaunay import (GraphSettings, candidate_edges, delaunay_simplices,
                                     prune_edges)
from vessel4d.graph.surface import FACES_METHOD, restrict_faces, surface_faces
from vessel4d.graph.filtering import FilterSettings, filter_primitives
from vessel4d.graph.tracking import track_clusters
from vessel4d.io import read_artifact, write_artifact
from vessel4d.io.regions import read_curation
from vessel4d.stages.common import PathLike, _primitives_at_t0, log


def cluster_trajectories(
    trajectories: PathLike,
    out: PathLike,
    *,
    min_radius_mm: float = FilterSettings.min_radius_mm,
    min_opacity: float = FilterSettings.min_opacity,
    min_rgb_std: float = FilterSettings.min_rgb_std,
    min_visibility: float = FilterSettings.min_visibility,
    per_frame_filter: bool = FilterSettings.per_frame_filter,
    n_color_groups: int = ClusterSettings.n_color_groups,
    eps_mm: float = ClusterSettings.eps_mm,
    min_samples: int = ClusterSettings.min_samples,
    seed: int = ClusterSettings.seed,
) -> None:
    """Filter primitives and cluster them at t = 0 into a ``clusters`` artifact.

    Filters whose input is absent from the trajectories (opacity and scales of an
    XYZRGB export; the visibility, which only vessel4d's own reconstruction records)
    are skipped and the skip is logged and recorded; ``min_visibility`` 0 is off. With
    ``per_frame_filter`` and per-frame scales, a primitive failing the filter in a
    frame is treated as missing in that frame during tracking; membership is
    always decided at t = 0.
    """
    traj = read_artifact(trajectories, "trajectories")
    positions, colors = traj["positions"], traj["colors"]
    n_frames, n_points, _ = positions.shape
    scales, opacity = traj.get("scales"), traj.get("opacity")
    inputs = {"min_radius_mm": scales, "min_opacity": opacity}
    if min_visibility > 0:  # 0 turns the filter off: nothing to apply or skip
        inputs["min_visibility"] = traj.get("visibility")
    visibility = inputs.get("min_visibility")
    skipped = [name for name, value in inputs.items() if value is None]
    applied = [name for name in inputs if name not in skipped]
    applied.append("min_rgb_std")
    if skipped:
        log.warning("%s holds no %s: filters %s skipped", trajectories,
                    " or ".join(n.removeprefix("min_").removesuffix("_mm") for n in skipped),
                    skipped)
    passed = filter_primitives(scales, opacity, colors, min_radius_mm=min_radius_mm,
                               min_opacity=min_opacity, min_rgb_std=min_rgb_std,
                               visibility=visibility, min_visibility=min_visibility)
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
                         f"min_rgb_std={min_rgb_std}, min_visibility={min_visibility}); "
                         f"nothing to cluster")
    kept = np.flatnonzero(keep)
    groups, centers = kmeans_color_groups(colors[kept], n_color_groups=n_color_groups,
                                                seed=seed)
    kept_labels = dbscan_within_groups(positions[0, kept], groups, eps_mm=eps_mm,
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
                "min_rgb_std": min_rgb_std, "min_visibility": min_visibility,
                "per_frame_filter": per_frame_filter,
                "n_color_groups": n_color_groups, "eps_mm": eps_mm,
                "min_samples": min_samples, "seed": seed},
        inputs={"trajectories": trajectories},
        attrs={"filters_applied": applied, "filters_skipped": skipped},
    )


def build_graph(trajectories: PathLike, clusters: PathLike, out: PathLike, *,
                gamma: float = GraphSettings.gamma,
                min_face_angle_deg: float = GraphSettings.min_face_angle_deg) -> None:
    """Cluster centroids at t = 0, their pruned Delaunay graph and its surface triangles
    (:func:`vessel4d.graph.surface.surface_faces`) as a ``graph`` artifact."""
    positions = _primitives_at_t0(trajectories)["positions"]
    cl = read_artifact(clusters, "clusters")
    rest, _ = track_clusters(positions[None], cl["labels"], valid=cl["valid"][:1])
    rest = rest[0]
    try:
        simplices = delaunay_simplices(rest)
    except ValueError as exc:
        raise InputError(f"{clusters}: the {len(rest)} cluster centroids at t = 0 give no "
                         f"graph: {exc}") from None
    pruning = prune_edges(rest, candidate_edges(simplices, len(rest)), gamma=gamma)
    faces = surface_faces(rest, simplices, pruning.edges, min_angle_deg=min_face_angle_deg)
    log.info("Delaunay: %d candidate edges, kept %d (d <= %.3f mm); %d surface triangles "
             "(min angle %g deg)", pruning.n_candidates, len(pruning.edges),
             pruning.threshold_mm, len(faces), min_face_angle_deg)
    _write_graph(out, rest, np.arange(len(rest)), pruning.edges, faces,
                 params={"gamma": gamma, "min_face_angle_deg": min_face_angle_deg,
                         "faces_method": FACES_METHOD},
                 inputs={"trajectories": trajectories, "clusters": clusters},
                 attrs={"candidate_edges": pruning.n_candidates,
                        "length_mean_mm": pruning.mean_mm, "length_std_mm": pruning.std_mm,
                        "length_threshold_mm": pruning.threshold_mm, "curated": False})


def _write_graph(out, rest, cluster_ids, edges, faces, *, params, inputs, attrs):
    edges = np.asarray(edges, dtype=np.int64)
    covered = np.zeros(len(rest), dtype=bool)
    covered[np.asarray(faces, dtype=np.int64).ravel()] = True
    attrs = {**attrs, "faces_vertex_coverage": float(covered.mean())}
    if covered.mean() < 0.5:
        log.warning("%s: only %.0f%% of the vertices are on a surface triangle: the surface "
                    "strain covers little of the vessel", out, 100 * covered.mean())
    write_artifact(
        out, "graph",
        {"rest_positions": rest, "cluster_ids": cluster_ids, "edges": edges,
         "rest_lengths": np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1),
         "faces": np.asarray(faces, dtype=np.int64).reshape(-1, 3)},
        params=params, inputs=inputs, attrs=attrs,
    )


def curate_graph(graph_path: PathLike, out: PathLike, *, curation: PathLike | None = None) -> None:
    """Apply a position-keyed curation file once at t = 0 (or none) and lock the topology."""
    g = read_artifact(graph_path, "graph")
    rest, edges, cluster_ids = g["rest_positions"], g["edges"], g["cluster_ids"]
    faces = g["faces"]
    inputs = {"graph": graph_path}
    attrs = {key: g.attrs[key] for key in
             ("candidate_edges", "length_mean_mm", "length_std_mm", "length_threshold_mm")}
    if curation:
        result = apply_curation(rest, edges, read_curation(curation))
        log.info("curation %s: %s", curation, result.summary)
        kept, edges, summary = result.kept_vertices, result.edges, result.summary
        faces = restrict_faces(faces, kept, edges, len(rest))
        inputs["curation"] = curation
    else:
        log.info("no curation file: graph used as built")
        kept, summary = np.arange(len(rest)), {}
    attrs.update(curated=bool(curation), curation_summary=summary)
    log.info("%d surface triangles locked", len(faces))
    _write_graph(out, rest[kept], cluster_ids[kept], edges, faces,
                 params={"curation": os.fspath(curation) if curation else None,
                         "faces_method": g.params.get("faces_method", FACES_METHOD),
                         "min_face_angle_deg": g.params.get("min_face_angle_deg")},
                 inputs=inputs, attrs=attrs)
