"""Edge stretch, Neo-Hookean stress proxy and ROI summaries (paper Eqs. 9-13).

All quantities are computed on the locked edge graph. The stress proxy is a
relative, surface-based comparative metric (reported as ``|sigma_e|``), never an
estimate of absolute wall stress.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vessel4d.geometry import edge_lengths
from vessel4d.settings import setting


@dataclass(frozen=True)
class StressSettings:
    """Neo-Hookean stress proxy (Eqs. 12-13; config section ``stress``)."""

    youngs_modulus_mpa: float = setting(1.15, "silicone Young's modulus E (MPa)")
    poisson_ratio: float = setting(0.5, "nu; mu = E / (2 (1 + nu)) = E / 3")

# Frames x edges per block in edge_stretch (keeps temporaries in cache; results do
# not depend on it).
_EDGE_FRAMES_PER_BLOCK = 131_072


def edge_stretch(vertices: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Edge stretch ``lambda_e(t) = l_e(t) / l_e(0)``.

    Parameters
    ----------
    vertices : ndarray, shape (T, K, 3)
        Vertex trajectories in mm.
    edges : ndarray of int, shape (E, 2)

    Returns
    -------
    stretch : ndarray, shape (T, E)
        Dimensionless; 1 at t = 0.

    Raises
    ------
    ValueError
        If an edge has zero length at t = 0.
    """
    x = np.asarray(vertices, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"vertices must be (T, K, 3), got {x.shape}")
    i, j = edges[:, 0], edges[:, 1]
    n_frames = len(x)
    stretch = np.empty((n_frames, len(edges)))
    rest = edge_lengths(x[:1], i, j)[0]
    if np.any(rest <= 0):
        bad = np.flatnonzero(rest <= 0)[:5].tolist()
        raise ValueError(f"edges {bad} have zero length at t = 0")
    # Blocks of frames keep the (frames, E, 3) temporaries in cache.
    block = max(1, _EDGE_FRAMES_PER_BLOCK // max(1, len(edges)))
    for start in range(0, n_frames, block):
        stop = min(start + block, n_frames)
        np.divide(edge_lengths(x[start:stop], i, j), rest, out=stretch[start:stop])
    return stretch


def shear_modulus(youngs_modulus_mpa: float = StressSettings.youngs_modulus_mpa,
                  poisson_ratio: float = StressSettings.poisson_ratio) -> float:
    """Shear modulus ``mu = E / (2 (1 + nu))`` in MPa (paper: 1.15 / 3 = 0.383 MPa)."""
    return youngs_modulus_mpa / (2.0 * (1.0 + poisson_ratio))


def neo_hookean_stress(
    stretch: np.ndarray, *, youngs_modulus_mpa: float = StressSettings.youngs_modulus_mpa,
    poisson_ratio: float = StressSettings.poisson_ratio,
) -> np.ndarray:
    """Signed Neo-Hookean uniaxial stress proxy ``sigma = mu (lambda^2 - 1/lambda)``.

    Parameters
    ----------
    stretch : ndarray, shape (T, E)
        Edge stretch (dimensionless, > 0).
    youngs_modulus_mpa : float
        Young's modulus of the silicone (paper: 1.15 MPa).
    poisson_ratio : float
        Poisson's ratio (paper: 0.5, near-incompressible).

    Returns
    -------
    sigma : ndarray, shape (T, E)
        Signed stress proxy in MPa (reported as ``|sigma|``).
    """
    lam = np.asarray(stretch, dtype=np.float64)
    if np.any(lam <= 0):
        raise ValueError("stretch must be positive")
    return shear_modulus(youngs_modulus_mpa, poisson_ratio) * (lam**2 - 1.0 / lam)


def sphere_roi(points_mm: np.ndarray, center_mm, radius_mm: float) -> np.ndarray:
    """Indices of the points within ``radius_mm`` of ``center_mm`` (inclusive).

    Parameters
    ----------
    points_mm : ndarray, shape (K, 3)
        Vertex positions at t = 0 in mm.
    center_mm : array-like, shape (3,)
    radius_mm : float

    Returns
    -------
    roi : ndarray of int64, shape (M,)
        Ascending vertex indices (possibly empty).
    """
    points = np.asarray(points_mm, dtype=np.float64)
    center = np.asarray(center_mm, dtype=np.float64).reshape(3)
    return np.flatnonzero(np.linalg.norm(points - center, axis=1) <= radius_mm).astype(np.int64)


def vertex_displacement(vertices: np.ndarray) -> np.ndarray:
    """Displacement magnitude ``||x_k(t) - x_k(0)||`` per frame and vertex, shape (T, K), mm."""
    x = np.asarray(vertices, dtype=np.float64)
    return np.linalg.norm(x - x[0], axis=-1)


def roi_displacement(vertices: np.ndarray, roi: np.ndarray, *, name: str = "ROI") -> np.ndarray:
    """Per-frame ROI displacement: median over ROI vertices of ``||x_k(t) - x_k(0)||``.

    Parameters
    ----------
    vertices : ndarray, shape (T, K, 3)
        Vertex trajectories in mm.
    roi : ndarray of int, shape (M,)
        Vertex indices of the ROI.
    name : str
        ROI name used in error messages.

    Returns
    -------
    d_med : ndarray, shape (T,)
        mm.
    """
    roi = np.asarray(roi, dtype=np.int64)
    if roi.size == 0:
        raise ValueError(f"ROI {name!r} contains no vertex")
    x = np.asarray(vertices, dtype=np.float64)[:, roi]
    return np.median(np.linalg.norm(x - x[0], axis=-1), axis=1)


def roi_edge_mask(edges: np.ndarray, roi: np.ndarray) -> np.ndarray:
    """Boolean (E,) mask of the edges with BOTH endpoints in the ROI."""
    return np.isin(np.asarray(edges, dtype=np.int64), np.asarray(roi, dtype=np.int64)).all(axis=1)


def roi_stress(stress: np.ndarray, edges: np.ndarray, roi: np.ndarray, *, name: str = "ROI") -> np.ndarray:
    """Per-frame ROI stress proxy: median of ``|sigma_e|`` over edges inside the ROI.

    An edge belongs to the ROI when both of its endpoints do (the paper's
    definition).

    Parameters
    ----------
    stress : ndarray, shape (T, E)
        Signed stress proxy in MPa.
    edges : ndarray of int, shape (E, 2)
    roi : ndarray of int, shape (M,)
        Vertex indices of the ROI.
    name : str
        ROI name used in error messages.

    Returns
    -------
    s_med : ndarray, shape (T,)
        MPa.
    """
    roi = np.asarray(roi, dtype=np.int64)
    if roi.size == 0:
        raise ValueError(f"ROI {name!r} contains no vertex")
    mask = roi_edge_mask(edges, roi)
    if not mask.any():
        raise ValueError(f"ROI {name!r} has no edge with both endpoints inside it")
    return np.median(np.abs(np.asarray(stress, dtype=np.float64)[:, mask]), axis=1)


def max_median(series: np.ndarray) -> tuple[float, int]:
    """Temporal maximum of a per-frame median and its first frame (paper Eq. 11).

    Parameters
    ----------
    series : ndarray, shape (T,)

    Returns
    -------
    value : float
    frame : int
        First frame index at which the maximum is reached.
    """
    series = np.asarray(series, dtype=np.float64)
    if series.ndim != 1 or series.size == 0:
        raise ValueError(f"series must be a non-empty 1-D array, got shape {series.shape}")
    if not np.isfinite(series).all():
        raise ValueError("series contains NaN or inf")
    frame = int(np.argmax(series))
    return float(series[frame]), frame
