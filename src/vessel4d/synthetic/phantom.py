"""Synthetic silicone ICA/MCA phantom: centrelines, one watertight surface, beads, ROIs.

The anatomy follows the validation phantom of Nguyen et al. (2026): an internal
carotid (ICA) segment running up to the ICA terminus, the M1 segment of the middle
cerebral artery with mild tortuosity, the M1/M2 bifurcation into a superior and an
inferior M2 branch, and an extra loop vessel joining the two M2 branches distally.
Everything is in the world (calibration-board) frame in millimetres, placed so that
the M1 mid point (ROI R1) is exactly at the world origin, where the nine cameras
look, and kept nearly flat in z (the board normal): the vessel lies inside
|x| <= 35, |y| <= 45, |z| <= 25 mm.

Geometry (intended lumen diameters; the phantom has one surface, lumen ~ outer wall):

========================  ==========  ===========  ===================================
segment                   diameter    length       notes
========================  ==========  ===========  ===================================
``ica``                   4.0 mm      ~25 mm       tapers to 3.5 mm at the terminus
``m1``                    3.0 mm      ~19 mm       starts at 3.5 mm, ends at 2.7 mm
``m2_superior``           2.4 mm      ~21 mm       starts at 2.7 mm (bifurcation)
``m2_inferior``           2.2 mm      ~20 mm       starts at 2.7 mm (bifurcation)
``loop``                  2.0 mm      ~27 mm       joins both M2 branches distally
========================  ==========  ===========  ===================================

ICA and M1 are one smooth (C2) spline split at the terminus, so the terminus is a
smooth bend; the bifurcation and the two loop junctions are smooth-union blends.
The surface is the zero level set of a smooth-union signed distance field of the
tubes, extracted by marching cubes. The free vessel ends (proximal ICA, distal M2
outlets) are **capped** with hemispheres (the distance-to-segment field closes them),
so the mesh is a closed, watertight 2-manifold (genus 1 because of the loop).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

SEGMENT_NAMES = ("ica", "m1", "m2_superior", "m2_inferior", "loop")
#: Albedo of the dark silicone wall (RGB in [0, 1]); beads are coloured on top of it.
SILICONE_RGB = np.array([0.09, 0.07, 0.08])

ROI_NAMES = ("R1", "R2", "R3", "R4", "R5")
ROI_LABELS = {
    "R1": "M1 mid segment",
    "R2": "M1/M2 bifurcation",
    "R3": "proximal inferior M2",
    "R4": "proximal superior M2",
    "R5": "ICA terminus / M1 origin",
}

# Control points (mm) before the final translation that puts the M1 mid point on
# the origin. ICA runs up from -y and bends into M1 (+x); the M2 branches leave the
# bifurcation ~85 deg apart; z varies by only a few mm (mild out-of-plane tortuosity).
_ICA_M1_CONTROL = np.array([
    [-15.0, -27.0, -2.5],
    [-14.2, -18.0, -1.6],
    [-12.0, -9.5, -0.6],
    [-9.0, -3.5, 0.3],   # ICA terminus (index _TERMINUS_INDEX)
    [-4.8, -1.0, 0.9],
    [0.0, 0.0, 0.0],
    [4.5, 0.4, -0.8],
    [8.5, 1.5, -0.3],    # M1/M2 bifurcation
])
_TERMINUS_INDEX = 3
_M2_SUPERIOR_CONTROL = np.array([
    [8.5, 1.5, -0.3],
    [11.0, 5.5, 0.3],
    [13.0, 10.5, 1.0],
    [14.0, 16.0, 1.2],
    [14.5, 21.5, 0.8],
])
_M2_INFERIOR_CONTROL = np.array([
    [8.5, 1.5, -0.3],
    [12.5, -0.5, -0.8],
    [17.0, -2.5, -1.5],
    [22.0, -3.5, -1.2],
    [27.0, -3.8, -0.6],
])
# Arc lengths (mm) along each M2 branch where the loop vessel attaches.
_LOOP_ATTACH_SUPERIOR_MM = 15.5
_LOOP_ATTACH_INFERIOR_MM = 14.5
# Interior loop control points; the loop bows laterally (+x) between the branches.
_LOOP_INTERIOR_CONTROL = np.array([
    [19.0, 15.0, 1.0],
    [23.5, 9.5, 0.4],
    [25.0, 3.0, -0.4],
])

_RADIUS_ICA_MM = 2.0
_RADIUS_TERMINUS_MM = 1.75
_RADIUS_M1_MM = 1.5
_RADIUS_BIFURCATION_MM = 1.35
_RADIUS_M2_SUPERIOR_MM = 1.2
_RADIUS_M2_INFERIOR_MM = 1.1
_RADIUS_LOOP_MM = 1.0
_TAPER_MM = 4.0          # length of each smooth radius transition
_SAMPLE_MM = 0.1         # centreline sample spacing (distance field is exact per segment)
# Proximal M2 ROI centres: arc length (mm) from the bifurcation. R3 sits 7 mm down the
# inferior M2 so that its 3 mm sphere does not overlap R2's (at 5.5 mm the centres were
# 5.5 mm apart, closer than the 6 mm diameter) and so that the paper's drop from R2's
# 0.96 to R3's 0.30 mm/mm of pull (Table S2) fits in a smooth field of small strain
# (docs/synthetic.md).
_R3_OFFSET_MM = 7.0
_R4_OFFSET_MM = 5.5
_PULL_OFFSET_MM = 1.0    # pull centre: just distal of the bifurcation on the M1 axis


@dataclass(frozen=True, eq=False)
class Phantom:
    """The rest-pose phantom (world frame, mm).

    Attributes
    ----------
    vertices : ndarray of float64, shape (V, 3)
        Surface vertices (mm), rest pose. Read-only (shared by the build cache).
    faces : ndarray of int64, shape (F, 3)
        Triangles, counter-clockwise seen from outside (outward normals).
    edges : ndarray of int64, shape (E, 2)
        Unique mesh edges with ``i < j``, rows sorted lexicographically.
    centerlines : dict of str to ndarray, shape (M, 3)
        Centreline samples (mm) per segment (``SEGMENT_NAMES``), ~0.1 mm apart, in
        flow order (ICA proximal -> terminus, M1 terminus -> bifurcation, M2
        bifurcation -> outlet, loop superior -> inferior M2).
    radii : dict of str to ndarray, shape (M,)
        Tube radius (mm) at each centreline sample.
    landmarks : dict of str to ndarray, shape (3,)
        ``R1`` .. ``R5`` (centreline points at the ROI sites, see ``ROI_LABELS``),
        ``ica_terminus``, ``bifurcation``, ``pull_center`` (mm) and
        ``pull_direction`` (unit vector, dimensionless).
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    centerlines: dict
    radii: dict
    landmarks: dict


