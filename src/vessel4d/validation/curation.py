"""Ground-truth labels of graph edges on the synthetic phantom, and curation scores.

An edge of the t = 0 graph is a straight segment between two tracked surface
points. On the synthetic phantom the true surface is known, so each edge is
labelled by where its straight segment goes:

- ``outside``: some point of it lies more than ``outside_tolerance_mm`` outside
  the vessel wall: it crosses the gap between two vessel segments (or leaves the
  vessel some other way). These are the "edges spanning nearby trunks" the paper's
  curation removes.
- ``lumen``: not outside, and some point lies more than ``lumen_tolerance_mm``
  inside the wall: a chord through the vessel's lumen. Real: the pruned Delaunay
  graph of a tube has many, and they carry the tube's deformation.
- ``surface``: every point within the tolerances of the wall.

``true`` edges are ``surface`` and ``lumen`` together. The signed distance is taken
to dense true-surface samples with their outward normals (positive outside), which
is exact to the sample spacing near the wall. Arrays only.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

EDGE_LABELS = ("surface", "lumen", "outside")


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normals of counter-clockwise (outward) triangles, shape (F, 3)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def signed_distance(points: np.ndarray, surface_points: np.ndarray,
                    surface_normals: np.ndarray) -> np.ndarray:
    """Signed distance (mm) of points to a sampled surface, positive outside.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
    surface_points : ndarray, shape (S, 3)
        Dense samples of a closed surface (mm).
    surface_normals : ndarray, shape (S, 3)
        Outward unit normal at each sample.

    Returns
    -------
    ndarray, shape (N,)
        Distance to the nearest sample, signed by the side of its tangent plane.
    """
    distance, nearest = cKDTree(surface_points).query(np.asarray(points, dtype=np.float64))
    side = np.einsum("ij,ij->i", points - surface_points[nearest], surface_normals[nearest])
    return np.where(side >= 0, distance, -distance)


def label_edges(rest_positions: np.ndarray, edges: np.ndarray, surface_points: np.ndarray,
                surface_normals: np.ndarray, *, outside_tolerance_mm: float = 0.5,
                lumen_tolerance_mm: float = 0.5, samples_per_edge: int = 21) -> np.ndarray:
    """Label each edge ``surface``, ``lumen`` or ``outside`` (see the module doc).

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
        Graph vertices at t = 0 (mm).
    edges : ndarray of int, shape (E, 2)
    surface_points, surface_normals : ndarray, shape (S, 3)
        True t = 0 surface samples and outward normals.
    outside_tolerance_mm, lumen_tolerance_mm : float, optional
        How far outside / inside the wall a point of the edge must be.
    samples_per_edge : int, optional
        Points per edge, evenly spaced, endpoints included.

    Returns
    -------
    ndarray of str, shape (E,)
    """
    rest = np.asarray(rest_positions, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    s = np.linspace(0.0, 1.0, samples_per_edge)
    a, b = rest[edges[:, 0]], rest[edges[:, 1]]
    points = a[:, None] + s[None, :, None] * (b - a)[:, None]
    sd = signed_distance(points.reshape(-1, 3), surface_points,
                         surface_normals).reshape(len(edges), samples_per_edge)
    outside = sd.max(axis=1) > outside_tolerance_mm
    lumen = ~outside & (sd.min(axis=1) < -lumen_tolerance_mm)
    return np.where(outside, "outside", np.where(lumen, "lumen", "surface"))


def curation_scores(labels: np.ndarray, removed: np.ndarray) -> pd.DataFrame:
    """How many edges of each label a curation removes.

    Parameters
    ----------
    labels : ndarray of str, shape (E,)
        From :func:`label_edges`.
    removed : ndarray of bool, shape (E,)
        Edge removed by the curation (listed, or dropped with a removed vertex).

    Returns
    -------
    DataFrame
        One row per label and one for ``true`` (surface + lumen): ``label``,
        ``edges``, ``removed``, ``fraction_removed``, ``fraction_kept`` (NaN where a
        label has no edge).
    """
    labels = np.asarray(labels)
    removed = np.asarray(removed, dtype=bool)
    rows = []
    groups = [(name, labels == name) for name in EDGE_LABELS]
    groups.append(("true", labels != "outside"))
    for name, member in groups:
        n, r = int(member.sum()), int((member & removed).sum())
        rows.append({"label": name, "edges": n, "removed": r,
                     "fraction_removed": r / n if n else np.nan,
                     "fraction_kept": (n - r) / n if n else np.nan})
    return pd.DataFrame(rows)
