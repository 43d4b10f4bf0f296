"""The locked surface triangulation: Delaunay triangles whose three edges are locked edges.

The surface strain (:func:`vessel4d.metrics.surface_strain`) needs triangles on the
vessel wall, locked at t = 0 like the edges. A triangle of the 3D Delaunay
tetrahedralisation of the curated vertices is kept when all three of its sides are edges
of the locked graph: the length pruning and the curation have already removed every edge
that spans the lumen or the gap between nearby segments, so no kept triangle can span
them either, and Delaunay triangles never cross one another. A patch of four nearly
coplanar vertices (a flat Delaunay "sliver" with all six edges kept) contributes the
triangles of both its diagonals; each is a valid measurement of the same patch. Triangles
with an interior angle below ``min_angle_deg`` (the graph setting
``min_face_angle_deg``) are dropped: their rest frame is ill
conditioned, so a tracking error of a vertex enters the strain amplified by about
``1 / sin(angle)``.
"""

from __future__ import annotations

import numpy as np

#: The four triangular faces of a tetrahedron (vertex positions in a simplex).
_TET_FACES = np.array([(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)])

#: How the faces are chosen (recorded in the graph artifacts' params).
FACES_METHOD = "delaunay triangles with all three sides locked edges"


def min_interior_angles(points_mm: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Smallest interior angle of each triangle (degrees), shape (F,)."""
    points = np.asarray(points_mm, dtype=np.float64)
    corners = points[np.asarray(faces, dtype=np.int64)]
    angles = []
    for k in range(3):
        u = corners[:, (k + 1) % 3] - corners[:, k]
        v = corners[:, (k + 2) % 3] - corners[:, k]
        cos = np.einsum("fi,fi->f", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return np.min(angles, axis=0)


def _edge_codes(edges: np.ndarray, n: int) -> np.ndarray:
    locked = np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1)
    return np.unique(locked[:, 0] * n + locked[:, 1])


def _sides_in(faces: np.ndarray, codes: np.ndarray, n: int) -> np.ndarray:
    inside = np.ones(len(faces), dtype=bool)
    for a, b in ((0, 1), (0, 2), (1, 2)):
        inside &= np.isin(faces[:, a] * n + faces[:, b], codes)
    return inside


def surface_faces(points_mm: np.ndarray, simplices: np.ndarray, edges: np.ndarray, *,
                  min_angle_deg: float) -> np.ndarray:
    """Triangles of the Delaunay tetrahedra whose three sides are all in ``edges``.

    Parameters
    ----------
    points_mm : ndarray, shape (K, 3)
        Vertex positions at t = 0 (mm).
    simplices : ndarray of int, shape (S, 4)
        The Delaunay tetrahedra of the points
        (:func:`vessel4d.graph.delaunay.delaunay_simplices`).
    edges : ndarray of int, shape (E, 2)
        The graph's (pruned) edges.
    min_angle_deg : float
        Triangles with a smaller interior angle are dropped (degrees, in [0, 60)).

    Returns
    -------
    faces : ndarray of int64, shape (F, 3)
        Vertex indices, each row ascending, rows sorted lexicographically (possibly
        empty).
    """
    points = np.asarray(points_mm, dtype=np.float64)
    simplices = np.asarray(simplices, dtype=np.int64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_mm must be (K, 3), got {points.shape}")
    if simplices.ndim != 2 or simplices.shape[1] != 4:
        raise ValueError(f"simplices must be (S, 4), got {simplices.shape}")
    if not 0.0 <= min_angle_deg < 60.0:
        raise ValueError(f"min_angle_deg must be in [0, 60) degrees, got {min_angle_deg}")
    n = len(points)
    triangles = np.unique(np.sort(simplices[:, _TET_FACES].reshape(-1, 3), axis=1), axis=0)
    faces = triangles[_sides_in(triangles, _edge_codes(edges, n), n)]
    if len(faces) and min_angle_deg > 0:
        faces = faces[min_interior_angles(points, faces) >= min_angle_deg]
    return faces


def restrict_faces(faces: np.ndarray, kept_vertices: np.ndarray, edges: np.ndarray,
                   n_vertices: int) -> np.ndarray:
    """The faces that survive a curation, in the curated graph's vertex indices.

    A face is kept when its three vertices are kept and its three sides are edges of the
    curated graph (a removed edge removes the triangles it bounds).

    Parameters
    ----------
    faces : ndarray of int, shape (F, 3)
        Faces of the uncurated graph.
    kept_vertices : ndarray of int, shape (K',)
        Ascending indices (uncurated) of the kept vertices.
    edges : ndarray of int, shape (E', 2)
        The curated edges, in the curated (re-indexed) vertices.
    n_vertices : int
        Vertex count of the uncurated graph.

    Returns
    -------
    faces : ndarray of int64, shape (F', 3)
        Rows ascending and sorted lexicographically.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    new_index = np.full(n_vertices, -1, dtype=np.int64)
    new_index[np.asarray(kept_vertices, dtype=np.int64)] = np.arange(len(kept_vertices))
    mapped = new_index[faces]
    mapped = np.sort(mapped[(mapped >= 0).all(axis=1)], axis=1)
    k = len(kept_vertices)
    mapped = mapped[_sides_in(mapped, _edge_codes(edges, k), k)]
    return mapped[np.lexsort(mapped.T[::-1])] if len(mapped) else mapped
