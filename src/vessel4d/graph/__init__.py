"""From per-frame Gaussian primitives to a fixed, tracked edge graph.

The paper's Sec. 2 "Point-cloud post-processing and fixed edge-graph
construction", "Manual curation and topology locking" and "Spatial coherence
filtering", on arrays only (numpy, scipy, scikit-learn; no file access).
"""

from vessel4d.lazy import lazy_exports

# Loaded on first access, so that importing one submodule does not load them all.
_LAZY_EXPORTS = {
    "Curation": "vessel4d.graph.curation",
    "CurationResult": "vessel4d.graph.curation",
    "EdgePruning": "vessel4d.graph.delaunay",
    "apply_curation": "vessel4d.graph.curation",
    "cluster_primitives": "vessel4d.graph.clustering",
    "dbscan_within_groups": "vessel4d.graph.clustering",
    "delaunay_candidates": "vessel4d.graph.delaunay",
    "delaunay_edges": "vessel4d.graph.delaunay",
    "filter_primitives": "vessel4d.graph.filtering",
    "kmeans_color_groups": "vessel4d.graph.clustering",
    "prune_edges": "vessel4d.graph.delaunay",
    "spatial_coherence_filter": "vessel4d.graph.coherence",
    "track_clusters": "vessel4d.graph.tracking",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY_EXPORTS)
__all__ = sorted(_LAZY_EXPORTS)
