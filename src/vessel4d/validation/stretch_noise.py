"""How much of the stress proxy is edge-stretch noise, and what SCF does to it.

For a reconstructed synthetic trial, every tracked vertex is moved by the phantom's known
deformation from its own rest position (:func:`vessel4d.validation.trial.true_trajectories`,
defined inside the wall too, where the vertices sit), so every graph edge has a true
stretch ``lambda_GT`` beside ours. At the last frame (the
largest deformation of the synthetic ramps) the table gives, for the raw tracks and
after 1, 3, 10 ... Jacobi iterations of the spatial coherence filter (Eqs. 6-8, the
study's ``coherence`` settings, the paper's being one iteration), the median absolute
and the mean signed stretch error, the true strain, and the medians of |sigma| of ours
and of the truth. A zero-mean stretch error as large as the true strain is rectified by
the |sigma| of the stress proxy into a positive stress bias; SCF can only remove the
part of it that differs between neighbours.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from vessel4d.graph.coherence import CoherenceSettings, spatial_coherence_filter
from vessel4d.metrics import StressSettings, edge_stretch, neo_hookean_stress

__all__ = ["STRETCH_NOISE_COLUMNS", "stretch_noise"]

#: Column definitions of :func:`stretch_noise` (all at the last frame).
STRETCH_NOISE_COLUMNS = {
    "scf_iterations": "Jacobi iterations of the spatial coherence filter (0: raw tracks)",
    "n_edges": "graph edges compared (all of them)",
    "gt_strain_median": "median over the edges of |lambda_GT - 1|",
    "stretch_error_median": "median over the edges of |lambda - lambda_GT|",
    "stretch_error_mean": "mean over the edges of lambda - lambda_GT (signed)",
    "stress_median_mpa": "median over the edges of |sigma(lambda)| (MPa)",
    "gt_stress_median_mpa": "median over the edges of |sigma(lambda_GT)| (MPa)",
    "scf_shift_median_mm": "median over the vertices of |x_SCF - x_raw| (mm)",
}


def stretch_noise(vertices: np.ndarray, edges: np.ndarray, true_vertices: np.ndarray, *,
                  present: np.ndarray | None = None,
                  iterations: Sequence[int] = (0, 1, 3, 10),
                  coherence: CoherenceSettings = CoherenceSettings(),
                  stress: StressSettings = StressSettings()) -> pd.DataFrame:
    """Edge-stretch error of raw and SCF-filtered tracks against the true motion.

    Parameters
    ----------
    vertices : ndarray, shape (T, K, 3)
        Raw tracked vertex positions (mm), frame 0 the rest state.
    edges : ndarray of int, shape (E, 2)
        The locked graph's edges.
    true_vertices : ndarray, shape (T, K, 3)
        The same vertices moved by the true motion from ``vertices[0]`` (mm).
    present : ndarray of bool, shape (T, K), optional
        Observed vertices (passed to the filter).
    iterations : sequence of int, keyword-only
        SCF iteration counts to evaluate; 0 is the raw tracks.
    coherence : CoherenceSettings, keyword-only
        The filter's other settings (``iterations`` is replaced by each entry above).
    stress : StressSettings, keyword-only
        Material of the stress proxy.

    Returns
    -------
    pandas.DataFrame
        One row per entry of ``iterations``, the columns of :data:`STRETCH_NOISE_COLUMNS`.

    Raises
    ------
    ValueError
        Shapes that differ, a truth that does not start at the tracks' rest state, or no
        edge.
    """
    x = np.asarray(vertices, dtype=np.float64)
    truth = np.asarray(true_vertices, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    if x.ndim != 3 or x.shape != truth.shape:
        raise ValueError(f"tracks {x.shape} and true motion {truth.shape} must be (T, K, 3) "
                         "with the same frames and vertices")
    if not np.allclose(truth[0], x[0], rtol=0.0, atol=1e-9):
        raise ValueError("the true motion must start at the tracks' rest positions")
    if len(edges) == 0:
        raise ValueError("the graph has no edge to compare")
    true_stretch = edge_stretch(truth[[0, -1]], edges)[-1]
    material = dict(youngs_modulus_mpa=stress.youngs_modulus_mpa,
                    poisson_ratio=stress.poisson_ratio)
    gt_stress = np.median(np.abs(neo_hookean_stress(true_stretch, **material)))
    rows = []
    for count in iterations:
        filtered = x if count == 0 else spatial_coherence_filter(
            x, edges, present=present, alpha=coherence.alpha, kappa=coherence.kappa,
            iterations=int(count), robust=coherence.robust, eps=coherence.eps)
        ours = edge_stretch(filtered[[0, -1]], edges)[-1]
        error = ours - true_stretch
        rows.append({
            "scf_iterations": int(count),
            "n_edges": len(edges),
            "gt_strain_median": float(np.median(np.abs(true_stretch - 1.0))),
            "stretch_error_median": float(np.median(np.abs(error))),
            "stretch_error_mean": float(np.mean(error)),
            "stress_median_mpa": float(np.median(np.abs(neo_hookean_stress(ours, **material)))),
            "gt_stress_median_mpa": float(gt_stress),
            "scf_shift_median_mm": float(np.median(np.linalg.norm(filtered[-1] - x[-1],
                                                                  axis=1))),
        })
    return pd.DataFrame(rows, columns=list(STRETCH_NOISE_COLUMNS))
