"""Track stage: the locked graph in every frame, raw and coherence-filtered
(``tracks.h5``).
"""

from __future__ import annotations

import numpy as np

from vessel4d.graph.coherence import CoherenceSettings, spatial_coherence_filter
from vessel4d.graph.tracking import track_clusters
from vessel4d.io import read_artifact, write_artifact
from vessel4d.stages.common import PathLike, log


def track_graph(
    trajectories: PathLike,
    clusters: PathLike,
    graph_path: PathLike,
    out: PathLike,
    *,
    alpha: float = CoherenceSettings.alpha,
    kappa: float = CoherenceSettings.kappa,
    iterations: int = CoherenceSettings.iterations,
    robust: bool = CoherenceSettings.robust,
    eps: float = CoherenceSettings.eps,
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
    raw, present = track_clusters(traj["positions"], vertex_labels, valid=cl["valid"])
    absent = int((~present).sum())
    if absent:
        log.warning("%d vertex-frames had no valid member (previous position kept)", absent)
    filtered = spatial_coherence_filter(raw, edges, present=present, alpha=alpha,
                                              kappa=kappa, iterations=iterations,
                                              robust=robust, eps=eps)
    log.info("tracked %d vertices over %d frames", raw.shape[1], raw.shape[0])
    write_artifact(
        out, "tracks",
        {"time_s": traj["time_s"], "raw/vertices": raw, "scf/vertices": filtered,
         "present": present, "edges": edges, "faces": g["faces"],
         "cluster_ids": cluster_ids},
        params={"alpha": alpha, "kappa": kappa, "iterations": iterations, "robust": robust,
                "eps": eps},
        inputs={"trajectories": trajectories, "clusters": clusters, "graph": graph_path},
    )
