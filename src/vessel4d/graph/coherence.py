"""Spatial coherence filtering of the tracked displacement field (paper Eqs. 6-8).

Relaxed, robustly weighted graph smoothing of ``u_k(t) = x_k(t) - x_k(0)`` on the
locked edge graph: each vertex moves a fraction ``alpha`` of the way towards the
Huber-weighted mean of its neighbours' displacements, neighbours whose residual
exceeds ``tau = kappa * s`` (``s`` a per-frame MAD scale) being down-weighted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from vessel4d.geometry import edge_lengths
from vessel4d.settings import setting


@dataclass(frozen=True)
class CoherenceSettings:
    """Spatial coherence filtering (Eqs. 6-8; config section ``coherence``)."""

    alpha: float = setting(0.1, "relaxation towards the weighted neighbour mean")
    kappa: float = setting(2.5, "Huber threshold tau = kappa * MAD scale")
    iterations: int = setting(1, "Jacobi iterations per frame")
    robust: bool = setting(True, "Huber-like weights (off: plain Laplacian relaxation)")
    eps: float = setting(1e-12, "numerical stabiliser")

# Bound on frames x edges processed at once: keeps memory flat on long sequences and
# the per-block temporaries in cache (the result does not depend on it).
_EDGE_FRAMES_PER_CHUNK = 65_536


def spatial_coherence_filter(
    vertices: np.ndarray,
    edges: np.ndarray,
    *,
    present: np.ndarray | None = None,
    alpha: float = CoherenceSettings.alpha,
    kappa: float = CoherenceSettings.kappa,
    iterations: int = CoherenceSettings.iterations,
    robust: bool = CoherenceSettings.robust,
    eps: float = CoherenceSettings.eps,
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
    if iterations == 0 or len(edges) == 0 or n_frames < 2:
        return out
    degree = np.bincount(edges.ravel(), minlength=n_vertices)
    chunk = max(1, _EDGE_FRAMES_PER_CHUNK // len(edges))
    plan = _Plan(edges, n_vertices, min(chunk, n_frames - 1))
    for start in range(1, n_frames, chunk):
        stop = min(start + chunk, n_frames)
        update = present[start:stop] & (degree > 0)
        u = x[start:stop] - x[0]
        u_filtered = _filter_chunk(u, plan, update, alpha, kappa, iterations, robust, eps)
        out[start:stop] = np.where(update[..., None], x[0] + u_filtered, x[start:stop])
    return out


class _Plan:
    """Index structures shared by all frame blocks of one call.

    The neighbour sums of Eq. 6 for a block of frames are one sparse product: a
    block-diagonal (frames x K, frames x K) matrix whose row (t, k) holds the weight
    of each edge at k in frame t, in the column of the neighbour. Row k lists the
    edges with i_e = k (neighbour j_e) and then those with j_e = k (neighbour i_e),
    each in ascending edge order: the terms and summation order of a scatter-add
    over ``[i..., j...]``.
    """

    def __init__(self, edges, n_vertices, max_frames):
        i, j = edges[:, 0], edges[:, 1]
        n_edges = len(edges)
        self.i, self.j, self.n_vertices, self.n_edges = i, j, n_vertices, n_edges
        rows = np.concatenate([i, j])
        order = np.argsort(rows, kind="stable")
        # Per row entry: which edge supplies the weight, and which vertex the value.
        self.weight_edge = order % n_edges
        neighbour = np.concatenate([j, i])[order]
        row_start = np.zeros(n_vertices + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=n_vertices), out=row_start[1:])
        nnz = 2 * n_edges
        largest = max(max_frames * n_vertices, max_frames * nnz)
        index_dtype = np.int32 if largest < 2**31 - 1 else np.int64
        frames = np.arange(max_frames)
        self.indices = (frames[:, None] * n_vertices + neighbour).astype(index_dtype).ravel()
        self.indptr = np.append((frames[:, None] * nnz + row_start[:-1]).ravel(),
                                max_frames * nnz).astype(index_dtype)

    def residuals(self, u):
        """``||u_i - u_j||`` per frame and edge, (frames, E), for u of shape (frames, K, 3)."""
        return edge_lengths(u, self.i, self.j)

    def neighbour_sums(self, weights, u):
        """Weighted neighbour sums (frames, K, 3) and weight sums (frames, K)."""
        n_frames = len(u)
        nnz = 2 * self.n_edges
        size = n_frames * self.n_vertices
        data = np.take(weights, self.weight_edge, axis=1).ravel()
        matrix = sparse.csr_matrix(
            (data, self.indices[: n_frames * nnz], self.indptr[: size + 1]),
            shape=(size, size))
        values = np.empty((n_frames, self.n_vertices, 4))
        values[..., :3] = u
        values[..., 3] = 1.0
        sums = (matrix @ values.reshape(size, 4)).reshape(n_frames, self.n_vertices, 4)
        return sums[..., :3], sums[..., 3]


def _median_rows(a, overwrite=False):
    """``np.median(a, axis=1)`` for a 2-D float array (same values, NaN rows give NaN).

    np.median partitions at several indices at once (one of them only to detect
    NaN), which misses NumPy's fast single-index selection; this selects the upper
    middle element alone and takes the lower one, for even sizes, as the maximum of
    the part below it.
    """
    part = a if overwrite else a.copy()
    n = part.shape[1]
    half = n // 2
    part.partition(half, axis=1)
    upper = part[:, half]
    if n % 2:
        median = upper.copy()
    else:
        median = (part[:, :half].max(axis=1) + upper) / 2.0
    median[np.isnan(part).any(axis=1)] = np.nan
    return median


def _filter_chunk(u, plan, update, alpha, kappa, iterations, robust, eps):
    residuals = plan.residuals(u)
    median = _median_rows(residuals)
    deviation = np.abs(residuals - median[:, None])
    scale = _median_rows(deviation, overwrite=True) + eps
    tau = (kappa * scale)[:, None]
    update = update[..., None]
    for iteration in range(iterations):
        if iteration:
            residuals = plan.residuals(u)
        if robust:
            weights = np.where(residuals <= tau, 1.0, tau / (residuals + eps))
        else:
            weights = np.ones_like(residuals)
        numerator, denominator = plan.neighbour_sums(weights, u)
        neighbour_mean = numerator / (denominator + eps)[..., None]
        u = np.where(update, (1 - alpha) * u + alpha * neighbour_mean, u)
    return u