# ----------------------------------------------------------------------------- centrelines


def _resample_spline(control: np.ndarray, *, spacing_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic spline through ``control`` (chord-length parameter), resampled by arc length.

    Returns the samples (M, 3), their arc lengths (M,) and the arc length of every
    control point (K,), so callers can split the curve at a control point.
    """
    knots = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(control, axis=0), axis=1))])
    spline = CubicSpline(knots, control, axis=0, bc_type="natural")
    # A fine evaluation gives the arc-length map; 50 evaluations per mm make its
    # error negligible against the 0.1 mm sampling.
    fine_t = np.linspace(0.0, knots[-1], int(np.ceil(knots[-1] * 50)) + 1)
    fine = spline(fine_t)
    fine_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
    n = int(np.ceil(fine_s[-1] / spacing_mm)) + 1
    s = np.linspace(0.0, fine_s[-1], n)
    t = np.interp(s, fine_s, fine_t)
    return spline(t), s, np.interp(knots, fine_t, fine_s)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    # C2 quintic ramp 0 -> 1 on [0, 1], so radius transitions have no curvature kinks.
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _ramp(s: np.ndarray, start: float, length: float, r0: float, r1: float) -> np.ndarray:
    return r0 + (r1 - r0) * _smoothstep((s - start) / length)


def _point_at(samples: np.ndarray, s: np.ndarray, at_mm: float) -> np.ndarray:
    return np.array([np.interp(at_mm, s, samples[:, k]) for k in range(3)])


def _tangent_at(samples: np.ndarray, s: np.ndarray, at_mm: float) -> np.ndarray:
    step = 0.5
    d = _point_at(samples, s, min(at_mm + step, s[-1])) - _point_at(samples, s, max(at_mm - step, 0.0))
    return d / np.linalg.norm(d)


def _centerlines(*, spacing_mm: float = _SAMPLE_MM) -> tuple[dict, dict, dict]:
    """Centreline samples, radii and landmarks before the origin translation."""
    chain, s_chain, s_ctrl = _resample_spline(_ICA_M1_CONTROL, spacing_mm=spacing_mm)
    s_term = s_ctrl[_TERMINUS_INDEX]
    # Radius along the ICA+M1 chain: 2.0 -> 1.75 (last TAPER of the ICA), 1.75 -> 1.5
    # (first TAPER of M1), 1.5 -> 1.35 (last TAPER of M1, into the bifurcation).
    r_chain = np.where(
        s_chain < s_term,
        _ramp(s_chain, s_term - _TAPER_MM, _TAPER_MM, _RADIUS_ICA_MM, _RADIUS_TERMINUS_MM),
        _ramp(s_chain, s_term, _TAPER_MM, _RADIUS_TERMINUS_MM, _RADIUS_M1_MM),
    )
    r_chain = np.where(s_chain > s_chain[-1] - _TAPER_MM,
                       _ramp(s_chain, s_chain[-1] - _TAPER_MM, _TAPER_MM, _RADIUS_M1_MM,
                             _RADIUS_BIFURCATION_MM),
                       r_chain)
    # Split at the terminus, inserting the exact terminus point in both halves.
    terminus = _point_at(chain, s_chain, s_term)
    r_term = _RADIUS_TERMINUS_MM
    before = s_chain < s_term - 1e-9
    after = s_chain > s_term + 1e-9
    ica = np.vstack([chain[before], terminus])
    m1 = np.vstack([terminus, chain[after]])
    r_ica = np.concatenate([r_chain[before], [r_term]])
    r_m1 = np.concatenate([[r_term], r_chain[after]])

    sup, s_sup, _ = _resample_spline(_M2_SUPERIOR_CONTROL, spacing_mm=spacing_mm)
    inf, s_inf, _ = _resample_spline(_M2_INFERIOR_CONTROL, spacing_mm=spacing_mm)
    r_sup = _ramp(s_sup, 0.0, _TAPER_MM, _RADIUS_BIFURCATION_MM, _RADIUS_M2_SUPERIOR_MM)
    r_inf = _ramp(s_inf, 0.0, _TAPER_MM, _RADIUS_BIFURCATION_MM, _RADIUS_M2_INFERIOR_MM)

    loop_control = np.vstack([
        _point_at(sup, s_sup, _LOOP_ATTACH_SUPERIOR_MM),
        _LOOP_INTERIOR_CONTROL,
        _point_at(inf, s_inf, _LOOP_ATTACH_INFERIOR_MM),
    ])
    loop, s_loop, _ = _resample_spline(loop_control, spacing_mm=spacing_mm)
    r_loop = np.full(len(loop), _RADIUS_LOOP_MM)

    s_m1 = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(m1, axis=0), axis=1))])
    bifurcation = m1[-1].copy()
    m1_end_tangent = _tangent_at(m1, s_m1, s_m1[-1])
    pull_direction = terminus - bifurcation
    landmarks = {
        "R1": _point_at(m1, s_m1, 0.5 * s_m1[-1]),
        "R2": bifurcation.copy(),
        "R3": _point_at(inf, s_inf, _R3_OFFSET_MM),
        "R4": _point_at(sup, s_sup, _R4_OFFSET_MM),
        "R5": terminus.copy(),
        "ica_terminus": terminus.copy(),
        "bifurcation": bifurcation.copy(),
        # Just distal of the bifurcation on the M1 axis: inside the lumen at the
        # carina, where a stent retriever engaged across the bifurcation pulls.
        "pull_center": bifurcation + _PULL_OFFSET_MM * m1_end_tangent,
        # Back along M1 towards the ICA (the chord bifurcation -> terminus).
        "pull_direction": pull_direction / np.linalg.norm(pull_direction),
    }
    centerlines = {"ica": ica, "m1": m1, "m2_superior": sup, "m2_inferior": inf, "loop": loop}
    radii = {"ica": r_ica, "m1": r_m1, "m2_superior": r_sup, "m2_inferior": r_inf, "loop": r_loop}
    return centerlines, radii, landmarks


# ----------------------------------------------------------------------------- distance field


def _tube_sdf(points: np.ndarray, samples: np.ndarray, radii: np.ndarray, *,
              band_mm: float) -> np.ndarray:
    """Signed distance (mm, negative inside) of ``points`` (N, 3) to one variable-radius tube.

    The tube is the union of the capsule-like pieces around each centreline segment
    (distance to the segment minus the linearly interpolated radius). The nearest
    sample comes from a k-d tree; the exact value then uses the two segments adjacent
    to it, which is exact while the sample spacing is far below the radius of
    curvature. Points farther than ``band_mm`` from every sample get the lower bound
    ``band_mm - max(radii)`` (they are never near the zero level set).
    """
    out = np.full(len(points), band_mm - float(radii.max()))
    _, idx = cKDTree(samples).query(points, distance_upper_bound=band_mm, workers=-1)
    near = idx < len(samples)
    p = points[near]
    i = idx[near]
    best = np.full(len(p), np.inf)
    n = len(samples)
    for a_idx, b_idx in ((np.maximum(i - 1, 0), i), (i, np.minimum(i + 1, n - 1))):
        a = samples[a_idx]
        ab = samples[b_idx] - a
        denom = np.einsum("ij,ij->i", ab, ab)
        t = np.einsum("ij,ij->i", p - a, ab) / np.where(denom > 0, denom, 1.0)
        t = np.clip(t, 0.0, 1.0)
        foot = a + t[:, None] * ab
        d = np.linalg.norm(p - foot, axis=1) - ((1 - t) * radii[a_idx] + t * radii[b_idx])
        np.minimum(best, d, out=best)
    out[near] = best
    return out


def _smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum with blend width ``k`` (mm).

    Exactly ``min(a, b)`` where ``|a - b| >= k``; inside, a C1 fillet that adds at most
    ``k / 4`` of material where the tubes meet.
    """
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(k - np.abs(a - b), 0.0, None) / k
    return np.minimum(a, b) - h * h * k * 0.25


# ----------------------------------------------------------------------------- mesh


def _mesh_from_sdf(centerlines: dict, radii: dict, *, voxel_mm: float,
                   blend_mm: float) -> tuple[np.ndarray, np.ndarray]:
    all_samples = np.vstack(list(centerlines.values()))
    r_max = max(float(r.max()) for r in radii.values())
    margin = r_max + blend_mm + 4 * voxel_mm
    lo = all_samples.min(axis=0) - margin
    hi = all_samples.max(axis=0) + margin
    axes = [lo[k] + voxel_mm * np.arange(int(np.ceil((hi[k] - lo[k]) / voxel_mm)) + 1)
            for k in range(3)]
    shape = tuple(len(a) for a in axes)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # ICA and M1 are one smooth chain (a bend, not a junction), so they share one
    # exact distance field; the bifurcation and loop junctions are smooth unions.
    tubes = [
        (np.vstack([centerlines["ica"], centerlines["m1"][1:]]),
         np.concatenate([radii["ica"], radii["m1"][1:]])),
        (centerlines["m2_superior"], radii["m2_superior"]),
        (centerlines["m2_inferior"], radii["m2_inferior"]),
        (centerlines["loop"], radii["loop"]),
    ]
    sdf = None
    for samples, r in tubes:
        # The band reaches past the blend width, so the clamped far value of one tube
        # never takes part in a blend near the surface of another.
        band = float(r.max()) + blend_mm + 4 * voxel_mm
        field = _tube_sdf(grid, samples, r, band_mm=band)
        sdf = field if sdf is None else _smooth_min(sdf, field, blend_mm)
    volume = sdf.reshape(shape)
    # A grid value of exactly zero makes marching cubes emit zero-area triangles.
    volume[volume == 0.0] = 1e-12
    verts, faces, _, _ = marching_cubes(volume, level=0.0, spacing=(voxel_mm,) * 3,
                                        allow_degenerate=False)
    verts = verts.astype(np.float64) + lo
    return verts, faces.astype(np.int64)


def _clean(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(vertices, faces, process=True)  # merges duplicate vertices
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        mesh = max(parts, key=lambda m: len(m.faces))
    mesh.fix_normals()
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : ndarray of int, shape (F, 3)

    Returns
    -------
    edges : ndarray of int64, shape (E, 2)
        ``i < j`` per row, rows sorted lexicographically.
    """
    faces = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=8)
def _build_arrays(voxel_mm: float, blend_mm: float):
    """Cached build; arrays are read-only so the shared copy cannot be corrupted."""
    centerlines, radii, landmarks = _centerlines()
    # Put the M1 mid point (R1) on the world origin, where the cameras look.
    shift = -landmarks["R1"]
    centerlines = {k: v + shift for k, v in centerlines.items()}
    landmarks = {k: (v if k == "pull_direction" else v + shift) for k, v in landmarks.items()}
    landmarks["R1"] = np.zeros(3)
    verts, faces = _mesh_from_sdf(centerlines, radii, voxel_mm=voxel_mm, blend_mm=blend_mm)
    mesh = _clean(verts, faces)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    return (
        _readonly(vertices),
        _readonly(faces),
        _readonly(unique_edges(faces)),
        tuple((k, _readonly(v)) for k, v in centerlines.items()),
        tuple((k, _readonly(v)) for k, v in radii.items()),
        tuple((k, _readonly(v)) for k, v in landmarks.items()),
    )


def build_phantom(*, voxel_mm: float = 0.25, blend_mm: float = 0.5) -> Phantom:
    """Build the rest-pose ICA/MCA phantom surface.

    Parameters
    ----------
    voxel_mm : float
        Marching-cubes grid spacing (mm). 0.25 mm gives ~22,000 vertices
        (~44,000 faces) in ~2.5 s on 2 cores.
    blend_mm : float
        Smooth-union blend width (mm) at the bifurcation and the loop junctions
        (0 gives a sharp union). The fillet adds at most ``blend_mm / 4`` of material.

    Returns
    -------
    phantom : Phantom
        A closed, watertight, single-component mesh with outward normals (positive
        volume), capped vessel ends, centrelines, radii and landmarks. Results are
        cached per ``(voxel_mm, blend_mm)``; the arrays are read-only and shared, the
        dicts are fresh per call.
    """
    if not voxel_mm > 0:
        raise ValueError(f"voxel_mm must be > 0, got {voxel_mm}")
    if blend_mm < 0:
        raise ValueError(f"blend_mm must be >= 0, got {blend_mm}")
    vertices, faces, edges, cl, rd, lm = _build_arrays(float(voxel_mm), float(blend_mm))
    return Phantom(vertices=vertices, faces=faces, edges=edges, centerlines=dict(cl),
                   radii=dict(rd), landmarks=dict(lm))


# ----------------------------------------------------------------------------- sampling


def surface_points(vertices: np.ndarray, faces: np.ndarray, face_index: np.ndarray,
                   barycentric: np.ndarray) -> np.ndarray:
    """Material surface points from face indices and barycentric coordinates.

    Evaluating the same ``(face_index, barycentric)`` on a deformed copy of the mesh
    (same faces) follows the same material points.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        Vertex positions (mm), rest or deformed.
    faces : ndarray of int, shape (F, 3)
    face_index : ndarray of int, shape (n,)
    barycentric : ndarray, shape (n, 3)
        Weights of the face's three vertices (sum 1).

    Returns
    -------
    points : ndarray of float64, shape (n, 3)
        ``sum_k barycentric[:, k] * vertices[faces[face_index, k]]`` (mm).
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(faces, dtype=np.int64)[np.asarray(face_index, dtype=np.int64)]
    b = np.asarray(barycentric, dtype=np.float64)
    return b[:, 0:1] * v[tri[:, 0]] + b[:, 1:2] * v[tri[:, 1]] + b[:, 2:3] * v[tri[:, 2]]


def _face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, *,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform random points on a triangle mesh.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        Vertex positions (mm).
    faces : ndarray of int, shape (F, 3)
    n : int
        Number of samples.
    seed : int
        Seed of the numpy Generator; the result is a pure function of the inputs.

    Returns
    -------
    points : ndarray of float64, shape (n, 3)
        Sample positions (mm), exactly ``surface_points(vertices, faces, face_index,
        barycentric)``.
    face_index : ndarray of int64, shape (n,)
        Face of each sample, drawn with probability proportional to its area.
    barycentric : ndarray of float64, shape (n, 3)
        Uniform barycentric coordinates within the face (sum 1).
    """
    rng = np.random.default_rng(seed)
    areas = _face_areas(vertices, faces)
    cdf = np.cumsum(areas)
    face_index = np.searchsorted(cdf, rng.uniform(0.0, cdf[-1], int(n)), side="right")
    face_index = np.minimum(face_index, len(areas) - 1).astype(np.int64)
    # sqrt-warp (Osada et al. 2002): uniform density over the triangle.
    r1 = np.sqrt(rng.uniform(size=int(n)))
    r2 = rng.uniform(size=int(n))
    barycentric = np.column_stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2])
    return surface_points(vertices, faces, face_index, barycentric), face_index, barycentric


def _greedy_independent_set(n: int, pairs: np.ndarray) -> np.ndarray:
    """Accept nodes in index order unless an accepted node conflicts (vectorised).

    Rounds of "accept every undecided node with no undecided lower-index neighbour,
    then reject the neighbours of accepted nodes" reproduce exactly the sequential
    greedy scan in index order, in O(log n) rounds in practice.
    """
    state = np.zeros(n, dtype=np.int8)  # 0 undecided, 1 accepted, -1 rejected
    lo, hi = pairs[:, 0], pairs[:, 1]   # lo < hi: lo has priority
    while True:
        undecided = state == 0
        if not undecided.any():
            return np.flatnonzero(state == 1)
        active = undecided[lo] & undecided[hi]
        blocked = np.zeros(n, dtype=bool)
        blocked[hi[active]] = True
        state[undecided & ~blocked] = 1
        state[hi[active & (state[lo] == 1)]] = -1
        lo, hi = lo[active], hi[active]


def sample_beads(vertices: np.ndarray, faces: np.ndarray, *, spacing_mm: float = 1.2,
                 seed: int = 0, oversampling: float = 30.0, return_location: bool = False):
    """Bead centres on the surface: Poisson-disk-like, no two closer than ``spacing_mm``.

    Dart throwing over area-uniform candidates, done as a vectorised greedy maximal
    independent set on the candidate conflict graph (pairs closer than the spacing,
    from a k-d tree): the same result as throwing the candidates one by one.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        Rest-pose vertex positions (mm).
    faces : ndarray of int, shape (F, 3)
    spacing_mm : float
        Minimum Euclidean (3D) distance between bead centres (mm).
    seed : int
        Seed of the numpy Generator.
    oversampling : float
        Candidates per ``spacing_mm**2`` of surface; higher gives a fuller packing.
    return_location : bool
        Also return each bead's face and barycentric coordinates, so the beads can be
        followed on the deformed mesh with ``surface_points`` (no point location).

    Returns
    -------
    beads : ndarray of float64, shape (B, 3)
        Bead centres on the surface (mm).
    face_index : ndarray of int64, shape (B,)
        Only with ``return_location``.
    barycentric : ndarray of float64, shape (B, 3)
        Only with ``return_location``; ``surface_points(vertices, faces, face_index,
        barycentric)`` equals ``beads`` exactly.
    """
    if not spacing_mm > 0:
        raise ValueError(f"spacing_mm must be > 0, got {spacing_mm}")
    area = float(_face_areas(vertices, faces).sum())
    n_candidates = max(int(np.ceil(oversampling * area / spacing_mm**2)), 1)
    candidates, face_index, barycentric = sample_surface(vertices, faces, n_candidates, seed=seed)
    pairs = cKDTree(candidates).query_pairs(spacing_mm, output_type="ndarray")
    # The candidates come in random order, so index order is a random throwing order;
    # pairs at exactly the spacing also conflict (query_pairs uses <=), which only errs
    # on the safe side.
    keep = _greedy_independent_set(len(candidates), np.sort(pairs, axis=1).reshape(-1, 2))
    if return_location:
        return candidates[keep], face_index[keep], barycentric[keep]
    return candidates[keep]


# ----------------------------------------------------------------------------- ROIs


def roi_definitions(phantom: Phantom, *, radius_mm: float = 3.0) -> list[dict]:
    """The five spherical ROIs of the paper, in the ``rois`` YAML layout.

    Parameters
    ----------
    phantom : Phantom
    radius_mm : float
        Sphere radius (mm).

    Returns
    -------
    rois : list of dict
        In ``ROI_NAMES`` order: ``{"name", "label", "center_mm": [x, y, z] (mm,
        rounded to 3 decimals), "radius_mm"}``, centred on the centreline landmarks.
    """
    return [
        {
            "name": name,
            "label": ROI_LABELS[name],
            "center_mm": [round(float(c), 3) for c in phantom.landmarks[name]],
            "radius_mm": float(radius_mm),
        }
        for name in ROI_NAMES
    ]
