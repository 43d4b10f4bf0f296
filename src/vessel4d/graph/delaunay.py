"""Static connectivity: 3D Delaunay candidate edges pruned by length (paper Eq. 5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, QhullError

from vessel4d.settings import setting


@dataclass(frozen=True)
class GraphSettings:
    """Static connectivity (Eq. 5; config section ``graph``)."""

    gamma: float = setting(0.25, "keep Delaunay edges with d <= mean + gamma * std")
    min_face_angle_deg: float = setting(
        15.0, "surface triangles (for the surface strain) with a smaller interior angle "
              "are dropped (degrees; their strain amplifies tracking noise ~1/sin(angle))")

# The six vertex pairs of a tetrahedron.
_TET_PAIRS = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])


def delaunay_simplices(points_mm: np.ndarray) -> np.ndarray:
    """Tetrahedra of the 3D Delaunay tetrahedralisation.

    Parameters
    ----------
    points_mm : ndarray, shape (K, 3)
        Vertex positions in mm (K >= 5, not all coplanar).

    Returns
    -------
    simplices : ndarray of int64, shape (S, 4)

    Raises
    ------
    ValueError
        Fewer than 5 points, non-finite values or a degenerate (flat) point set.
    """
    points = np.asarray(points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_mm must be (K, 3), got {points.shape}")
    if len(points) < 5:
        raise ValueError(f"a 3D Delaunay graph needs at least 5 points, got {len(points)}")
    if not np.isfinite(points).all():
        raise ValueError("points_mm contains NaN or inf")
    try:
        simplices = Delaunay(points).simplices
    except QhullError as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ValueError(
            f"3D Delaunay failed: the {len(points)} points are degenerate "
            f"(coplanar or duplicated?): {first_line}"
        ) from None
    return simplices.astype(np.int64)


def candidate_edges(simplices: np.ndarray, n_points: int) -> np.ndarray:
    """Unique edges (i < j, rows sorted lexicographically) of tetrahedra, shape (E, 2)."""
    pairs = np.asarray(simplices, dtype=np.int64)[:, _TET_PAIRS].reshape(-1, 2)
    low, high = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    codes = np.unique(low * n_points + high)
    return np.stack(np.divmod(codes, n_points), axis=1)


def delaunay_candidates(points_mm: np.ndarray) -> np.ndarray:
    """Unique edges of the 3D Delaunay tetrahedralisation (:func:`delaunay_simplices`).

    Returns
    -------
    edges : ndarray of int64, shape (E, 2)
        Unique pairs (i < j), rows sorted lexicographically.
    """
    return candidate_edges(delaunay_simplices(points_mm), len(points_mm))


@dataclass(frozen=True)
class EdgePruning:
    """Result of :func:`prune_edges`.

    Attributes
    ----------
    edges : ndarray of int64, shape (E, 2)
        Retained edges, rows sorted lexicographically.
    n_candidates : int
    mean_mm, std_mm : float
        Candidate length mean and population standard deviation.
    threshold_mm : float
        ``mean_mm + gamma * std_mm``.
    """

    edges: np.ndarray
    n_candidates: int
    mean_mm: float
    std_mm: float
    threshold_mm: float


def prune_edges(points_mm: np.ndarray, candidates: np.ndarray, *,
                gamma: float = GraphSettings.gamma) -> EdgePruning:
    """Keep candidate edges with ``d_ij <= mean + gamma * std`` over the candidates.

    Parameters
    ----------
    points_mm : ndarray, shape (K, 3)
    candidates : ndarray of int, shape (E, 2)
        Unique candidate edges.
    gamma : float
        Pruning factor (paper: 0.25); the std is the population std (ddof 0).
    """
    points = np.asarray(points_mm, dtype=np.float64)
    candidates = np.asarray(candidates, dtype=np.int64)
    if len(candidates) == 0:
        raise ValueError("no candidate edges to prune")
    lengths = np.linalg.norm(points[candidates[:, 0]] - points[candidates[:, 1]], axis=1)
    mean, std = float(lengths.mean()), float(lengths.std())
    threshold = mean + gamma * std
    return EdgePruning(candidates[lengths <= threshold], len(candidates), mean, std, threshold)


def delaunay_edges(points_mm: np.ndarray, *, gamma: float = GraphSettings.gamma) -> np.ndarray:
    """Pruned 3D Delaunay edge graph.

    Candidate edges are the unique vertex pairs of the Delaunay tetrahedra
    (i < j); an edge is kept when its length ``d_ij <= mean + gamma * std`` of the
    candidate lengths (population std).

    Parameters
    ----------
    points_mm : ndarray, shape (K, 3)
        Vertex positions at t = 0 in mm.
    gamma : float
        Pruning factor (paper: 0.25).

    Returns
    -------
    edges : ndarray of int64, shape (E, 2)
        Retained edges (i < j), rows sorted lexicographically.
    """
    return prune_edges(points_mm, delaunay_candidates(points_mm), gamma=gamma).edges
