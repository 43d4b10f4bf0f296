"""From per-frame Gaussian primitives to a fixed, tracked edge graph.

The paper's Sec. 2 "Point-cloud post-processing and fixed edge-graph
construction", "Manual curation and topology locking" and "Spatial coherence
filtering", on arrays only (numpy, scipy, scikit-learn; no file access).
"""

from vessel4d.graph.clustering import cluster_primitives, dbscan_within_groups, kmeans_color_groups
from vessel4d.graph.coherence import spatial_coherence_filter
from vessel4d.graph.curation import Curation, CurationResult, apply_curation
from vessel4d.graph.delaunay import EdgePruning, delaunay_candidates, delaunay_edges, prune_edges
from vessel4d.graph.filtering import filter_primitives
from vessel4d.graph.tracking import track_clusters

__all__ = [
    "Curation",
    "CurationResult",
    "EdgePruning",
    "apply_curation",
    "cluster_primitives",
    "dbscan_within_groups",
    "delaunay_candidates",
    "delaunay_edges",
    "filter_primitives",
    "kmeans_color_groups",
    "prune_edges",
    "spatial_coherence_filter",
    "track_clusters",
]
