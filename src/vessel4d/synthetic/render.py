"""Ray-cast renderer for the synthetic phantom and the calibration chessboard.

The vessel is rendered by casting one ray per sub-pixel sample
(:func:`vessel4d.synthetic.cameras.pixel_rays`) against triangle meshes with Embree
(through trimesh), independently of the reconstruction's Gaussian-splatting model,
so that the synthetic ground truth does not share its image formation. The
chessboard is an analytic ray-plane intersection.

Colours are float RGB in [0, 1] until the final conversion to uint8.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from vessel4d.calibrate.board import Board
from vessel4d.synthetic.cameras import Rig, pixel_rays

__all__ = [
    "RenderResult",
    "board_inner_corners",
    "chessboard_albedo",
    "render_chessboard",
    "render_mesh",
]

# The paper's board (vessel4d.calibrate.board.Board's defaults, the one source of its
# size): 8 x 6 squares of 7.74375 mm (7 x 5 inner corners).
BOARD_SQUARES = tuple(n + 1 for n in Board.inner_corners)
BOARD_SQUARE_MM = Board.square_mm
BOARD_MARGIN_MM = 8.0

# Below this Moller-Trumbore determinant (mm^2: twice the triangle area times the
# cosine to the ray) a triangle is degenerate for the ray.
_DEGENERATE_DET = 1e-14


@dataclass(frozen=True)
class RenderResult:
    """One rendered view.

    Attributes
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB image.
    coverage : ndarray, shape (H, W), float32
        Fraction in [0, 1] of the sub-pixel samples whose first hit is the vessel
        mesh (not an extra mesh, not background): the anti-aliased true silhouette.
    hit : dict or None
        Per-sample extras, ``s = supersample``:

        ``"sample_mesh"`` : int16 (H, W, s, s)
            -1 miss, 0 vessel, ``k >= 1`` ``extra_meshes[k - 1]``.
        ``"sample_face"`` : int64 (H, W, s, s)
            First-hit face index within its own mesh, -1 on a miss.
        ``"sample_depth"`` : float32 (H, W, s, s)
            Camera-frame z of the first hit in mm, ``inf`` on a miss.
        ``"vessel_barycentric"`` : float64 (M, 3)
            Barycentric coordinates of the vessel hits, rows in the order of
            ``np.flatnonzero(sample_mesh.ravel() == 0)`` (the rows passed to
            ``shade_fn``).
        ``"depth"`` : float32 (H, W)
            Vessel z-depth in mm averaged over the pixel's vessel samples, NaN
            where coverage is 0.
    """

    image: np.ndarray
    coverage: np.ndarray
    hit: dict | None = None


def _as_background(background, h: int, w: int) -> np.ndarray:
    """Background as a float32 (H, W, 3) array (broadcast view for a constant)."""
    bg = np.asarray(background, dtype=np.float32)
    if bg.shape == (3,):
        return np.broadcast_to(bg, (h, w, 3))
    if bg.shape == (h, w, 3):
        return bg
    raise ValueError(f"background must be (3,) or ({h}, {w}, 3), got {bg.shape}")


def _to_uint8(
    mean_rgb: np.ndarray, *, noise_std: float, rng: np.random.Generator | None
) -> np.ndarray:
    """Float RGB in [0, 1] -> uint8, with Gaussian sensor noise in 0..255 units."""
    img = mean_rgb.astype(np.float64) * 255.0
    if noise_std > 0:
        if rng is None:
            # Silent default seeds would give every frame and camera the same noise.
            raise ValueError("noise_std > 0 needs an explicit rng (numpy Generator)")
        img += rng.normal(0.0, noise_std, size=img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _barycentric(origin, directions, v0, e1, e2):
    """Moller-Trumbore in float64 for rays known to hit their triangles.

    Embree reports the hit triangle from a float32 test; recomputing the hit in
    float64 puts the barycentric-weighted vertices on the ray to ~1e-9 mm.

    Returns
    -------
    bary : ndarray, shape (M, 3)
        Barycentric coordinates (rows sum to 1). Not clipped: a ray through a
        triangle edge that Embree attributed to the neighbour comes out a hair
        outside (weights down to about -1e-3), which keeps the point on the ray.
    t : ndarray, shape (M,)
        Distance along the unit ray, mm.
    """
    p = np.cross(directions, e2)
    det = np.einsum("ij,ij->i", e1, p)
    bad = np.abs(det) < _DEGENERATE_DET
    inv = 1.0 / np.where(bad, 1.0, det)
    s = origin[None, :] - v0
    b1 = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    b2 = np.einsum("ij,ij->i", directions, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    bary = np.stack([1.0 - b1 - b2, b1, b2], axis=1)
    if bad.any():
        # Edge-on degenerate triangle: no plane to intersect; take its centroid and
        # the distance to it along the ray.
        bary[bad] = 1.0 / 3.0
        centroid = v0[bad] + (e1[bad] + e2[bad]) / 3.0
        t[bad] = np.einsum("ij,ij->i", centroid - origin[None, :], directions[bad])
    return bary, t


def render_mesh(
    rig: Rig,
    camera: int,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    shade_fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
    supersample: int = 2,
    background=(0.0, 0.0, 0.0),
    light_dir=None,
    ambient: float = 0.25,
    extra_meshes: Sequence[tuple[np.ndarray, np.ndarray, Sequence[float]]] = (),
    rng: np.random.Generator | None = None,
    noise_std: float = 0.0,
    illumination: Callable[[np.ndarray], np.ndarray] | None = None,
    smooth: bool = True,
) -> RenderResult:
    """Ray-cast one view of a triangle mesh (plus optional occluders).

    Every sub-pixel sample takes the colour of its first hit over the vessel and the
    extra meshes, or the background; samples are averaged per pixel.

    Shading of a hit: ``albedo * (ambient + (1 - ambient) |n . l|) * illumination``,
    two-sided Lambertian with ``l`` the viewing ray (headlight) unless ``light_dir``
    is given. The result is averaged, noise is added, and it is rounded and clipped
    to uint8.

    Parameters
    ----------
    rig : Rig
    camera : int
        0-based camera index.
    vertices : array_like, shape (V, 3)
        Vessel vertices in world mm.
    faces : array_like of int, shape (F, 3)
        Vessel triangles.
    shade_fn : callable
        ``shade_fn(face_index (M,) int64, barycentric (M, 3) float64) -> (M, 3)``
        albedo, float RGB in [0, 1], for the M vessel hits (rows in sample order, see
        :class:`RenderResult`). Not called when nothing hits the vessel.
    supersample : int
        Samples per pixel side (``s * s`` rays per pixel).
    background : array_like, shape (3,) or (H, W, 3)
        Float RGB in [0, 1] of the samples that hit nothing.
    light_dir : array_like, shape (3,), optional
        Fixed world light direction (sign irrelevant: two-sided). Default: headlight.
    ambient : float
        Ambient fraction in [0, 1]; a surface facing the light has intensity 1.
    extra_meshes : sequence of (vertices (Vk, 3), faces (Fk, 3), rgb (3,))
        Uniformly coloured occluders (e.g. support struts), flat-shaded. They hide
        the vessel but never count towards ``coverage``.
    rng : numpy.random.Generator, optional
        Noise source; required when ``noise_std > 0``.
    noise_std : float
        Standard deviation of additive Gaussian sensor noise in 0..255 units,
        applied to the averaged pixels.
    illumination : callable, optional
        ``illumination(points_world (M, 3) mm) -> (M,)`` multiplicative factor of
        every hit (uneven UV lighting).
    smooth : bool
        Shade the vessel with barycentric-interpolated, area-weighted vertex normals
        (True) or with its flat face normals.

    Returns
    -------
    RenderResult
    """
    v_vessel = np.asarray(vertices, dtype=np.float64)
    f_vessel = np.asarray(faces, dtype=np.int64)
    if v_vessel.ndim != 2 or v_vessel.shape[1] != 3:
        raise ValueError(f"vertices must be (V, 3), got {v_vessel.shape}")
    if f_vessel.ndim != 2 or f_vessel.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3), got {f_vessel.shape}")
    if not 0.0 <= ambient <= 1.0:
        raise ValueError(f"ambient must lie in [0, 1], got {ambient}")
    s = int(supersample)
    w, h = (int(x) for x in rig.image_size[camera])
    bg = _as_background(background, h, w)

    # One combined mesh, so a single Embree query returns the first hit over all of
    # them; face_offsets maps a combined face back to (mesh id, local face).
    all_v, all_f, colours = [v_vessel], [f_vessel], [np.zeros(3)]
    n_v = len(v_vessel)
    for k, (ev, ef, rgb) in enumerate(extra_meshes):
        ev = np.asarray(ev, dtype=np.float64)
        ef = np.asarray(ef, dtype=np.int64)
        if ev.ndim != 2 or ev.shape[1] != 3 or ef.ndim != 2 or ef.shape[1] != 3:
            raise ValueError(f"extra_meshes[{k}] must be ((V, 3), (F, 3), rgb)")
        all_v.append(ev)
        all_f.append(ef + n_v)
        colours.append(np.asarray(rgb, dtype=np.float64).reshape(3))
        n_v += len(ev)
    face_offsets = np.cumsum([0] + [len(f) for f in all_f])
    V = np.concatenate(all_v) if len(all_v) > 1 else v_vessel
    F = np.concatenate(all_f) if len(all_f) > 1 else f_vessel

    origins, dirs = pixel_rays(rig, camera, supersample=s)
    n_rays = len(dirs)
    sample_mesh = np.full(n_rays, -1, dtype=np.int16)
    sample_face = np.full(n_rays, -1, dtype=np.int64)
    sample_depth = np.full(n_rays, np.inf, dtype=np.float32)
    colour = np.empty((h, w, s * s, 3), dtype=np.float32)
    colour[...] = bg[:, :, None, :]
    colour = colour.reshape(-1, 3)
    vessel_bary = np.zeros((0, 3))

    if len(F):
        mesh = trimesh.Trimesh(vertices=V, faces=F, process=False, validate=False)
        tri = RayMeshIntersector(mesh).intersects_first(origins, dirs)
        ray = np.flatnonzero(tri >= 0)
        tri = tri[ray].astype(np.int64)
        d = dirs[ray]
        tv = V[F[tri]]  # (M, 3, 3)
        e1 = tv[:, 1] - tv[:, 0]
        e2 = tv[:, 2] - tv[:, 0]
        bary, t = _barycentric(origins[0], d, tv[:, 0], e1, e2)
        points = origins[0][None, :] + t[:, None] * d
        mesh_id = np.searchsorted(face_offsets, tri, side="right") - 1
        sample_mesh[ray] = mesh_id
        sample_face[ray] = tri - face_offsets[mesh_id]
        sample_depth[ray] = t * (d @ rig.R_cam_world[camera][2])

        normals = np.cross(e1, e2)
        on_vessel = mesh_id == 0
        if smooth and on_vessel.any():
            # Area-weighted vertex normals of the vessel (cross products are twice
            # the area), interpolated with the barycentrics: no faceting in the
            # shading of a finely tessellated tube.
            fn = np.cross(
                v_vessel[f_vessel[:, 1]] - v_vessel[f_vessel[:, 0]],
                v_vessel[f_vessel[:, 2]] - v_vessel[f_vessel[:, 0]],
            )
            idx = f_vessel.ravel()
            vn = np.stack(
                [
                    np.bincount(idx, np.repeat(fn[:, k], 3), minlength=len(v_vessel))
                    for k in range(3)
                ],
                axis=1,
            )
            vf = f_vessel[tri[on_vessel]]
            b = bary[on_vessel]
            normals[on_vessel] = (
                b[:, 0:1] * vn[vf[:, 0]] + b[:, 1:2] * vn[vf[:, 1]] + b[:, 2:3] * vn[vf[:, 2]]
            )
        nrm = np.linalg.norm(normals, axis=1)
        normals /= np.where(nrm > 0, nrm, 1.0)[:, None]
        if light_dir is None:
            light = d
            cos = np.abs(np.einsum("ij,ij->i", normals, light))
        else:
            light = np.asarray(light_dir, dtype=np.float64).reshape(3)
            light = light / np.linalg.norm(light)
            cos = np.abs(normals @ light)
        intensity = ambient + (1.0 - ambient) * cos
        if illumination is not None:
            intensity = intensity * np.asarray(illumination(points), dtype=np.float64).reshape(-1)

        albedo = np.asarray(colours)[mesh_id]
        if on_vessel.any():
            vessel_bary = bary[on_vessel]
            a = np.asarray(shade_fn(tri[on_vessel], vessel_bary), dtype=np.float64)
            if a.shape != (int(on_vessel.sum()), 3):
                raise ValueError(f"shade_fn must return ({int(on_vessel.sum())}, 3), got {a.shape}")
            albedo[on_vessel] = a
        colour[ray] = albedo * intensity[:, None]

    colour = colour.reshape(h, w, s * s, 3)
    mean_rgb = colour.mean(axis=2)
    sample_mesh = sample_mesh.reshape(h, w, s, s)
    sample_depth = sample_depth.reshape(h, w, s, s)
    is_vessel = sample_mesh == 0
    n_vessel = is_vessel.sum(axis=(2, 3))
    coverage = (n_vessel / float(s * s)).astype(np.float32)
    with np.errstate(invalid="ignore"):
        depth_sum = np.where(is_vessel, sample_depth, 0.0).sum(axis=(2, 3))
        depth = (depth_sum / n_vessel).astype(np.float32)
    hit = {
        "sample_mesh": sample_mesh,
        "sample_face": sample_face.reshape(h, w, s, s),
        "sample_depth": sample_depth,
        "vessel_barycentric": vessel_bary,
        "depth": depth,
    }
    image = _to_uint8(mean_rgb, noise_std=noise_std, rng=rng)
    return RenderResult(image=image, coverage=coverage, hit=hit)


def _board_extent(squares, square_mm, margin_mm):
    """Half-sizes (x, y) in mm of the squared area and of the board incl. margin."""
    half_sq = 0.5 * square_mm * np.asarray(squares, dtype=np.float64)
    return half_sq, half_sq + margin_mm


def _board_pattern(x, y, *, squares, square_mm, margin_mm, marker):
    """Board pattern on separate x, y arrays (any equal shapes), mm.

    Returns ``white`` (bool: white square or margin), ``inside`` (on the board incl.
    the marker) and ``dot`` (on the marker, or None without one).
    """
    # Python floats keep float32 inputs in float32 (numpy scalars would upcast).
    half_sq, half_board = _board_extent(squares, square_mm, margin_mm)
    hsx, hsy = (float(q) for q in half_sq)
    hbx, hby = (float(q) for q in half_board)
    sq = float(square_mm)
    ax, ay = np.abs(x), np.abs(y)
    inside = (ax <= hbx) & (ay <= hby)
    in_squares = (ax < hsx) & (ay < hsy)
    # Square (0, 0) at the most negative x, y is black: black iff i + j is even.
    ij = np.floor((x + hsx) / sq) + np.floor((y + hsy) / sq)
    black = in_squares & (np.bitwise_and(ij.astype(np.int32), 1) == 0)
    white = inside & ~black
    dot = None
    if marker is not None:
        _, pos, radius = marker
        px, py = (float(q) for q in np.asarray(pos, dtype=np.float64).reshape(2))
        dot = (x - px) ** 2 + (y - py) ** 2 <= float(radius) ** 2
        inside = inside | dot
    return white, inside, dot


def chessboard_albedo(
    points_board_xy: np.ndarray,
    *,
    squares: tuple[int, int] = BOARD_SQUARES,
    square_mm: float = BOARD_SQUARE_MM,
    margin_mm: float = BOARD_MARGIN_MM,
    marker=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Albedo of the chessboard at board-frame points.

    Board frame: origin at the board centre, x along the ``squares[0]`` side, y along
    the ``squares[1]`` side, z = normal. The square at the most negative x and y is
    black; a white margin of ``margin_mm`` surrounds the squares.

    Parameters
    ----------
    points_board_xy : array_like, shape (M, 2)
        Points in the board plane, mm.
    squares : (int, int)
        Squares along x and y.
    square_mm : float
        Square side, mm.
    margin_mm : float
        White border width around the squares, mm.
    marker : (rgb (3,), position_xy_mm (2,), radius_mm) or None
        Coloured dot (typically in the margin just outside one outer corner, to
        break the 180-degree symmetry of an even x even board). It counts as board
        even where it extends past the margin.

    Returns
    -------
    albedo : ndarray, shape (M, 3)
        Float RGB in [0, 1] (0 outside the board).
    inside : ndarray of bool, shape (M,)
        Point lies on the board (squares, margin or marker).
    """
    xy = np.asarray(points_board_xy, dtype=np.float64).reshape(-1, 2)
    white, inside, dot = _board_pattern(
        xy[:, 0], xy[:, 1], squares=squares, square_mm=square_mm, margin_mm=margin_mm, marker=marker
    )
    albedo = np.repeat(white.astype(np.float64)[:, None], 3, axis=1)
    if dot is not None:
        albedo[dot] = np.asarray(marker[0], dtype=np.float64).reshape(3)
    return albedo, inside


