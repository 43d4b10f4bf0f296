"""Two-stage clustering: KMeans on colour, then DBSCAN on position per colour group.

The paper's Eq. 1: primitives are first split into ``K_c`` colour groups so that
differently coloured points are never merged, then each group is split into
spatially connected components with DBSCAN (eps 0.7 mm, minPts 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.cluster import DBSCAN, KMeans

from vessel4d.settings import setting


@dataclass(frozen=True)
class ClusterSettings:
    """Two-stage clustering at t = 0 (Eq. 1; config section ``cluster``)."""

    n_color_groups: int = setting(5, "K_c, the KMeans colour groups")
    eps_mm: float = setting(0.7, "DBSCAN eps (mm)")
    min_samples: int = setting(3, "DBSCAN minPts (counting the point itself)")
    seed: int = setting(0, "KMeans random state")


def kmeans_color_groups(
    colors: np.ndarray, *, n_color_groups: int = ClusterSettings.n_color_groups,
    seed: int = ClusterSettings.seed
) -> tuple[np.ndarray, np.ndarray]:
    """Group primitives by colour with KMeans.

    Groups are renumbered so that group 0 is the one containing primitive 0, group 1
    the next group met in index order, and so on: the numbering does not depend on
    KMeans' arbitrary label permutation.

    Parameters
    ----------
    colors : ndarray, shape (N, 3)
        RGB in [0, 1].
    n_color_groups : int
        Number of colour groups ``K_c`` (paper: 5). Reduced to the number of
        distinct colours when there are fewer.
    seed : int
        KMeans random state.

    Returns
    -------
    groups : ndarray of int, shape (N,)
        Colour group per primitive, 0..K_c-1.
    centers : ndarray, shape (K_c, 3)
        Group centres in RGB, in the renumbered order.
    """
    colors = np.asarray(colors, dtype=np.float64)
    if colors.ndim != 2 or colors.shape[1] != 3 or len(colors) == 0:
        raise ValueError(f"colors must be a non-empty (N, 3) array, got {colors.shape}")
    if n_color_groups < 1:
        raise ValueError(f"n_color_groups must be >= 1, got {n_color_groups}")
    # Distinct colours via a byte view of each row (+ 0.0 folds -0.0 into 0.0): a
    # cheaper sort than np.unique(axis=0).
    rows = np.ascontiguousarray(colors + 0.0).view(np.dtype((np.void, 3 * colors.itemsize)))
    k = min(n_color_groups, len(np.unique(rows)))
    if k == 1:
        return np.zeros(len(colors), dtype=np.int64), colors.mean(axis=0, keepdims=True)
    model = KMeans(n_clusters=k, random_state=seed, n_init="auto").fit(colors)
    raw = model.labels_
    _, first_index = np.unique(raw, return_index=True)
    order = np.argsort(first_index)  # raw labels in order of first appearance
    remap = np.empty(k, dtype=np.int64)
    remap[order] = np.arange(k)
    return remap[raw], model.cluster_centers_[order]


def dbscan_within_groups(
    points_mm: np.ndarray,
    groups: np.ndarray,
    *,
    eps_mm: float = ClusterSettings.eps_mm,
    min_samples: int = ClusterSettings.min_samples,
) -> np.ndarray:
    """Split each colour group into DBSCAN-connected spatial components.

    Parameters
    ----------
    points_mm : ndarray, shape (N, 3)
        Primitive positions at t = 0 in mm.
    groups : ndarray of int, shape (N,)
        Colour group per primitive; negative values are excluded (label -1).
    eps_mm : float
        DBSCAN neighbourhood radius (paper: 0.7 mm).
    min_samples : int
        DBSCAN minPts, counting the point itself (paper: 3).

    Returns
    -------
    labels : ndarray of int, shape (N,)
        Cluster id 0..K-1, -1 for DBSCAN noise and excluded primitives. Clusters are
        numbered by their lowest member index, so the numbering is a function of
        the input alone.
    """
    points = np.asarray(points_mm, dtype=np.float64)
    groups = np.asarray(groups)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_mm must be (N, 3), got {points.shape}")
    if groups.shape != (len(points),):
        raise ValueError(f"groups must be ({len(points)},), got {groups.shape}")
    provisional = np.full(len(points), -1, dtype=np.int64)
    offset = 0
    for group in np.unique(groups[groups >= 0]):
        members = np.flatnonzero(groups == group)
        # ball_tree: same neighbourhoods (d <= eps), about twice as fast here as the default.
        local = DBSCAN(eps=eps_mm, min_samples=min_samples,
                       algorithm="ball_tree").fit(points[members]).labels_
        clustered = local >= 0
        provisional[members[clustered]] = local[clustered] + offset
        offset += int(local.max()) + 1 if clustered.any() else 0
    labels = np.full(len(points), -1, dtype=np.int64)
    assigned = provisional >= 0
    if assigned.any():
        ids, first_index, inverse = np.unique(
            provisional[assigned], return_index=True, return_inverse=True
        )
        rank = np.empty(len(ids), dtype=np.int64)
        rank[np.argsort(np.flatnonzero(assigned)[first_index])] = np.arange(len(ids))
        labels[assigned] = rank[inverse]
    return labels


def cluster_primitives(
    points_mm: np.ndarray,
    colors: np.ndarray,
    *,
    n_color_groups: int = ClusterSettings.n_color_groups,
    eps_mm: float = ClusterSettings.eps_mm,
    min_samples: int = ClusterSettings.min_samples,
    seed: int = ClusterSettings.seed,
) -> np.ndarray:
    """Cluster primitives: KMeans on RGB, then DBSCAN on XYZ within each colour group.

    Parameters
    ----------
    points_mm : ndarray, shape (N, 3)
        Primitive positions at t = 0 in mm.
    colors : ndarray, shape (N, 3)
        RGB in [0, 1].
    n_color_groups, eps_mm, min_samples, seed
        See :func:`kmeans_color_groups` and :func:`dbscan_within_groups`.

    Returns
    -------
    labels : ndarray of int, shape (N,)
        Cluster id 0..K-1 numbered by lowest member index; -1 for noise.
    """
    points = np.asarray(points_mm, dtype=np.float64)
    colors = np.asarray(colors, dtype=np.float64)
    if points.shape != colors.shape:
        raise ValueError(f"points_mm {points.shape} and colors {colors.shape} must match")
    groups, _ = kmeans_color_groups(colors, n_color_groups=n_color_groups, seed=seed)
    return dbscan_within_groups(points, groups, eps_mm=eps_mm, min_samples=min_samples)
