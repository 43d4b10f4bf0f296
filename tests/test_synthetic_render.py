"""Ray-cast renderer against analytic spheres and the analytic chessboard."""

from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from vessel4d.synthetic.cameras import paper_rig, pixel_rays, project
from vessel4d.synthetic.render import (
    BOARD_SQUARE_MM,
    RenderResult,
    board_inner_corners,
    chessboard_albedo,
    render_chessboard,
    render_mesh,
)

RADIUS_MM = 20.0
ALBEDO = 0.8
AMBIENT = 0.25


@pytest.fixture(scope="module")
def rig():
    return paper_rig(scale=0.2)  # 272 x 272 px, f = 640 px


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=5, radius=RADIUS_MM)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _uniform(face, bary):
    return np.full((len(face), 3), ALBEDO)


def _ellipse_area_px(rig, camera, centre_mm, radius_mm):
    """Exact image area of a sphere's silhouette (pinhole, fx = fy = f).

    The tangent cone ``(x . a)^2 = |x|^2 cos^2(alpha)`` (camera frame, a = unit
    direction to the centre, sin(alpha) = r / D) cut by the plane z = 1 is the conic
    ``x^T M x + 2 b^T x + c = 0`` with ``x = (X, Y)``; its area is
    ``pi k / sqrt(det M)`` with ``k = b^T M^-1 b - c``.
    """
    pc = rig.R_cam_world[camera] @ centre_mm + rig.t_cam_world[camera]
    dist = np.linalg.norm(pc)
    a = pc / dist
    cos2 = 1.0 - (radius_mm / dist) ** 2
    Q = cos2 * np.eye(3) - np.outer(a, a)  # <= 0 inside the cone
    M, b, c = Q[:2, :2], Q[:2, 2], Q[2, 2]
    k = b @ np.linalg.solve(M, b) - c
    f = rig.K[camera, 0, 0]
    return f * f * np.pi * k / np.sqrt(np.linalg.det(M))


def _analytic_shading(rig, camera, centre_mm, radius_mm):
    """Per-pixel-centre headlight intensity on an exact sphere (NaN off the sphere)."""
    w, h = rig.image_size[camera]
    o, d = pixel_rays(rig, camera)
    oc = o - centre_mm
    bq = np.einsum("ij,ij->i", oc, d)
    disc = bq * bq - (np.einsum("ij,ij->i", oc, oc) - radius_mm**2)
    t = -bq - np.sqrt(np.where(disc > 0, disc, np.nan))
    n = (oc + t[:, None] * d) / radius_mm
    cos = np.abs(np.einsum("ij,ij->i", n, d))
    return cos.reshape(h, w)


@pytest.mark.parametrize("camera, centre", [(4, (0.0, 0.0, 0.0)), (1, (12.0, -9.0, 6.0))])
def test_sphere_coverage_matches_analytic_silhouette(rig, sphere, camera, centre):
    V, F = sphere
    c = np.asarray(centre)
    res = render_mesh(rig, camera, V + c, F, shade_fn=_uniform, supersample=2, ambient=AMBIENT)
    assert isinstance(res, RenderResult)
    w, h = rig.image_size[camera]
    assert res.image.shape == (h, w, 3) and res.image.dtype == np.uint8
    assert res.coverage.shape == (h, w) and res.coverage.dtype == np.float32
    area = _ellipse_area_px(rig, camera, c, RADIUS_MM)
    assert res.coverage.sum() == pytest.approx(area, rel=0.01)

    # Pixels well inside the silhouette are fully covered, well outside empty. The
    # exact silhouette test is on the tangent cone through each pixel centre.
    o, d = pixel_rays(rig, camera)
    to_c = c - o
    cos_ang = (d @ to_c[0]) / np.linalg.norm(to_c[0])
    sin_alpha = RADIUS_MM / np.linalg.norm(to_c[0])
    ang = np.arccos(np.clip(cos_ang, -1, 1)).reshape(h, w)
    alpha = np.arcsin(sin_alpha)
    px = 1.0 / rig.K[camera, 0, 0]  # ~ one pixel in radians near the axis
    inside = ang < alpha - 2 * px
    outside = ang > alpha + 2 * px
    assert inside.sum() > 3000
    assert np.all(res.coverage[inside] == 1.0)
    assert np.all(res.coverage[outside] == 0.0)
    # Empty background is exactly black.
    assert np.all(res.image[outside] == 0)


