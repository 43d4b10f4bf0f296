"""Position-keyed curation of the t = 0 graph, applied once and then locked.

A curation names clusters and edges by their rest POSITIONS (nearest vertex within
a tolerance), not by indices, so the same file still applies after re-clustering
renumbers the vertices. Every entry must match something; an entry that matches
nothing is an error, because it almost always means the file was written for
another reconstruction or in other units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from vessel4d.errors import InputError


@dataclass(frozen=True)
class Curation:
    """Edits to the t = 0 graph.

    Attributes
    ----------
    remove_clusters : ndarray, shape (A, 3)
        Rest positions (mm) of clusters to remove.
    remove_edges : ndarray, shape (B, 2, 3)
        Endpoint rest positions (mm) of edges to remove.
    crop_box : ndarray, shape (2, 3), optional
        ``[min, max]`` corners (mm); vertices outside are removed.
    crop_planes : ndarray, shape (C, 2, 3)
        ``[point, normal]`` per plane; vertices with ``(x - point) . normal < 0``
        are removed (the normal points into the kept half-space).
    tolerance_mm : float
        Largest distance between a listed position and the vertex it names.
    source : str
        Where the curation came from (file name), used in error messages.
    """

    remove_clusters: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    remove_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    crop_box: np.ndarray | None = None
    crop_planes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    tolerance_mm: float = 0.5
    source: str = "curation"


@dataclass(frozen=True)
class CurationResult:
    """Curated graph.

    Attributes
    ----------
    kept_vertices : ndarray of int64, shape (K',)
        Indices (ascending) into the uncurated vertex array.
    edges : ndarray of int64, shape (E', 2)
        Edges re-indexed to the kept vertices, rows sorted lexicographically.
    summary : dict
        Counts of what each kind of entry removed.
    """

    kept_vertices: np.ndarray
    edges: np.ndarray
    summary: dict


def _match(tree: cKDTree, positions: np.ndarray, tolerance: float, what: str, source: str):
    if len(positions) == 0:
        return np.zeros(0, dtype=np.int64)
    distance, index = tree.query(positions)
    bad = np.flatnonzero(distance > tolerance)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{source}: {what} entry #{k} at {np.round(positions[k], 3).tolist()} mm matches "
            f"no vertex (nearest is {distance[k]:.3f} mm away, tolerance {tolerance} mm)"
        )
    return index.astype(np.int64)


def apply_curation(
    rest_positions: np.ndarray, edges: np.ndarray, curation: Curation
) -> CurationResult:
    """Apply a position-keyed curation to the t = 0 graph.

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
        Vertex positions at t = 0 in mm.
    edges : ndarray of int, shape (E, 2)
        Edge list (i < j).
    curation : Curation

    Returns
    -------
    CurationResult

    Raises
    ------
    InputError
        When an entry matches no vertex or edge, a crop removes nothing, or the
        curation removes every vertex or edge.
    """
    points = np.asarray(rest_positions, dtype=np.float64)
    edges = np.sort(np.asarray(edges, dtype=np.int64), axis=1)
    source, tol = curation.source, float(curation.tolerance_mm)
    tree = cKDTree(points)
    keep = np.ones(len(points), dtype=bool)
    summary = {"clusters_removed": 0, "edges_removed": 0, "cropped_vertices": 0}

    removed = _match(tree, np.asarray(curation.remove_clusters, float).reshape(-1, 3), tol,
                     "remove_clusters", source)
    keep[removed] = False
    summary["clusters_removed"] = int(len(np.unique(removed)))

    edge_ends = np.asarray(curation.remove_edges, float).reshape(-1, 2, 3)
    edge_codes = edges[:, 0] * len(points) + edges[:, 1]
    drop_codes = np.zeros(0, dtype=np.int64)
    if len(edge_ends):
        a = _match(tree, edge_ends[:, 0], tol, "remove_edges (first endpoint)", source)
        b = _match(tree, edge_ends[:, 1], tol, "remove_edges (second endpoint)", source)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        drop_codes = lo * len(points) + hi
        missing = np.flatnonzero(~np.isin(drop_codes, edge_codes))
        if missing.size:
            k = int(missing[0])
            raise InputError(
                f"{source}: remove_edges entry #{k} names vertices {int(lo[k])} and "
                f"{int(hi[k])}, which are not joined by an edge"
            )
        summary["edges_removed"] = int(len(np.unique(drop_codes)))

    inside = np.ones(len(points), dtype=bool)
    planes = np.asarray(curation.crop_planes, float).reshape(-1, 2, 3)
    if curation.crop_box is not None:
        box = np.asarray(curation.crop_box, float).reshape(2, 3)
        inside &= np.all((points >= box[0]) & (points <= box[1]), axis=1)
    for point, normal in planes:
        inside &= (points - point) @ normal >= 0
    if (curation.crop_box is not None or len(planes)) and inside.all():
        raise InputError(f"{source}: crop removes no vertex (check its coordinates and units)")
    summary["cropped_vertices"] = int((~inside & keep).sum())
    keep &= inside
    if not keep.any():
        raise InputError(f"{source}: curation removes every vertex")

    edge_keep = keep[edges[:, 0]] & keep[edges[:, 1]] & ~np.isin(edge_codes, drop_codes)
    if not edge_keep.any():
        raise InputError(f"{source}: curation removes every edge")
    kept_vertices = np.flatnonzero(keep)
    new_index = np.full(len(points), -1, dtype=np.int64)
    new_index[kept_vertices] = np.arange(len(kept_vertices))
    curated = new_index[edges[edge_keep]]
    curated = curated[np.lexsort((curated[:, 1], curated[:, 0]))]
    summary["edges_dropped_with_vertices"] = int(
        (~(keep[edges[:, 0]] & keep[edges[:, 1]])).sum())
    return CurationResult(kept_vertices, curated, summary)
