"""Small hand-built graphs shared by the tests."""

from __future__ import annotations

import numpy as np


def ring_grid_edges(n_rings: int, per_ring: int) -> np.ndarray:
    """Ring-grid graph of a tube: neighbours along a ring and to the next ring (i < j).

    Vertex ``r * per_ring + k`` is the k-th vertex of ring r.
    """
    edges = set()
    for r in range(n_rings):
        for k in range(per_ring):
            a = r * per_ring + k
            b = r * per_ring + (k + 1) % per_ring
            edges.add((min(a, b), max(a, b)))
            if r + 1 < n_rings:
                for dk in (0, 1):
                    c = (r + 1) * per_ring + (k + dk) % per_ring
                    edges.add((min(a, c), max(a, c)))
    return np.array(sorted(edges), dtype=np.int64)