def test_sphere_lambertian_headlight(rig, sphere):
    V, F = sphere
    res = render_mesh(rig, 4, V, F, shade_fn=_uniform, supersample=2, ambient=AMBIENT)
    cos = _analytic_shading(rig, 4, np.zeros(3), RADIUS_MM)
    expected = 255.0 * ALBEDO * (AMBIENT + (1.0 - AMBIENT) * cos)
    # Away from the limb the shading is smooth, so the 2 x 2 sample mean equals the
    # pixel-centre value to well under a grey level.
    ok = (res.coverage == 1.0) & (cos > 0.3)
    assert ok.sum() > 3000
    err = res.image[..., 0].astype(float)[ok] - expected[ok]
    assert np.abs(err).max() <= 1.5
    np.testing.assert_array_equal(res.image[..., 0], res.image[..., 1])
    # The sphere centre faces the headlight: albedo * (ambient + 1 - ambient) = 204.
    assert res.image[135, 135, 0] == pytest.approx(255 * ALBEDO, abs=1)
    assert res.image[ok, 0].max() == res.image[135, 135, 0]
    # Flat shading of the same sphere stays close (fine tessellation).
    flat = render_mesh(rig, 4, V, F, shade_fn=_uniform, supersample=2, ambient=AMBIENT, smooth=False)
    assert np.abs(flat.image[..., 0].astype(float)[ok] - expected[ok]).max() <= 4.0
    # A fixed light along the optical axis of this camera gives the same picture.
    axis = rig.R_cam_world[4][2]
    fixed = render_mesh(rig, 4, V, F, shade_fn=_uniform, light_dir=-axis, ambient=AMBIENT)
    assert fixed.image[135, 135, 0] == pytest.approx(255 * ALBEDO, abs=1)
    # Illumination multiplies every hit.
    half = render_mesh(rig, 4, V, F, shade_fn=_uniform, ambient=AMBIENT,
                       illumination=lambda p: np.full(len(p), 0.5))
    assert half.image[135, 135, 0] == pytest.approx(0.5 * 255 * ALBEDO, abs=1)
    np.testing.assert_array_equal(half.coverage, res.coverage)


def test_shade_fn_barycentrics_reconstruct_hits_on_rays(rig, sphere):
    V, F = sphere
    c = np.array([5.0, 3.0, -4.0])
    calls = []

    def shade(face, bary):
        calls.append((face.copy(), bary.copy()))
        return np.column_stack([bary[:, 0], bary[:, 1], bary[:, 2]])

    s = 2
    res = render_mesh(rig, 6, V + c, F, shade_fn=shade, supersample=s)
    assert len(calls) == 1
    face, bary = calls[0]
    assert face.dtype.kind == "i" and bary.shape == (len(face), 3)
    # Unclipped float64 barycentrics: a few edge hits come out a hair negative.
    assert bary.min() > -2e-3 and np.mean(bary < 0) < 1e-3
    np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-12)
    pts = np.einsum("mk,mkj->mj", bary, (V + c)[F[face]])
    samples = np.flatnonzero(res.hit["sample_mesh"].ravel() == 0)
    assert len(samples) == len(face)
    np.testing.assert_array_equal(res.hit["sample_face"].ravel()[samples], face)
    np.testing.assert_array_equal(res.hit["vessel_barycentric"], bary)
    o, d = pixel_rays(rig, 6, supersample=s)
    o, d = o[samples], d[samples]
    along = np.einsum("ij,ij->i", pts - o, d)
    off_ray = np.linalg.norm(pts - o - along[:, None] * d, axis=1)
    assert off_ray.max() < 1e-6
    assert np.all(along > 0)
    # The hits lie on the sphere, up to the chord sag of the tessellation, and are
    # the near side (first hits).
    r = np.linalg.norm(pts - c, axis=1)
    assert np.all(r <= RADIUS_MM + 1e-9) and np.all(r > RADIUS_MM - 0.02)
    assert np.all(np.einsum("ij,ij->i", pts - c, d) <= 1e-9)
    # Depth = camera z of the hit.
    _, z = project(rig, 6, pts)
    np.testing.assert_allclose(res.hit["sample_depth"].ravel()[samples], z, rtol=1e-6)
    cov = res.coverage > 0
    assert np.all(np.isfinite(res.hit["depth"][cov])) and np.all(np.isnan(res.hit["depth"][~cov]))
    # The returned albedo (barycentrics as RGB) reaches the image.
    assert res.image[res.coverage == 1].std(axis=0).min() > 5


