"""Automatic curation suggestions for the t = 0 graph.

The paper's manual curation removes "extraneous clusters", standardises the crop
length and removes "implausible edges, e.g. edges spanning nearby trunks". Here the
same three edits are proposed from the data, as a position-keyed
:class:`~vessel4d.graph.curation.Curation` the user accepts, edits or rejects:

- **Spanning edges.** A pruned Delaunay edge between two vessel segments that lie
  close together (the crotch of a bifurcation, a loop running beside its parent)
  crosses empty space: points sampled along it are far from every reconstructed
  primitive (it leaves the reconstructed surface, gap > ``max_gap_mm``) AND project
  outside the vessel's silhouette, beyond its endpoints, in two views (it leaves the
  visual hull: by more than ``min_outside_px`` in one, ``min_second_view_px`` in
  another). Both are needed: the pruned Delaunay graph also has
  many real chords through a vessel's lumen, which are as far from the surface but
  stay inside every silhouette; and an edge that runs along the wall can graze a
  slightly eroded mask. The primitives are the reconstruction's own Gaussians (the
  dark wall included, before the colour filter of the clustering).
- **Extraneous clusters.** After those edges are gone, connected components with
  fewer than ``min_component_vertices`` vertices, or farther than
  ``max_component_distance_mm`` from the largest component, are proposed for removal
  (floaters, reflections, debris).
- **Crop.** An optional box and/or a length along the vessel's principal axis,
  written as the curation file's crop box and planes.

Arrays only (numpy, scipy); the stage in :mod:`vessel4d.stages` reads and writes files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from vessel4d.graph.curation import Curation


def edge_samples(rest_positions: np.ndarray, edges: np.ndarray, *, spacing_mm: float = 0.1,
                 end_margin_mm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Points along each edge, about ``spacing_mm`` apart.

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
        Vertex positions (mm).
    edges : ndarray of int, shape (E, 2)
    spacing_mm : float, optional
        Sample spacing along each edge; every edge gets at least its mid point.
    end_margin_mm : float, optional
        Length at each end left unsampled (a vertex need not lie on the surface).

    Returns
    -------
    samples : ndarray, shape (S, 3)
        Sample positions (mm); sample k of an edge cut into n equal pieces sits at
        the centre of piece k.
    edge_of : ndarray of int64, shape (S,)
        Edge index of each sample.
    """
    rest = np.asarray(rest_positions, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    a, b = rest[edges[:, 0]], rest[edges[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    counts = np.maximum(1, np.ceil((length - 2 * end_margin_mm) / spacing_mm).astype(int))
    edge_of = np.repeat(np.arange(len(edges)), counts)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    k = np.arange(len(edge_of)) - start[edge_of]
    inner = np.clip(1 - 2 * end_margin_mm / np.maximum(length, 1e-12), 0, 1)[edge_of]
    s = 0.5 + inner * ((k + 0.5) / counts[edge_of] - 0.5)
    return a[edge_of] + s[:, None] * (b - a)[edge_of], edge_of


def _per_edge_max(values: np.ndarray, edge_of: np.ndarray, n_edges: int) -> np.ndarray:
    out = np.full(n_edges, -np.inf)
    np.maximum.at(out, edge_of, values)
    return out


def edge_gaps(rest_positions: np.ndarray, edges: np.ndarray, support: np.ndarray, *,
              spacing_mm: float = 0.1, end_margin_mm: float = 0.0) -> np.ndarray:
    """Largest distance from points along each edge to the nearest support point.

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
        Vertex positions (mm).
    edges : ndarray of int, shape (E, 2)
    support : ndarray, shape (P, 3)
        Points that sample the reconstructed surface (mm), e.g. primitive centres.
    spacing_mm, end_margin_mm : float, optional
        See :func:`edge_samples`.

    Returns
    -------
    ndarray of float64, shape (E,)
        ``max_s min_p ||x(s) - p||`` over the samples ``x(s)`` of each edge (mm).
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    support = np.asarray(support, dtype=np.float64).reshape(-1, 3)
    if len(edges) == 0:
        return np.zeros(0)
    if len(support) == 0:
        raise ValueError("edge_gaps: no support points")
    samples, edge_of = edge_samples(rest_positions, edges, spacing_mm=spacing_mm,
                                    end_margin_mm=end_margin_mm)
    distance, _ = cKDTree(support).query(samples)
    return _per_edge_max(distance, edge_of, len(edges))


def silhouette_distance(masks: np.ndarray, K: np.ndarray, R_cam_world: np.ndarray,
                        t_cam_world: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed distance (px) of projected points to each view's silhouette.

    Parameters
    ----------
    masks : ndarray of bool, shape (V, H, W)
        Vessel masks of one frame.
    K : ndarray, shape (V, 3, 3)
        Pinhole intrinsics (px), no distortion (the prepared views').
    R_cam_world : ndarray, shape (V, 3, 3)
    t_cam_world : ndarray, shape (V, 3)
        World -> camera (mm): ``p_cam = R p + t``.
    points : ndarray, shape (S, 3)
        World points (mm).

    Returns
    -------
    ndarray of float64, shape (V, S)
        Bilinearly interpolated signed Euclidean distance to the mask boundary (px):
        positive outside the mask, negative inside. Points behind a camera or
        projecting outside its image get the value at the nearest border pixel.
    """
    from scipy import ndimage

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty((len(masks), len(points)))
    for v, mask in enumerate(np.asarray(masks, dtype=bool)):
        signed = (ndimage.distance_transform_edt(~mask)
                  - ndimage.distance_transform_edt(mask))
        cam = points @ np.asarray(R_cam_world[v]).T + np.asarray(t_cam_world[v])
        z = np.where(cam[:, 2] > 1e-9, cam[:, 2], np.nan)
        uv = cam[:, :2] / z[:, None] @ np.asarray(K[v])[:2, :2].T + np.asarray(K[v])[:2, 2]
        uv = np.nan_to_num(uv, nan=-1.0)
        # OpenCV pixel centres sit at integer coordinates, as map_coordinates expects.
        out[v] = ndimage.map_coordinates(signed, [uv[:, 1], uv[:, 0]], order=1,
                                         mode="nearest")
    return out


def edge_silhouette_excess(rest_positions: np.ndarray, edges: np.ndarray, masks: np.ndarray,
                           K: np.ndarray, R_cam_world: np.ndarray, t_cam_world: np.ndarray,
                           *, spacing_mm: float = 0.1,
                           end_margin_mm: float = 0.0) -> np.ndarray:
    """How far (px) each edge leaves each view's silhouette, beyond its endpoints.

    Parameters
    ----------
    rest_positions, edges
        The graph (mm).
    masks, K, R_cam_world, t_cam_world
        One frame's views, as in :func:`silhouette_distance`.
    spacing_mm, end_margin_mm : float, optional
        See :func:`edge_samples`.

    Returns
    -------
    ndarray of float64, shape (V, E)
        Per view, the largest :func:`silhouette_distance` of the edge's samples less
        how far its endpoints are outside (0 when both project inside). Measured
        from the endpoints, a view whose mask misses this part of the vessel (its
        endpoints project outside too) does not count against the edge.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) == 0:
        return np.zeros((len(masks), 0))
    samples, edge_of = edge_samples(rest_positions, edges, spacing_mm=spacing_mm,
                                    end_margin_mm=end_margin_mm)
    # One call for samples and endpoints: each view's distance transform is computed once.
    rest = np.asarray(rest_positions, dtype=np.float64).reshape(-1, 3)
    distance = silhouette_distance(masks, K, R_cam_world, t_cam_world,
                                   np.vstack([samples, rest]))
    along, ends = distance[:, :len(samples)], distance[:, len(samples):]
    excess = np.empty((len(masks), len(edges)))
    for v in range(len(masks)):
        endpoint = np.maximum(np.maximum(ends[v, edges[:, 0]], ends[v, edges[:, 1]]), 0.0)
        excess[v] = _per_edge_max(along[v], edge_of, len(edges)) - endpoint
    return excess


def component_labels(n_vertices: int, edges: np.ndarray) -> np.ndarray:
    """Connected-component id of each vertex (0 = the largest component)."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    adjacency = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                           shape=(n_vertices, n_vertices))
    _, labels = connected_components(adjacency, directed=False)
    sizes = np.bincount(labels)
    # Renumber by decreasing size (ties by first vertex) so 0 is the main component.
    first = np.full(len(sizes), n_vertices)
    np.minimum.at(first, labels, np.arange(n_vertices))
    order = np.lexsort((first, -sizes))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[labels]


def extraneous_vertices(rest_positions: np.ndarray, edges: np.ndarray, *,
                        min_component_vertices: int = 10,
                        max_component_distance_mm: float = 3.0) -> np.ndarray:
    """Vertices of small or far-away components.

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
    edges : ndarray of int, shape (E, 2)
    min_component_vertices : int, optional
        Components with fewer vertices are extraneous (the largest one never is).
    max_component_distance_mm : float, optional
        Components whose closest vertex is farther than this from the largest
        component are extraneous, whatever their size.

    Returns
    -------
    ndarray of bool, shape (K,)
    """
    rest = np.asarray(rest_positions, dtype=np.float64)
    labels = component_labels(len(rest), edges)
    main = labels == 0
    flagged = np.zeros(len(rest), dtype=bool)
    if main.all():
        return flagged
    sizes = np.bincount(labels)
    distance, _ = cKDTree(rest[main]).query(rest[~main])
    nearest = np.full(len(sizes), np.inf)
    np.minimum.at(nearest, labels[~main], distance)
    bad = (sizes < min_component_vertices) | (nearest > max_component_distance_mm)
    bad[0] = False
    flagged[bad[labels]] = True
    return flagged


def length_crop_planes(rest_positions: np.ndarray, length_mm: float, *,
                       center_mm: np.ndarray | None = None,
                       axis: np.ndarray | None = None) -> np.ndarray:
    """Two crop planes keeping a slab ``length_mm`` long along the vessel axis.

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
    length_mm : float
        Length kept (mm), centred on ``center_mm``.
    center_mm : ndarray, shape (3,), optional
        Slab centre; default the vertices' centroid.
    axis : ndarray, shape (3,), optional
        Slab direction; default the principal axis of the vertices (largest
        variance), signed so that its largest component is positive.

    Returns
    -------
    ndarray, shape (2, 2, 3)
        ``[point, normal]`` per plane, normals pointing into the kept slab.
    """
    rest = np.asarray(rest_positions, dtype=np.float64)
    if not length_mm > 0:
        raise ValueError(f"length_mm must be positive, got {length_mm!r}")
    center = rest.mean(axis=0) if center_mm is None else np.asarray(center_mm, float)
    if axis is None:
        _, _, vt = np.linalg.svd(rest - rest.mean(axis=0), full_matrices=False)
        axis = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    half = 0.5 * float(length_mm)
    return np.array([[center - half * axis, axis], [center + half * axis, -axis]])


@dataclass(frozen=True)
class Suggestions:
    """Automatic curation suggestions.

    Attributes
    ----------
    curation : Curation
        The position-keyed edits (what the suggestion file holds).
    spanning : ndarray of bool, shape (E,)
        Edges proposed as spanning (before vertex removal).
    gaps_mm : ndarray of float64, shape (E,)
        Largest sample-to-support distance of each edge (mm).
    outside_px : ndarray of float64, shape (V, E) or None
        Silhouette excess of each edge in each view (px), when views were given.
    extraneous : ndarray of bool, shape (K,)
        Vertices proposed for removal as extraneous clusters.
    summary : dict
        Counts, for logs and the file header.
    """

    curation: Curation
    spanning: np.ndarray
    gaps_mm: np.ndarray
    outside_px: np.ndarray | None
    extraneous: np.ndarray
    summary: dict


def suggest_curation(rest_positions: np.ndarray, edges: np.ndarray, support: np.ndarray, *,
                     outside_px: np.ndarray | None = None,
                     max_gap_mm: float = 0.5, min_outside_px: float = 1.0,
                     min_second_view_px: float = 0.25,
                     sample_spacing_mm: float = 0.1,
                     end_margin_mm: float = 0.0, min_component_vertices: int = 10,
                     max_component_distance_mm: float = 3.0,
                     crop_box_mm: np.ndarray | None = None,
                     crop_length_mm: float | None = None,
                     crop_center_mm: np.ndarray | None = None,
                     crop_axis: np.ndarray | None = None,
                     tolerance_mm: float = 0.05) -> Suggestions:
    """Propose spanning-edge removals, extraneous clusters and a crop.

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
        Vertex positions at t = 0 (mm).
    edges : ndarray of int, shape (E, 2)
    support : ndarray, shape (P, 3)
        Surface samples at t = 0 (mm): the reconstruction's primitive centres.
    outside_px : ndarray, shape (V, E), optional
        :func:`edge_silhouette_excess` of each edge in each view at t = 0. Without it no edge is
        proposed as spanning: distance to the surface alone cannot tell an edge
        across the gap between two vessels from a chord through one vessel's
        lumen, which the pruned Delaunay graph has many of and which are real.
    max_gap_mm : float, optional
        An edge spans a gap when a sample is farther than this from every support
        point (it leaves the reconstructed surface) ...
    min_outside_px : float, optional
        ... and it leaves one view's silhouette by more than this (it leaves the visual
        hull, so it is outside the vessel, not in its lumen) ...
    min_second_view_px : float, optional
        ... and a second view's by more than this (one view's mask with a hole or a
        notch, from clutter or glare, must not cut a real edge).
    sample_spacing_mm, end_margin_mm : float, optional
        See :func:`edge_samples`.
    min_component_vertices, max_component_distance_mm : optional
        See :func:`extraneous_vertices`.
    crop_box_mm : ndarray, shape (2, 3), optional
        ``[min, max]`` box to keep.
    crop_length_mm, crop_center_mm, crop_axis : optional
        A slab to keep (see :func:`length_crop_planes`); none by default.
    tolerance_mm : float, optional
        Matching tolerance written into the curation (the positions are the
        vertices' own, so a small one).

    Returns
    -------
    Suggestions
    """
    rest = np.asarray(rest_positions, dtype=np.float64)
    edges = np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1)
    gaps = edge_gaps(rest, edges, support, spacing_mm=sample_spacing_mm,
                     end_margin_mm=end_margin_mm)
    if outside_px is None:
        spanning = np.zeros(len(edges), dtype=bool)
    else:
        outside_px = np.asarray(outside_px, dtype=np.float64)
        if outside_px.ndim != 2 or outside_px.shape[1] != len(edges) or len(outside_px) < 2:
            raise ValueError(f"outside_px must have shape (V >= 2, {len(edges)}), "
                             f"got {outside_px.shape}")
        ranked = np.sort(outside_px, axis=0)
        spanning = ((gaps > max_gap_mm) & (ranked[-1] > min_outside_px)
                    & (ranked[-2] > min_second_view_px))
    extraneous = extraneous_vertices(rest, edges[~spanning],
                                     min_component_vertices=min_component_vertices,
                                     max_component_distance_mm=max_component_distance_mm)
    # An edge of a removed vertex goes with it; listing it too would only be noise.
    listed = spanning & ~extraneous[edges[:, 0]] & ~extraneous[edges[:, 1]]
    planes = np.zeros((0, 2, 3))
    if crop_length_mm is not None:
        planes = length_crop_planes(rest, crop_length_mm, center_mm=crop_center_mm,
                                    axis=crop_axis)
    box = None if crop_box_mm is None else np.asarray(crop_box_mm, float).reshape(2, 3)
    curation = Curation(
        remove_clusters=rest[extraneous],
        remove_edges=rest[edges[listed]],
        crop_box=box,
        crop_planes=planes,
        tolerance_mm=tolerance_mm,
        source="automatic suggestions",
    )
    summary = {
        "vertices": int(len(rest)),
        "edges": int(len(edges)),
        "spanning_edges": int(spanning.sum()),
        "extraneous_clusters": int(extraneous.sum()),
        "components": int(component_labels(len(rest), edges[~spanning]).max() + 1)
        if len(rest) else 0,
        "spanning_test": "surface gap and silhouette" if outside_px is not None
        else "off (no views)",
    }
    return Suggestions(curation, spanning, gaps, outside_px, extraneous, summary)