def render_chessboard(
    rig: Rig,
    camera: int,
    *,
    board_R: np.ndarray | None = None,
    board_t: np.ndarray | None = None,
    squares: tuple[int, int] = BOARD_SQUARES,
    square_mm: float = BOARD_SQUARE_MM,
    margin_mm: float = BOARD_MARGIN_MM,
    supersample: int = 3,
    background=(0.1, 0.1, 0.1),
    translucent: bool = True,
    marker=None,
) -> np.ndarray:
    """Render the chessboard by analytic ray-plane intersection (unlit albedo).

    The sample grid is that of :func:`~vessel4d.synthetic.cameras.pixel_rays`; the
    ray-plane intersection is evaluated as the image -> board homography
    ``H^-1``, ``H = K [r1 r2 R t_b + t]``, which is the same intersection without
    materialising millions of rays.

    Parameters
    ----------
    rig : Rig
    camera : int
        0-based camera index.
    board_R : array_like, shape (3, 3), optional
        Board -> world rotation (identity: the board is the world frame).
    board_t : array_like, shape (3,), optional
        Board origin in world mm (default 0).
    squares, square_mm, margin_mm, marker
        As in :func:`chessboard_albedo`.
    supersample : int
        Samples per pixel side.
    background : array_like, shape (3,) or (H, W, 3)
        Float RGB in [0, 1] where the ray misses the board.
    translucent : bool
        Board visible from both sides (the authors' board is seen from below by
        cameras 1, 3, 8, 9), with the same pattern, hence mirrored from behind. If
        False, only the +z side is visible.

    Returns
    -------
    image : ndarray, shape (H, W, 3), uint8
    """
    Rb = np.eye(3) if board_R is None else np.asarray(board_R, dtype=np.float64).reshape(3, 3)
    tb = np.zeros(3) if board_t is None else np.asarray(board_t, dtype=np.float64).reshape(3)
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    w, h = (int(x) for x in rig.image_size[camera])
    bg = _as_background(background, h, w)
    R, t, K = rig.R_cam_world[camera], rig.t_cam_world[camera], rig.K[camera]
    # Board point (x, y, 0) -> camera: R (Rb [x, y, 0] + tb) + t = A [x, y, 1].
    A = np.column_stack([R @ Rb[:, 0], R @ Rb[:, 1], R @ tb + t])
    visible = translucent or np.dot(Rb[:, 2], rig.centers()[camera] - tb) > 0
    # A camera centre in the board plane sees it edge-on: nothing but background.
    if not visible or abs(np.linalg.det(A)) < 1e-12 * np.linalg.norm(A) ** 3:
        return _to_uint8(np.array(bg, dtype=np.float32), noise_std=0.0, rng=None)
    # float32 is ample for board coordinates (~1e-5 mm here) and halves the traffic.
    Hinv = np.linalg.inv(K @ A).astype(np.float32)
    offsets = (np.arange(s) + 0.5) / s - 0.5
    rgb = None if marker is None else np.asarray(marker[0], dtype=np.float32).reshape(3)
    mean = np.zeros((h, w, 3), dtype=np.float32)
    # Sub-sample (i, j) of every pixel at once: s*s passes over (H, W) arrays keep the
    # temporaries at image size and avoid strided reductions over the samples.
    offsets = offsets.astype(np.float32)
    u0 = np.arange(w, dtype=np.float32)[None, :]
    v0 = np.arange(h, dtype=np.float32)[:, None]
    for i in range(s):
        v = v0 + offsets[i]
        for j in range(s):
            u = u0 + offsets[j]
            hx = Hinv[0, 0] * u + (Hinv[0, 1] * v + Hinv[0, 2])
            hy = Hinv[1, 0] * u + (Hinv[1, 1] * v + Hinv[1, 2])
            hw = Hinv[2, 0] * u + (Hinv[2, 1] * v + Hinv[2, 2])
            # H^-1 [u, v, 1] = [x, y, 1] / z_cam: hw > 0 iff the plane point is in
            # front of the camera.
            front = hw > 0
            hw = np.where(front, hw, np.float32(1.0))
            white, inside, dot = _board_pattern(
                hx / hw,
                hy / hw,
                squares=squares,
                square_mm=square_mm,
                margin_mm=margin_mm,
                marker=marker,
            )
            hit = (inside & front)[:, :, None]
            col = np.broadcast_to(white.astype(np.float32)[:, :, None], (h, w, 3))
            if dot is not None:
                col = np.where(dot[:, :, None], rgb, col)
            mean += np.where(hit, col, bg)
    mean /= s * s
    return _to_uint8(mean, noise_std=0.0, rng=None)