def test_extra_mesh_occludes_coverage_but_not_image(rig, sphere):
    V, F = sphere
    cam = 4
    centre = rig.centers()[cam]
    x_cam = rig.R_cam_world[cam][0]
    # A 10 mm box 60% of the way to the sphere, shifted to the right so that it hides
    # the right-hand part of the disc (the disc is ~12 mm in radius at that depth).
    box = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    box_v = np.asarray(box.vertices) + 0.4 * centre + 12.0 * x_cam
    box_rgb = (0.1, 0.9, 0.2)
    plain = render_mesh(rig, cam, V, F, shade_fn=_uniform)
    occl = render_mesh(rig, cam, V, F, shade_fn=_uniform, extra_meshes=[(box_v, box.faces, box_rgb)])
    m_plain = plain.hit["sample_mesh"]
    m_occl = occl.hit["sample_mesh"]
    hidden = (m_plain == 0) & (m_occl == 1)
    assert hidden.sum() > 200
    assert ((m_plain == 0) & (m_occl == 0)).sum() > 3 * hidden.sum()
    assert np.all(occl.coverage <= plain.coverage)
    lost = (plain.coverage - occl.coverage).sum()
    assert lost == pytest.approx(hidden.sum() / 4.0)
    # Fully hidden pixels: no coverage, but box-coloured foreground.
    full_box = np.all(m_occl == 1, axis=(2, 3)) & (plain.coverage == 1)
    assert full_box.sum() > 20
    assert np.all(occl.coverage[full_box] == 0)
    px = occl.image[full_box].astype(int)
    assert np.all(px[:, 1] > 100) and np.all(px[:, 1] > 3 * px[:, 0])
    # Where the box is not seen at all, nothing changed.
    untouched = ~np.any(m_occl == 1, axis=(2, 3))
    np.testing.assert_array_equal(occl.image[untouched], plain.image[untouched])
    np.testing.assert_array_equal(occl.coverage[untouched], plain.coverage[untouched])
    np.testing.assert_array_equal(occl.hit["sample_face"][m_occl == 1] < len(box.faces), True)


