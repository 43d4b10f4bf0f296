"""Cluster-centroid vertex trajectories (the paper's Eq. 2)."""

from __future__ import annotations

import numpy as np
from scipy import sparse


def membership_matrix(labels: np.ndarray) -> sparse.csr_matrix:
    """Sparse (K, N) 0/1 matrix: entry (k, n) is 1 where primitive n is in cluster k.

    Parameters
    ----------
    labels : ndarray of int, shape (N,)
        Cluster id 0..K-1; negative values belong to no cluster.
    """
    labels = np.asarray(labels)
    members = np.flatnonzero(labels >= 0)
    k = int(labels.max()) + 1 if members.size else 0
    data = np.ones(members.size, dtype=np.float64)
    return sparse.csr_matrix((data, (labels[members], members)), shape=(k, labels.size))


def track_clusters(
    positions_mm: np.ndarray,
    labels: np.ndarray,
    *,
    valid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Track each cluster as the centroid of its member primitives in every frame.

    Memberships are fixed (taken at t = 0). A cluster with no valid member in a
    frame keeps its previous position and is marked not present; one with no valid
    member at t = 0 takes its first later centroid (also marked not present).

    Parameters
    ----------
    positions_mm : ndarray, shape (T, N, 3)
        Primitive centres per frame in mm.
    labels : ndarray of int, shape (N,)
        Cluster id 0..K-1 per primitive; -1 for primitives in no cluster.
    valid : ndarray of bool, shape (T, N), optional
        False where a primitive is missing in a frame; default all valid.

    Returns
    -------
    vertices : ndarray, shape (T, K, 3)
        Vertex positions x_k(t) in mm (float64).
    present : ndarray of bool, shape (T, K)
        Whether the cluster had at least one valid member in the frame.

    Raises
    ------
    ValueError
        On inconsistent shapes, a cluster id with no member at all, or a cluster
        that has no valid member in any frame.
    """
    positions = np.asarray(positions_mm)
    labels = np.asarray(labels)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise ValueError(f"positions_mm must be (T, N, 3), got {positions.shape}")
    n_frames, n_points, _ = positions.shape
    if labels.shape != (n_points,):
        raise ValueError(f"labels must be ({n_points},), got {labels.shape}")
    membership = membership_matrix(labels)
    n_clusters = membership.shape[0]
    sizes = np.asarray(membership.sum(axis=1)).ravel()
    if np.any(sizes == 0):
        raise ValueError(f"cluster ids {np.flatnonzero(sizes == 0)[:10].tolist()} have no member")

    vertices = np.empty((n_frames, n_clusters, 3), dtype=np.float64)
    present = np.ones((n_frames, n_clusters), dtype=bool)
    frame_values = _FrameValues(positions)
    if valid is None:
        inverse_sizes = 1.0 / sizes
        for t in range(n_frames):
            vertices[t] = (membership @ frame_values(t)) * inverse_sizes[:, None]
        return vertices, present

    valid = np.asarray(valid, dtype=bool)
    if valid.shape != (n_frames, n_points):
        raise ValueError(f"valid must be ({n_frames}, {n_points}), got {valid.shape}")
    all_valid = valid.all(axis=1)
    for t in range(n_frames):
        if all_valid[t]:
            # Every member counts: counts == sizes and the frame needs no masking.
            vertices[t] = (membership @ frame_values(t)) / sizes[:, None]
            continue
        weights = valid[t].astype(np.float64)
        counts = membership @ weights
        # Invalid primitives may hold NaN; zero them rather than multiplying by 0.
        frame = np.where(valid[t][:, None], positions[t], 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            vertices[t] = (membership @ frame) / counts[:, None]
        present[t] = counts > 0
    never = ~present.any(axis=0)
    if never.any():
        raise ValueError(
            f"clusters {np.flatnonzero(never)[:10].tolist()} have no valid member in any frame"
        )
    first = np.argmax(present, axis=0)
    absent0 = ~present[0]
    vertices[0, absent0] = vertices[first[absent0], np.flatnonzero(absent0)]
    for t in np.flatnonzero(~present[1:].all(axis=1)) + 1:
        gone = ~present[t]
        vertices[t, gone] = vertices[t - 1, gone]
    return vertices, present


class _FrameValues:
    """``positions[t]`` as the float64 array the sparse product would convert it to.

    float32 frames are converted into one reused buffer instead of a fresh array per
    frame (the conversion is exact, so the sums are unchanged); other dtypes are
    passed through as they are.
    """

    def __init__(self, positions):
        self.positions = positions
        self.buffer = (np.empty(positions.shape[1:], dtype=np.float64)
                       if positions.dtype == np.float32 else None)

    def __call__(self, t):
        if self.buffer is None:
            return self.positions[t]
        self.buffer[...] = self.positions[t]
        return self.buffer
