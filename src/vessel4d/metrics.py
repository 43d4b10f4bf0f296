"""Edge stretch, Neo-Hookean stress proxy, surface strain and ROI summaries (paper
Eqs. 9-13; the surface strain is ours).

All quantities are computed on the locked edge graph and its locked triangles. The
stress proxy is a relative, surface-based comparative metric (reported as
``|sigma_e|``), never an estimate of absolute wall stress. The surface strain is the
in-plane Green-Lagrange strain of each triangle (what a 3D-DIC toolbox reports), a
kinematic quantity that needs no material model.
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



@dataclass(frozen=True)
class OnsetSettings:
    """Automatic pullback onset (ours; config section ``onset``): off by default, where
    frame 0 is the onset (the trial sheet's ``start_s``)."""

    auto_onset: bool = setting(False, "detect the pullback onset from the whole-vessel "
                                      "median displacement and report it")
    baseline_frames: int = setting(5, "frames 1..n (the recording's static start) that "
                                      "give the noise band")
    noise_k: float = setting(5.0, "the band's half-width in robust SDs of the baseline")
    min_frames: int = setting(3, "consecutive frames above the band that make the onset")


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


def vertex_set_roi(points_mm: np.ndarray, positions_mm: np.ndarray, *,
                   tolerance_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Graph vertices named by their rest positions (a hand-picked ROI).

    Each position is matched to its nearest vertex; it must lie within ``tolerance_mm``.

    Parameters
    ----------
    points_mm : ndarray, shape (K, 3)
        Vertex positions at t = 0 (mm).
    positions_mm : ndarray, shape (M, 3)
        The listed rest positions (mm).
    tolerance_mm : float

    Returns
    -------
    roi : ndarray of int64, shape (M',)
        Ascending unique vertex indices of the matched positions.
    distances : ndarray, shape (M,)
        Distance of each position to its nearest vertex (mm); the caller names the
        ones beyond the tolerance (those are not in ``roi``).
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points_mm, dtype=np.float64)
    positions = np.asarray(positions_mm, dtype=np.float64).reshape(-1, 3)
    distances, nearest = cKDTree(points).query(positions)
    return np.unique(nearest[distances <= tolerance_mm]).astype(np.int64), distances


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


# Frames x faces per block in surface_strain (bounds the (frames, F, 3, 2) temporaries).
_FACE_FRAMES_PER_BLOCK = 65_536


def _face_edge_vectors(x: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge vectors ``x1 - x0`` and ``x2 - x0`` of every face, each (..., F, 3)."""
    origin = x[..., faces[:, 0], :]
    return x[..., faces[:, 1], :] - origin, x[..., faces[:, 2], :] - origin


def triangle_rest_frames(rest_mm: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Inverse of each triangle's rest shape matrix in its local orthonormal frame.

    The local frame of face (a, b, c) has its first axis along ``b - a`` and its second
    in the triangle's plane, so the rest edge vectors are the columns of the upper
    triangular ``D0 = [[|b - a|, (c - a) . e1], [0, (c - a) . e2]]``.

    Parameters
    ----------
    rest_mm : ndarray, shape (K, 3)
        Vertex positions at t = 0 (mm).
    faces : ndarray of int, shape (F, 3)

    Returns
    -------
    d0_inv : ndarray, shape (F, 2, 2)
        ``D0^-1`` (1/mm).

    Raises
    ------
    ValueError
        If a face is degenerate (zero area) at t = 0.
    """
    rest = np.asarray(rest_mm, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3), got {faces.shape}")
    d1, d2 = _face_edge_vectors(rest, faces)
    a = np.linalg.norm(d1, axis=1)
    normal = np.cross(d1, d2)
    area2 = np.linalg.norm(normal, axis=1)
    bad = (a <= 0) | (area2 <= 1e-12 * np.maximum(a, 1.0) ** 2)
    if bad.any():
        raise ValueError(f"faces {np.flatnonzero(bad)[:5].tolist()} are degenerate (zero "
                         "area) at t = 0")
    e1 = d1 / a[:, None]
    b = np.einsum("fi,fi->f", d2, e1)
    c = area2 / a  # (c - a) . e2, with e2 = n x e1 / |n|
    d0_inv = np.zeros((len(faces), 2, 2))
    d0_inv[:, 0, 0] = 1.0 / a
    d0_inv[:, 0, 1] = -b / (a * c)
    d0_inv[:, 1, 1] = 1.0 / c
    return d0_inv


def deformation_gradients(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """In-plane deformation gradient of every triangle and frame.

    ``F = [x1(t) - x0(t), x2(t) - x0(t)] D0^-1`` maps the triangle's local rest frame
    (:func:`triangle_rest_frames`) to world coordinates; constant over the triangle
    (linear interpolation of the vertex motion).

    Parameters
    ----------
    vertices : ndarray, shape (T, K, 3)
        Vertex trajectories (mm); frame 0 is the rest shape.
    faces : ndarray of int, shape (F, 3)

    Returns
    -------
    F : ndarray, shape (T, F, 3, 2)
        Dimensionless.
    """
    x = np.asarray(vertices, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"vertices must be (T, K, 3), got {x.shape}")
    faces = np.asarray(faces, dtype=np.int64)
    d0_inv = triangle_rest_frames(x[0], faces)
    d1, d2 = _face_edge_vectors(x, faces)
    return np.einsum("tfik,fkj->tfij", np.stack([d1, d2], axis=-1), d0_inv)


def green_lagrange_strain(gradients: np.ndarray) -> np.ndarray:
    """Green-Lagrange strain ``E = (F^T F - I) / 2`` of in-plane deformation gradients.

    Parameters
    ----------
    gradients : ndarray, shape (..., 3, 2)

    Returns
    -------
    E : ndarray, shape (..., 2, 2)
        Symmetric, dimensionless; zero for any rigid motion.
    """
    f = np.asarray(gradients, dtype=np.float64)
    return 0.5 * (np.einsum("...ki,...kj->...ij", f, f) - np.eye(2))


def principal_strains(strain: np.ndarray) -> np.ndarray:
    """Eigenvalues ``E1 >= E2`` of symmetric 2 x 2 strain tensors (closed form).

    Parameters
    ----------
    strain : ndarray, shape (..., 2, 2)

    Returns
    -------
    principal : ndarray, shape (..., 2)
        ``[..., 0] = E1`` (maximum principal strain), ``[..., 1] = E2``.
    """
    e = np.asarray(strain, dtype=np.float64)
    mean = 0.5 * (e[..., 0, 0] + e[..., 1, 1])
    radius = np.hypot(0.5 * (e[..., 0, 0] - e[..., 1, 1]), 0.5 * (e[..., 0, 1] + e[..., 1, 0]))
    return np.stack([mean + radius, mean - radius], axis=-1)


def surface_strain(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal Green-Lagrange strains and area ratio of every triangle and frame.

    Parameters
    ----------
    vertices : ndarray, shape (T, K, 3)
        Vertex trajectories (mm); frame 0 is the rest shape.
    faces : ndarray of int, shape (F, 3)
        Triangles of the locked surface (vertex indices).

    Returns
    -------
    principal : ndarray, shape (T, F, 2)
        ``E1 >= E2`` (dimensionless; 0 at t = 0).
    area_ratio : ndarray, shape (T, F)
        Area at t over area at t = 0, ``sqrt(det(F^T F))`` (1 at t = 0).
    """
    x = np.asarray(vertices, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"vertices must be (T, K, 3), got {x.shape}")
    faces = np.asarray(faces, dtype=np.int64)
    d0_inv = triangle_rest_frames(x[0], faces)
    n_frames = len(x)
    principal = np.empty((n_frames, len(faces), 2))
    area = np.empty((n_frames, len(faces)))
    block = max(1, _FACE_FRAMES_PER_BLOCK // max(1, len(faces)))
    for start in range(0, n_frames, block):
        stop = min(start + block, n_frames)
        d1, d2 = _face_edge_vectors(x[start:stop], faces)
        f = np.einsum("tfik,fkj->tfij", np.stack([d1, d2], axis=-1), d0_inv)
        principal[start:stop] = principal_strains(green_lagrange_strain(f))
        area[start:stop] = (np.linalg.norm(np.cross(d1, d2), axis=-1)
                            * np.abs(d0_inv[:, 0, 0] * d0_inv[:, 1, 1]))
    return principal, area


def roi_face_mask(faces: np.ndarray, roi: np.ndarray) -> np.ndarray:
    """Boolean (F,) mask of the triangles with ALL three vertices in the ROI."""
    return np.isin(np.asarray(faces, dtype=np.int64), np.asarray(roi, dtype=np.int64)).all(axis=1)


def roi_strain(max_principal: np.ndarray, faces: np.ndarray, roi: np.ndarray) -> np.ndarray:
    """Per-frame ROI strain: median of E1 over the triangles inside the ROI.

    Parameters
    ----------
    max_principal : ndarray, shape (T, F)
        Maximum principal strain E1 per frame and triangle (signed).
    faces : ndarray of int, shape (F, 3)
    roi : ndarray of int, shape (M,)
        Vertex indices of the ROI.

    Returns
    -------
    e_med : ndarray, shape (T,)
        Dimensionless; NaN in every frame when no triangle lies inside the ROI.
    """
    mask = roi_face_mask(faces, roi)
    e1 = np.asarray(max_principal, dtype=np.float64)
    if not mask.any():
        return np.full(len(e1), np.nan)
    return np.median(e1[:, mask], axis=1)


def max_median_or_nan(series: np.ndarray) -> tuple[float, int]:
    """:func:`max_median`, or ``(nan, -1)`` for a series that is NaN in every frame
    (an ROI without triangles)."""
    series = np.asarray(series, dtype=np.float64)
    if series.size and np.isnan(series).all():
        return float("nan"), -1
    return max_median(series)


def pullback_onset(series: np.ndarray, *, baseline_frames: int = OnsetSettings.baseline_frames,
                   noise_k: float = OnsetSettings.noise_k,
                   min_frames: int = OnsetSettings.min_frames) -> int | None:
    """First frame at which a displacement series leaves its noise band for good.

    The band is ``median + noise_k * 1.4826 MAD`` of frames ``1 .. baseline_frames``
    (frame 0 is the reference, displacement 0 by construction); its scale is floored at
    1e-6 of the unit so that a noise-free baseline still gives a band. The onset is the
    first frame after the baseline that starts a run of ``min_frames`` consecutive frames
    above the band. The recording must start static for at least ``baseline_frames + 1``
    frames: motion inside the baseline widens the band and delays (or hides) the onset.

    Parameters
    ----------
    series : ndarray, shape (T,)
        E.g. the whole-vessel median displacement per frame (mm).

    Returns
    -------
    int or None
        The onset frame, or None when the series never leaves the band.
    """
    d = np.asarray(series, dtype=np.float64)
    if d.ndim != 1 or not np.isfinite(d).all():
        raise ValueError("series must be a finite 1-D array")
    if baseline_frames < 2 or min_frames < 1 or not noise_k > 0:
        raise ValueError("baseline_frames >= 2, min_frames >= 1 and noise_k > 0 are needed")
    if len(d) < baseline_frames + 1 + min_frames:
        raise ValueError(f"{len(d)} frames: the onset needs at least baseline_frames + 1 + "
                         f"min_frames = {baseline_frames + 1 + min_frames}")
    base = d[1:baseline_frames + 1]
    centre = np.median(base)
    scale = max(1.4826 * np.median(np.abs(base - centre)), 1e-6)
    above = d > centre + noise_k * scale
    above[:baseline_frames + 1] = False
    runs = np.convolve(above.astype(int), np.ones(min_frames, dtype=int), mode="valid")
    hits = np.flatnonzero(runs == min_frames)
    return int(hits[0]) if hits.size else None