def test_noise_and_background_are_deterministic(rig, sphere):
    V, F = sphere
    a = render_mesh(rig, 2, V, F, shade_fn=_uniform)
    b = render_mesh(rig, 2, V, F, shade_fn=_uniform)
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.coverage, b.coverage)
    n1 = render_mesh(rig, 2, V, F, shade_fn=_uniform, noise_std=3.0, rng=np.random.default_rng(7))
    n2 = render_mesh(rig, 2, V, F, shade_fn=_uniform, noise_std=3.0, rng=np.random.default_rng(7))
    n3 = render_mesh(rig, 2, V, F, shade_fn=_uniform, noise_std=3.0, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(n1.image, n2.image)
    assert np.any(n1.image != n3.image)
    diff = n1.image.astype(float) - a.image.astype(float)
    interior = a.coverage == 1
    assert np.std(diff[interior]) == pytest.approx(3.0, rel=0.1)
    with pytest.raises(ValueError, match="rng"):
        render_mesh(rig, 2, V, F, shade_fn=_uniform, noise_std=1.0)
    # Gradient background shows where nothing is hit.
    w, h = rig.image_size[2]
    grad = np.zeros((h, w, 3))
    grad[..., 2] = np.linspace(0.0, 1.0, w)[None, :]
    g = render_mesh(rig, 2, V, F, shade_fn=_uniform, background=grad)
    empty = g.coverage == 0
    np.testing.assert_array_equal(g.image[empty, 2], np.rint(grad[empty, 2] * 255).astype(np.uint8))
    np.testing.assert_array_equal(g.image[~empty & (g.coverage == 1)], a.image[~empty & (a.coverage == 1)])


def _tube(n_around=200, n_along=150, radius_mm=2.0, length_mm=60.0):
    """A wavy closed-loop-free tube: n_along * n_around vertices, ~2x faces."""
    th = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    x = np.linspace(-length_mm / 2, length_mm / 2, n_along)
    yc = 5.0 * np.sin(x / 10.0)
    V = np.stack(
        [
            np.broadcast_to(x[:, None], (n_along, n_around)),
            yc[:, None] + radius_mm * np.cos(th)[None, :],
            np.broadcast_to(radius_mm * np.sin(th)[None, :], (n_along, n_around)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    i = np.arange(n_along - 1)[:, None] * n_around
    j = np.arange(n_around)[None, :]
    a, b = i + j, i + (j + 1) % n_around
    F = np.concatenate([np.stack([a, b, a + n_around], -1), np.stack([b, b + n_around, a + n_around], -1)])
    return V, F.reshape(-1, 3)


def test_render_timing_printed(rig, capsys):
    V, F = _tube()
    assert len(V) == 30_000 and len(F) == 59_600
    render_mesh(rig, 0, V, F, shade_fn=_uniform)  # warm-up (imports, Embree device)
    times = []
    for cam in range(len(rig)):
        t0 = time.perf_counter()
        res = render_mesh(rig, cam, V, F, shade_fn=_uniform, supersample=2)
        times.append(time.perf_counter() - t0)
        assert res.coverage.sum() > 300
    with capsys.disabled():
        print(
            f"\nrender_mesh 272x272 ss=2, {len(V)} vertices / {len(F)} faces: "
            f"median {np.median(times):.3f} s, max {max(times):.3f} s over {len(times)} cameras"
        )


# ---------------------------------------------------------------- chessboard


def test_chessboard_albedo_layout():
    sq = BOARD_SQUARE_MM
    pts = np.array(
        [
            [-3.5 * sq, -2.5 * sq],  # most negative square: black
            [-2.5 * sq, -2.5 * sq],  # its +x neighbour: white
            [-3.5 * sq, -1.5 * sq],  # its +y neighbour: white
            [3.5 * sq, 2.5 * sq],  # opposite corner square: (7 + 5) even -> black
            [-4 * sq - 4.0, 0.0],  # margin: white
            [-4 * sq - 8.5, 0.0],  # past the margin: off the board
        ]
    )
    albedo, inside = chessboard_albedo(pts)
    np.testing.assert_array_equal(inside, [True, True, True, True, True, False])
    np.testing.assert_array_equal(albedo[:, 0], [0, 1, 1, 0, 1, 0])
    marker = ((1.0, 0.0, 0.0), (-4 * sq - 4.0, -3 * sq - 4.0), 3.0)
    albedo, inside = chessboard_albedo(np.array([[-4 * sq - 4.0, -3 * sq - 4.0]]), marker=marker)
    np.testing.assert_array_equal(albedo, [[1.0, 0.0, 0.0]])


def test_board_inner_corners_order():
    sq = BOARD_SQUARE_MM
    c = board_inner_corners()
    assert c.shape == (35, 3)
    np.testing.assert_allclose(c[0], [-3 * sq, -2 * sq, 0.0])
    np.testing.assert_allclose(c[1], [-2 * sq, -2 * sq, 0.0])
    np.testing.assert_allclose(c[7], [-3 * sq, -1 * sq, 0.0])
    np.testing.assert_allclose(c[-1], [3 * sq, 2 * sq, 0.0])
    np.testing.assert_allclose(c.mean(axis=0), 0.0, atol=1e-12)


def _assert_corners_at_junctions(image, rig, cam, *, board_R=None, board_t=None):
    """Samples around each projected inner corner, along the board diagonals.

    The four samples sit at +-(e_x + e_y) and +-(e_x - e_y) board-diagonal offsets
    scaled so that each lies >= 2 px from both grid lines through the corner (a fixed
    image-diagonal offset can land on a grid line in oblique views). Each diagonal
    pair must have one pure colour, the two diagonals opposite ones, and the +x +y
    quadrant of corner (i, j) (1-based square counts) must be black iff i + j is even
    -- the same in mirrored views from below.
    """
    R = np.eye(3) if board_R is None else board_R
    t = np.zeros(3) if board_t is None else board_t
    corners_local = board_inner_corners()
    uv0, _ = project(rig, cam, corners_local @ R.T + t)
    grey = image.astype(float).mean(axis=2)
    eps = 1e-3  # mm, for the local image Jacobian
    for k, (p, (u, v)) in enumerate(zip(corners_local, uv0)):
        jx = (project(rig, cam, ((p + [eps, 0, 0]) @ R.T + t)[None])[0][0] - (u, v)) / eps
        jy = (project(rig, cam, ((p + [0, eps, 0]) @ R.T + t)[None])[0][0] - (u, v)) / eps
        area = abs(jx[0] * jy[1] - jx[1] * jy[0])
        alpha = 2.0 * max(np.linalg.norm(jx), np.linalg.norm(jy)) / area  # mm
        samples = {}
        for sx, sy in [(1, 1), (-1, -1), (1, -1), (-1, 1)]:
            q = np.array([u, v]) + alpha * (sx * jx + sy * jy)
            samples[sx, sy] = grey[int(round(q[1])), int(round(q[0]))]
        i, j = k % 7 + 1, k // 7 + 1
        pp = 0.0 if (i + j) % 2 == 0 else 255.0  # colour of square (i, j), +x +y of corner
        mm = 255.0 - pp
        assert samples[1, 1] == pp and samples[-1, -1] == pp, (cam, k, samples)
        assert samples[1, -1] == mm and samples[-1, 1] == mm, (cam, k, samples)


def test_chessboard_corners_at_checker_junctions_all_cameras():
    rig = paper_rig(scale=0.5)
    corners = board_inner_corners()
    for cam in range(len(rig)):
        img = render_chessboard(rig, cam)
        w, h = rig.image_size[cam]
        assert img.shape == (h, w, 3) and img.dtype == np.uint8
        _, depth = project(rig, cam, corners)
        assert np.all(depth > 0)
        _assert_corners_at_junctions(img, rig, cam)


def test_chessboard_translucency_and_pose():
    rig = paper_rig(scale=0.5)
    assert rig.centers()[0, 2] < 0  # cam1 looks up at the board from below
    seen = render_chessboard(rig, 0, translucent=True)
    hidden = render_chessboard(rig, 0, translucent=False)
    assert np.all(hidden == round(0.1 * 255))
    assert (seen.astype(float).mean(axis=2) < 20).sum() > 1000  # black squares visible
    from_above = render_chessboard(rig, 1, translucent=False)
    np.testing.assert_array_equal(from_above, render_chessboard(rig, 1, translucent=True))
    # A moved and tilted board: corners moved with it stay on the junctions.
    ang = np.deg2rad(25.0)
    Rz = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    tilt = np.deg2rad(10.0)
    Rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    R, t = Rx @ Rz, np.array([4.0, -6.0, 3.0])
    np.testing.assert_allclose(board_inner_corners(board_R=R, board_t=t), board_inner_corners() @ R.T + t)
    for cam in (0, 4, 8):
        img = render_chessboard(rig, cam, board_R=R, board_t=t)
        _assert_corners_at_junctions(img, rig, cam, board_R=R, board_t=t)


def test_chessboard_homography_equals_ray_plane_intersection():
    # Brute force: every pixel_rays sample intersected with the tilted plane.
    rig = paper_rig(scale=0.1)
    tilt = np.deg2rad(20.0)
    R = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    t = np.array([3.0, 2.0, -5.0])
    s = 2
    for cam in (0, 5):
        img = render_chessboard(rig, cam, board_R=R, board_t=t, supersample=s)
        o, d = pixel_rays(rig, cam, supersample=s)
        n = R[:, 2]
        lam = ((t - o) @ n) / (d @ n)
        p = o + lam[:, None] * d
        albedo, inside = chessboard_albedo(((p - t) @ R)[:, :2])
        colour = np.where((inside & (lam > 0))[:, None], albedo, 0.1)
        w, h = rig.image_size[cam]
        ref = np.clip(np.rint(colour.reshape(h, w, s * s, 3).mean(axis=2) * 255), 0, 255)
        assert np.mean(img != ref) < 1e-3  # only samples on a square edge may differ
        assert np.abs(img.astype(float) - ref).max() <= 64


def test_chessboard_marker_dot():
    rig = paper_rig(scale=0.5)
    sq = BOARD_SQUARE_MM
    pos = (-4 * sq - 4.0, -3 * sq - 4.0)
    marker = ((1.0, 0.0, 0.0), pos, 3.0)
    for cam in (0, 3, 5):
        img = render_chessboard(rig, cam, marker=marker)
        uv, _ = project(rig, cam, np.array([[pos[0], pos[1], 0.0]]))
        u, v = np.rint(uv[0]).astype(int)
        np.testing.assert_array_equal(img[v, u], [255, 0, 0])
        plain = render_chessboard(rig, cam)
        np.testing.assert_array_equal(plain[v, u], [255, 255, 255])  # margin without it
        red = (img[..., 0] > 200) & (img[..., 1] < 50)
        assert red.sum() > 20 and not ((plain[..., 0] > 200) & (plain[..., 1] < 50)).any()
