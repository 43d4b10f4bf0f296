"""The ``oracle`` reconstruction source: primitives sampled on the ground truth.

A DIAGNOSTIC, never a stand-in for reconstruction results: Gaussian primitives are
sampled area-uniformly on the synthetic phantom's surface at t = 0, coloured by the
bead texture (bead colour within a bead's radius, dark silicone elsewhere), and
follow the ground-truth motion exactly (through their face and barycentric
coordinates), plus optional independent positional noise. Running the analysis on
it measures the error the analysis itself adds, and so splits the error budget
between reconstruction and analysis.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from vessel4d.synthetic.phantom import SILICONE_RGB, sample_surface, surface_points


def oracle_trajectories(
    mesh_vertices: np.ndarray,
    faces: np.ndarray,
    beads_rest: np.ndarray,
    bead_colors: np.ndarray,
    time_s: np.ndarray,
    *,
    bead_radius_mm: float,
    n_primitives: int = 60_000,
    noise_mm: float = 0.0,
    scale_mm: float = 0.1,
    opacity: float = 0.9,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Sample oracle primitives on the ground-truth surface and follow its motion.

    Parameters
    ----------
    mesh_vertices : ndarray, shape (T, V, 3)
        Ground-truth mesh per frame (mm).
    faces : ndarray of int, shape (F, 3)
    beads_rest : ndarray, shape (B, 3)
        Bead centres at t = 0 (mm).
    bead_colors : ndarray, shape (B, 3)
        Bead albedo, RGB in [0, 1].
    time_s : ndarray, shape (T,)
    bead_radius_mm : float
        Radius of the beads' coloured discs (as rendered).
    n_primitives : int
        Number of primitives sampled on the surface.
    noise_mm : float
        Standard deviation of independent per-frame, per-axis positional noise (mm),
        drawn for every frame (frame 0 included), as a reconstruction's would be.
    scale_mm : float
        1-sigma scale given to every primitive (mm), above the radius filter.
    opacity : float
        Opacity given to every primitive.
    seed : int

    Returns
    -------
    dict
        ``trajectories`` data: positions (T, N, 3) float32 mm, colors (N, 3),
        opacity (N,), scales (N, 3), time_s (T,).
    """
    rng = np.random.default_rng(seed)
    rest = mesh_vertices[0]
    _, face_index, barycentric = sample_surface(rest, faces, n_primitives, seed=seed)
    rest_points = surface_points(rest, faces, face_index, barycentric)
    distance, nearest = cKDTree(beads_rest).query(rest_points)
    colors = np.where((distance <= bead_radius_mm)[:, None], bead_colors[nearest], SILICONE_RGB)
    positions = np.stack([surface_points(v, faces, face_index, barycentric)
                          for v in mesh_vertices])
    if noise_mm > 0:
        positions = positions + rng.normal(0.0, noise_mm, positions.shape)
    return {
        "positions": positions.astype(np.float32),
        "colors": colors.astype(np.float32),
        "opacity": np.full(n_primitives, opacity, dtype=np.float32),
        "scales": np.full((n_primitives, 3), scale_mm, dtype=np.float32),
        "time_s": np.asarray(time_s, dtype=np.float64),
    }
