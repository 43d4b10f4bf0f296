"""Spatial coherence filtering of the tracked displacement field (paper Eqs. 6-8).

Relaxed, robustly weighted graph smoothing of ``u_k(t) = x_k(t) - x_k(0)`` on the
locked edge graph: each vertex moves a fraction ``alpha`` of the way towards the
Huber-weighted mean of its neighbours' displacements, neighbours whose residual
exceeds ``tau = kappa * s`` (``s`` a per-frame MAD scale) being down-weighted.
"""

from __future__ import annotations

import numpy as np

# Bound on frames x edges processed at once, to keep memory flat on long sequences.
_EDGE_FRAMES_PER_CHUNK = 4_000_000


def spatial_coherence_filter(
    vertices: np.ndarray,
    edges: np.ndarray,
    *,
    present: np.ndarray | None = None,
    alpha: float = 0.1,
    kappa: float = 2.5,
    iterations: int = 1,
    robust: bool = True,
    eps: float = 1e-12,
) -> np.ndarray:
    """Smooth vertex displacements on the fixed graph, frame by frame.

    For every frame, with ``u = x(t) - x(0)`` and residuals ``r_kj = ||u_k - u_j||``:

    - the robust scale ``s = median_E |r - median_E r| + eps`` is computed once from
      the unfiltered ``u`` (Eq. 8), and ``tau = kappa * s``;
    - each iteration recomputes residuals from the current ``u``, weights
      ``w_kj = 1`` if ``r_kj <= tau`` else ``tau / (r_kj + eps)`` (all 1 when
      ``robust`` is False), and updates all vertices at once (Jacobi):
      ``u_k <- (1 - alpha) u_k + alpha sum_j w_kj u_j / (sum_j w_kj + eps)`` (Eq. 6).

    Vertices not present in a frame, and vertices with no neighbour, are left
    unchanged in that frame but still act as neighbours of others.

    Parameters
    ----------
    vertices : ndarray, shape (T, K, 3)
        Vertex trajectories in mm; frame 0 is the displacement reference.
    edges : ndarray of int, shape (E, 2)
        Undirected edges of the locked graph.
    present : ndarray of bool, shape (T, K), optional
        Whether each vertex was observed in each frame; default all True.
    alpha : float
        Relaxation factor (paper: 0.1).
    kappa : float
        Huber threshold in units of the MAD scale (paper: 2.5).
    iterations : int
        Number of Jacobi iterations (paper: 1).
    robust : bool
        Use the Huber-like weights; plain Laplacian relaxation when False.
    eps : float
        Numerical stabiliser of the MAD scale and the weight denominators (1e-12).

    Returns
    -------
    filtered : ndarray, shape (T, K, 3)
        ``x(0) + u`` after filtering (float64); frame 0 is returned unchanged.
    """
    x = np.asarray(vertices, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"vertices must be (T, K, 3), got {x.shape}")
    n_frames, n_vertices, _ = x.shape
    if edges.ndim != 2 or edges.shape[1] != 2:
        raise ValueError(f"edges must be (E, 2), got {edges.shape}")
    if edges.size and (edges.min() < 0 or edges.max() >= n_vertices):
        raise ValueError(f"edge indices must lie in [0, {n_vertices})")
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    if present is None:
        present = np.ones((n_frames, n_vertices), dtype=bool)
    present = np.asarray(present, dtype=bool)
    if present.shape != (n_frames, n_vertices):
        raise ValueError(f"present must be ({n_frames}, {n_vertices}), got {present.shape}")

    out = x.copy()
    if iterations == 0 or len(edges) == 0:
        return out
    degree = np.bincount(edges.ravel(), minlength=n_vertices)
    chunk = max(1, _EDGE_FRAMES_PER_CHUNK // len(edges))
    for start in range(1, n_frames, chunk):
        stop = min(start + chunk, n_frames)
        update = present[start:stop] & (degree > 0)
        u = x[start:stop] - x[0]
        u_filtered = _filter_chunk(u, edges, update, alpha, kappa, iterations, robust, eps)
        out[start:stop] = np.where(update[..., None], x[0] + u_filtered, x[start:stop])
    return out


def _edge_residuals(u: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.linalg.norm(u[:, edges[:, 0]] - u[:, edges[:, 1]], axis=-1)


def _filter_chunk(u, edges, update, alpha, kappa, iterations, robust, eps):
    n_frames, n_vertices, _ = u.shape
    i, j = edges[:, 0], edges[:, 1]
    residuals = _edge_residuals(u, edges)
    scale = np.median(np.abs(residuals - np.median(residuals, axis=1, keepdims=True)),
                      axis=1) + eps
    tau = (kappa * scale)[:, None]
    # Flattened (frame, vertex) targets for both directions of every edge.
    frame_offset = (np.arange(n_frames) * n_vertices)[:, None]
    targets = np.concatenate([i + frame_offset, j + frame_offset], axis=1).ravel()
    size = n_frames * n_vertices
    for iteration in range(iterations):
        if iteration:
            residuals = _edge_residuals(u, edges)
        if robust:
            weights = np.where(residuals <= tau, 1.0, tau / (residuals + eps))
        else:
            weights = np.ones_like(residuals)
        weights2 = np.concatenate([weights, weights], axis=1).ravel()
        denominator = np.bincount(targets, weights=weights2, minlength=size)
        neighbour_mean = np.empty_like(u)
        for c in range(3):
            sources = np.concatenate([u[:, j, c], u[:, i, c]], axis=1).ravel()
            numerator = np.bincount(targets, weights=weights2 * sources, minlength=size)
            neighbour_mean[..., c] = (numerator / (denominator + eps)).reshape(n_frames, n_vertices)
        u = np.where(update[..., None], (1 - alpha) * u + alpha * neighbour_mean, u)
    return u