def board_inner_corners(
    *,
    squares: tuple[int, int] = BOARD_SQUARES,
    square_mm: float = BOARD_SQUARE_MM,
    board_R: np.ndarray | None = None,
    board_t: np.ndarray | None = None,
) -> np.ndarray:
    """Inner chessboard corners in world mm.

    Parameters
    ----------
    squares : (int, int)
        Squares along x and y (corners: ``(squares[0] - 1) * (squares[1] - 1)``).
    square_mm : float
        Square side, mm.
    board_R, board_t : optional
        Board pose in world as in :func:`render_chessboard` (default: identity, so
        the corners are in the board frame).

    Returns
    -------
    corners : ndarray, shape ((squares[1] - 1) * (squares[0] - 1), 3)
        Row-major: y (rows) outer, x (columns) inner, both increasing; (35, 3) for
        the paper's 8 x 6 board.
    """
    nx, ny = squares
    half_sq = 0.5 * square_mm * np.asarray(squares, dtype=np.float64)
    xs = np.arange(1, nx) * square_mm - half_sq[0]
    ys = np.arange(1, ny) * square_mm - half_sq[1]
    gx, gy = np.meshgrid(xs, ys)  # (ny-1, nx-1): row = y
    local = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    R = np.eye(3) if board_R is None else np.asarray(board_R, dtype=np.float64).reshape(3, 3)
    t0 = np.zeros(3) if board_t is None else np.asarray(board_t, dtype=np.float64).reshape(3)
    return local @ R.T + t0
