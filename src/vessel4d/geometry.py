"""Array helpers shared by the graph and metrics modules."""

from __future__ import annotations

import numpy as np


def edge_lengths(x: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Lengths ``||x[:, i] - x[:, j]||`` per frame and edge.

    The arithmetic of ``np.linalg.norm(..., axis=-1)`` (``sqrt((d0^2 + d1^2) + d2^2)``),
    with fewer temporaries.

    Parameters
    ----------
    x : ndarray, shape (T, K, 3)
        Positions (or displacements) per frame.
    i, j : ndarray of int, shape (E,)
        Edge endpoints.

    Returns
    -------
    lengths : ndarray, shape (T, E)
    """
    d = np.take(x, i, axis=1)
    d -= np.take(x, j, axis=1)
    d *= d
    r = d[..., 0] + d[..., 1]
    r += d[..., 2]
    return np.sqrt(r, out=r)
