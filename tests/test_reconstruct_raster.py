"""Differentiable rasterizers (vessel4d.reconstruct.raster*) against independent computation.

Every test runs on both CPU backends, ``torch`` and ``numba`` (the autouse ``backend``
fixture gives the module's ``rasterize`` that backend as its default). The brute-force
reference below evaluates every Gaussian at every pixel in float64 and
composites each pixel with the literal 3DGS loop (sequential over Gaussians sorted by
camera depth, alpha clamp, 1/255 skip, stop before T < 1e-4). Its projection is written
independently of the backend (full 3x3 covariances, another quaternion formula,
matrix inverse of Sigma_2d).
"""

from __future__ import annotations

import functools
import math
import re
import sys
import types

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vessel4d.errors import InputError  # noqa: E402
from vessel4d.reconstruct import raster_gsplat  # noqa: E402
from vessel4d.reconstruct.raster import RasterCamera, RasterSettings  # noqa: E402
from vessel4d.reconstruct.raster import rasterize as _rasterize  # noqa: E402
from vessel4d.reconstruct.raster_torch import rasterize_torch  # noqa: E402

ALPHA_MIN, ALPHA_MAX, T_MIN, EPS2D, NEAR = 1 / 255, 0.99, 1e-4, 0.3, 1.0
rasterize = _rasterize


@pytest.fixture(params=["torch", "numba"], autouse=True)
def backend(request, monkeypatch):
    """Each test once per CPU backend: ``rasterize`` defaults to it (an explicit
    ``backend=`` still wins)."""
    monkeypatch.setitem(globals(), "rasterize", functools.partial(_rasterize, backend=request.param))
    return request.param


# ----------------------------------------------------------------------------- reference
def _skew(v):
    z = torch.zeros_like(v[:, 0])
    return torch.stack([z, -v[:, 2], v[:, 1], v[:, 2], z, -v[:, 0], -v[:, 1], v[:, 0], z],
                       dim=-1).reshape(-1, 3, 3)


def _rotmat_ref(q):
    # R = (w^2 - |v|^2) I + 2 v v^T + 2 w [v]_x
    q = q / q.norm(dim=-1, keepdim=True)
    w, v = q[:, 0], q[:, 1:]
    eye = torch.eye(3, dtype=q.dtype)
    return ((w * w - (v * v).sum(-1))[:, None, None] * eye + 2 * v[:, :, None] * v[:, None, :]
            + 2 * w[:, None, None] * _skew(v))


def reference_render(means, quats, scales, opacities, colors, K, R, t, width, height, *,
                     background=(0.0, 0.0, 0.0), alpha_max=ALPHA_MAX, t_min=T_MIN,
                     pixel_offset=0.0, stop_inclusive=False):
    """Dense float64 render; returns dict with image, alpha, depth and the upstream means2d.

    ``pixel_offset`` = 0.5 with a K shifted by +0.5 reproduces gsplat's convention
    (pixel centres at j + 0.5); ``stop_inclusive`` uses gsplat's ``T <= t_min``.
    """
    f64 = torch.float64
    means, quats, scales, opacities, colors = (x.to(f64) for x in (means, quats, scales, opacities, colors))
    K, R, t = (torch.as_tensor(np.asarray(x), dtype=f64) for x in (K, R, t))
    rot = _rotmat_ref(quats)
    sigma = rot @ torch.diag_embed(scales * scales) @ rot.transpose(1, 2)
    pc = means @ R.T + t
    sigma_c = R @ sigma @ R.T
    x, y, z = pc.unbind(-1)
    valid = z > NEAR
    zs = torch.where(valid, z, torch.ones_like(z))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    # Batched over one camera like gsplat's meta["means2d"]; both are upstream of the image.
    means2d_batched = torch.stack([fx * x / zs + cx, fy * y / zs + cy], -1)[None]
    means2d = means2d_batched[0]
    if means2d.requires_grad:
        means2d.retain_grad()
    # Documented Jacobian clamp: 30 % of the half fov beyond the image edges.
    edge_l, edge_r = -0.5 + pixel_offset, width - 0.5 + pixel_offset
    edge_t, edge_b = -0.5 + pixel_offset, height - 0.5 + pixel_offset
    mx, my = 0.3 * 0.5 * width / fx, 0.3 * 0.5 * height / fy
    tx = torch.clamp(x / zs, (edge_l - cx) / fx - mx, (edge_r - cx) / fx + mx)
    ty = torch.clamp(y / zs, (edge_t - cy) / fy - my, (edge_b - cy) / fy + my)
    J = torch.zeros(len(z), 2, 3, dtype=f64)
    J[:, 0, 0] = fx / zs
    J[:, 0, 2] = -fx * tx / zs
    J[:, 1, 1] = fy / zs
    J[:, 1, 2] = -fy * ty / zs
    cov2d = J @ sigma_c @ J.transpose(1, 2) + EPS2D * torch.eye(2, dtype=f64)
    inv = torch.linalg.inv(cov2d)
    vv, uu = torch.meshgrid(torch.arange(height, dtype=f64), torch.arange(width, dtype=f64),
                            indexing="ij")
    grid = torch.stack([uu, vv], -1) + pixel_offset
    d = grid[None] - means2d[:, None, None, :]
    power = 0.5 * torch.einsum("nhwi,nij,nhwj->nhw", d, inv, d)
    alpha = opacities[:, None, None] * torch.exp(-power)
    passes = (alpha >= ALPHA_MIN) & valid[:, None, None]
    alpha = alpha.clamp(max=alpha_max)
    T = torch.ones(height, width, dtype=f64)
    max_weight = torch.zeros(len(z), dtype=f64)
    done = torch.zeros(height, width, dtype=torch.bool)
    C = torch.zeros(height, width, 3, dtype=f64)
    D = torch.zeros(height, width, dtype=f64)
    for i in torch.argsort(z.detach(), stable=True).tolist():
        a = alpha[i]
        ok = passes[i] & ~done
        test_T = T * (1 - a)
        stop = ok & ((test_T <= t_min) if stop_inclusive else (test_T < t_min))
        done = done | stop
        ok = ok & ~stop
        w = torch.where(ok, a * T, torch.zeros_like(a))
        max_weight[i] = w.detach().max()
        C = C + w[..., None] * colors[i]
        D = D + w * z[i]
        T = torch.where(ok, test_T, T)
    acc = 1 - T
    bg = torch.as_tensor(background, dtype=f64)
    return {"image": C + (1 - acc)[..., None] * bg, "alpha": acc, "depth": D / acc.clamp_min(1e-10),
            "means2d": means2d, "means2d_batched": means2d_batched, "visible": passes.flatten(1).any(1),
            "max_weight": max_weight}


# ----------------------------------------------------------------------------- scenes
def _camera(width=24, height=20):
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [0.3, -0.2, 0.1]).as_matrix()
    K = np.array([[30.0, 0.0, 10.3], [0.0, 28.0, 11.7], [0.0, 0.0, 1.0]])
    return RasterCamera(K=K, R_cam_world=R, t_cam_world=np.array([1.0, -2.0, 3.0]),
                        width=width, height=height)


def _random_scene(camera, n=30, seed=0, dtype=torch.float64):
    """Gaussians in front (overlapping near the centre), behind the camera and off-image."""
    rng = np.random.default_rng(seed)
    R, t = np.asarray(camera.R_cam_world), np.asarray(camera.t_cam_world)
    K = np.asarray(camera.K)
    z = rng.uniform(6.0, 16.0, n)
    uv = np.stack([rng.uniform(-4, camera.width + 4, n), rng.uniform(-4, camera.height + 4, n)], 1)
    uv[:8] = rng.normal([10.0, 10.0], 0.7, (8, 2))              # overlapping cluster
    uv[8:10] = [[-25.0, 5.0], [camera.width + 30.0, 8.0]]        # far off-image
    p_cam = np.column_stack([(uv[:, 0] - K[0, 2]) / K[0, 0] * z, (uv[:, 1] - K[1, 2]) / K[1, 1] * z, z])
    p_cam[10:12, 2] = [-5.0, 0.5]                                # behind / inside near plane
    means = (p_cam - t) @ R                                     # p_world = R^T (p_cam - t)
    scene = dict(
        means=means, quats=rng.normal(size=(n, 4)), scales=rng.uniform(0.08, 0.6, (n, 3)),
        opacities=rng.uniform(0.05, 0.995, n), colors=rng.uniform(0, 1, (n, 3)))
    scene["opacities"][:8] = rng.uniform(0.95, 0.995, 8)         # saturate, stop early
    scene["scales"][:8] = rng.uniform(0.4, 0.8, (8, 3))
    return {k: torch.tensor(v, dtype=dtype, requires_grad=True) for k, v in scene.items()}


def _args(scene):
    return [scene[k] for k in ("means", "quats", "scales", "opacities", "colors")]


def _grads(scene, outputs, weights):
    loss = sum((o * w).sum() for o, w in zip(outputs, weights))
    return torch.autograd.grad(loss, _args(scene), allow_unused=False)


@pytest.fixture
def random_case(backend):
    cam = _camera()
    scene = _random_scene(cam)
    out = rasterize(*_args(scene), cam, background=(0.1, 0.2, 0.3))
    ref = reference_render(*_args(scene), cam.K, cam.R_cam_world, cam.t_cam_world, cam.width,
                           cam.height, background=(0.1, 0.2, 0.3))
    return cam, scene, out, ref


# ----------------------------------------------------------------------------- vs reference
def test_random_scene_matches_dense_reference(random_case):
    cam, scene, out, ref = random_case
    assert out.image.shape == (20, 24, 3) and out.alpha.shape == (20, 24) and out.depth.shape == (20, 24)
    assert out.image.dtype == torch.float64
    np.testing.assert_allclose(out.image.detach(), ref["image"].detach(), atol=1e-10)
    np.testing.assert_allclose(out.alpha.detach(), ref["alpha"].detach(), atol=1e-10)
    np.testing.assert_allclose(out.depth.detach(), ref["depth"].detach(), rtol=1e-9, atol=1e-9)
    # The scene exercises what it should: culled, saturated and early-stopped pixels.
    assert (out.radii[10:12] == 0).all() and (out.radii[:8] > 0).all()
    # Every Gaussian with a pixel at alpha >= 1/255 has a radius (a box that only
    # grazes the image corner may have one without such a pixel).
    assert (out.radii[ref["visible"]] > 0).all()
    assert int((out.radii > 0).sum()) - int(ref["visible"].sum()) <= 2
    assert out.alpha.max() > 1 - 1e-3 and out.n_pairs > 200
    # Each Gaussian's largest compositing weight alpha T over the pixels: hidden and
    # culled ones 0, and no gradient.
    np.testing.assert_allclose(out.max_weight, ref["max_weight"], atol=1e-10)
    assert (out.max_weight[10:12] == 0).all() and (out.max_weight == 0).any()
    assert out.max_weight.dtype == torch.float64 and not out.max_weight.requires_grad
    no_stop = rasterize(*_args(scene), cam, background=(0.1, 0.2, 0.3), transmittance_min=1e-300)
    assert (no_stop.image - out.image).abs().max() > 1e-4


def test_random_scene_gradients_match_reference(random_case):
    cam, scene, _, _ = random_case
    out = rasterize(*_args(scene), cam, background=(0.1, 0.2, 0.3))
    ref = reference_render(*_args(scene), cam.K, cam.R_cam_world, cam.t_cam_world, cam.width,
                           cam.height, background=(0.1, 0.2, 0.3))
    out.means2d.retain_grad()
    g = torch.Generator().manual_seed(1)
    weights = [torch.rand(out.image.shape, generator=g, dtype=torch.float64),
               torch.rand(out.alpha.shape, generator=g, dtype=torch.float64),
               0.01 * torch.rand(out.depth.shape, generator=g, dtype=torch.float64)]
    loss_out = sum((o * w).sum() for o, w in zip((out.image, out.alpha, out.depth), weights))
    loss_ref = sum((o * w).sum() for o, w in zip((ref["image"], ref["alpha"], ref["depth"]), weights))
    loss_out.backward(inputs=_args(scene) + [out.means2d])
    mine = [x.grad.clone() for x in _args(scene)] + [out.means2d.grad.clone()]
    for x in _args(scene):
        x.grad = None
    loss_ref.backward(inputs=_args(scene) + [ref["means2d"]])
    theirs = [x.grad.clone() for x in _args(scene)] + [ref["means2d"].grad.clone()]
    for x in _args(scene):
        x.grad = None
    names = ["means", "quats", "scales", "opacities", "colors", "means2d"]
    for name, a, b in zip(names, mine, theirs):
        assert b.abs().max() > 1e-3, name                      # a gradient that can fail
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9 * float(b.abs().max()), err_msg=name)


def test_float32_matches_reference_to_1e5():
    cam = _camera()
    scene = _random_scene(cam, seed=3, dtype=torch.float32)
    out = rasterize(*_args(scene), cam)
    ref = reference_render(*_args(scene), cam.K, cam.R_cam_world, cam.t_cam_world, cam.width, cam.height)
    assert out.image.dtype == torch.float32
    np.testing.assert_allclose(out.image.detach(), ref["image"].detach(), atol=1e-5)
    np.testing.assert_allclose(out.alpha.detach(), ref["alpha"].detach(), atol=1e-5)
    grads = _grads(scene, [out.image], [torch.ones_like(out.image)])
    ref_grads = torch.autograd.grad(ref["image"].sum(), _args(scene))
    for a, b in zip(grads, ref_grads):
        np.testing.assert_allclose(a, b, rtol=2e-3, atol=2e-4 * float(b.abs().max()))


def test_row_bands_with_checkpointing_equal_single_pass(random_case, monkeypatch):
    from vessel4d.reconstruct import raster_torch

    cam, scene, out, _ = random_case
    checkpointed = []
    real = raster_torch.checkpoint
    monkeypatch.setattr(raster_torch, "checkpoint",
                        lambda *a, **k: checkpointed.append(1) or real(*a, **k))
    banded = rasterize_torch(*_args(scene), cam, RasterSettings(background=(0.1, 0.2, 0.3)),
                             max_pairs=300)
    assert len(checkpointed) >= 3                   # several bands, each checkpointed
    for name in ("image", "alpha", "depth"):
        np.testing.assert_allclose(getattr(banded, name).detach(), getattr(out, name).detach(), atol=1e-12)
    assert banded.n_pairs == out.n_pairs
    np.testing.assert_allclose(banded.max_weight, out.max_weight, atol=1e-12)
    w = torch.rand(out.image.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    a = torch.autograd.grad((out.image * w).sum(), _args(scene), retain_graph=True)
    b = torch.autograd.grad((banded.image * w).sum(), _args(scene))
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-12)


def test_gradcheck_tiny_scene():
    cam = RasterCamera(K=[[9.0, 0, 3.6], [0, 8.0, 2.4], [0, 0, 1]], R_cam_world=np.eye(3),
                       t_cam_world=[0.2, -0.1, 0.0], width=8, height=6)
    means = torch.tensor([[0.0, 0.1, 5.0], [0.3, -0.2, 6.0], [-0.2, 0.0, 7.0]], dtype=torch.float64)
    quats = torch.tensor([[1.0, 0.2, -0.1, 0.3], [0.9, -0.3, 0.2, 0.1], [1.0, 0.0, 0.4, -0.2]],
                         dtype=torch.float64)
    scales = torch.tensor([[2.5, 3.0, 2.0], [3.0, 2.2, 2.8], [2.6, 2.9, 3.1]], dtype=torch.float64)
    opac = torch.tensor([0.6, 0.5, 0.55], dtype=torch.float64)
    cols = torch.tensor([[0.9, 0.1, 0.2], [0.1, 0.8, 0.3], [0.2, 0.3, 0.9]], dtype=torch.float64)
    inputs = [x.clone().requires_grad_() for x in (means, quats, scales, opac, cols)]
    # Preconditions: every pair is far from the 1/255 threshold, T far above 1e-4.
    ref = reference_render(*inputs, cam.K, cam.R_cam_world, cam.t_cam_world, 8, 6)
    out = rasterize(*inputs, cam)
    assert out.n_pairs == 3 * 8 * 6
    assert float(ref["alpha"].detach().max()) < 0.95

    def f(*xs):
        o = rasterize(*xs, cam, background=(0.3, 0.2, 0.1))
        return o.image, o.alpha, o.depth
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-6, rtol=1e-5)


# ----------------------------------------------------------------------------- hand-derived
def _single(mean, scale, opacity, color, f=50.0, c=(15.0, 12.0), size=(31, 25), **kw):
    cam = RasterCamera(K=[[f, 0, c[0]], [0, f, c[1]], [0, 0, 1]], R_cam_world=np.eye(3),
                       t_cam_world=np.zeros(3), width=size[0], height=size[1])
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    out = rasterize(t([mean]), t([[1.0, 0, 0, 0]]), t([[scale] * 3]), t([opacity]), t([color]), cam, **kw)
    return out, cam


def _analytic_alpha(cov, centre, opacity, size):
    v, u = np.mgrid[0:size[1], 0:size[0]].astype(float)
    d = np.stack([u - centre[0], v - centre[1]], -1)
    power = 0.5 * np.einsum("hwi,ij,hwj->hw", d, np.linalg.inv(cov), d)
    a = opacity * np.exp(-power)
    return np.where(a >= 1 / 255, np.minimum(a, 0.99), 0.0)


def test_isotropic_gaussian_on_axis_is_analytic_2d_gaussian():
    out, _ = _single([0.0, 0.0, 20.0], 2.0, 0.7, [0.2, 0.5, 1.0])
    sigma2 = (50.0 * 2.0 / 20.0) ** 2 + EPS2D              # f s / z in quadrature with eps2d
    expect = _analytic_alpha(sigma2 * np.eye(2), (15.0, 12.0), 0.7, (31, 25))
    np.testing.assert_allclose(out.alpha.detach(), expect, atol=1e-12)
    np.testing.assert_allclose(out.image.detach(), expect[..., None] * [0.2, 0.5, 1.0], atol=1e-12)
    np.testing.assert_allclose(out.depth.detach()[expect > 0], 20.0, rtol=1e-12)
    assert float(out.alpha[12, 15]) == pytest.approx(0.7, abs=1e-12)
    # Footprint: exactly the pixels with alpha >= 1/255; the radius is the ellipse's.
    assert out.n_pairs == int((expect > 0).sum())
    assert int(out.radii[0]) == math.ceil(math.sqrt(2 * math.log(255 * 0.7) * sigma2))


def test_off_axis_gaussian_uses_perspective_jacobian():
    x, y, z, s, f = 2.0, -1.5, 20.0, 1.5, 50.0
    out, _ = _single([x, y, z], s, 0.5, [1.0, 1.0, 1.0])
    a, b = x / z, y / z
    cov = s * s * (f / z) ** 2 * np.array([[1 + a * a, a * b], [a * b, 1 + b * b]]) + EPS2D * np.eye(2)
    centre = (f * a + 15.0, f * b + 12.0)
    np.testing.assert_allclose(out.means2d.detach()[0], centre, atol=1e-12)
    np.testing.assert_allclose(out.alpha.detach(), _analytic_alpha(cov, centre, 0.5, (31, 25)), atol=1e-12)


def test_jacobian_clamp_beyond_the_image_edge():
    # Centre at u = -35 px (x/z = -1), beyond the clamp -(cx + 0.5)/f - 0.3 W/(2f) = -0.403:
    # the covariance uses the clamped x/z, the mean does not.
    x, z, s, f = -20.0, 20.0, 5.0, 50.0
    out, _ = _single([x, 0.0, z], s, 0.9, [1.0, 1.0, 1.0])
    a_c = -(15.5 / f + 0.3 * 31 / (2 * f))
    cov = s * s * (f / z) ** 2 * np.array([[1 + a_c * a_c, 0.0], [0.0, 1.0]]) + EPS2D * np.eye(2)
    centre = (f * x / z + 15.0, 12.0)
    expect = _analytic_alpha(cov, centre, 0.9, (31, 25))
    assert (expect > 0).sum() > 20                          # it reaches into the image
    np.testing.assert_allclose(out.means2d.detach()[0], centre, atol=1e-12)
    np.testing.assert_allclose(out.alpha.detach(), expect, atol=1e-12)


def test_opacity_and_colour_scale_the_image():
    base, _ = _single([0.0, 0.0, 20.0], 2.0, 0.4, [0.5, 0.5, 0.5])
    double_o, _ = _single([0.0, 0.0, 20.0], 2.0, 0.8, [0.5, 0.5, 0.5])
    double_c, _ = _single([0.0, 0.0, 20.0], 2.0, 0.4, [1.0, 1.0, 1.0])
    both = (base.alpha > 0) & (double_o.alpha > 0)
    np.testing.assert_allclose(double_o.image.detach()[both], 2 * base.image.detach()[both], rtol=1e-12)
    np.testing.assert_allclose(double_c.image.detach(), 2 * base.image.detach(), rtol=1e-12)
    # Pixels only the higher opacity lifts over 1/255 are new in its footprint.
    assert int((double_o.alpha > 0).sum()) > int((base.alpha > 0).sum())


def _two_gaussians(z_red, z_green, order=(0, 1)):
    cam = RasterCamera(K=[[50.0, 0, 15.0], [0, 50.0, 12.0], [0, 0, 1]], R_cam_world=np.eye(3),
                       t_cam_world=np.zeros(3), width=31, height=25)
    means = [[0.0, 0.0, z_red], [0.0, 0.0, z_green]]
    colors = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    idx = list(order)
    t = lambda v: torch.tensor(v, dtype=torch.float64)[idx]  # noqa: E731
    return rasterize(t(means), t([[1.0, 0, 0, 0]] * 2), t([[z_red / 10, z_red / 10, 0.1],
                     [z_green / 10, z_green / 10, 0.1]]), t([0.8, 0.8]), t(colors), cam)


def test_two_gaussians_occlude_front_to_back():
    red_front = _two_gaussians(10.0, 20.0)
    centre = red_front.image.detach()[12, 15]
    np.testing.assert_allclose(centre, [0.8, 0.8 * 0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(red_front.depth.detach()[12, 15], (0.8 * 10 + 0.16 * 20) / 0.96, rtol=1e-12)
    green_front = _two_gaussians(20.0, 10.0)
    np.testing.assert_allclose(green_front.image.detach()[12, 15], [0.16, 0.8, 0.0], atol=1e-12)
    swapped = _two_gaussians(10.0, 20.0, order=(1, 0))
    assert torch.equal(swapped.image, red_front.image)


def test_early_stop_excludes_the_gaussian_that_would_drop_T_below_1e4():
    cam = RasterCamera(K=[[40.0, 0, 4.0], [0, 40.0, 4.0], [0, 0, 1]], R_cam_world=np.eye(3),
                       t_cam_world=np.zeros(3), width=9, height=9)
    n = 4
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    colors = t([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 1.0, 1.0]])
    out = rasterize(t([[0, 0, 10.0 + i] for i in range(n)]), t([[1.0, 0, 0, 0]] * n),
                    t([[0.5, 0.5, 0.5]] * n), t([0.97] * n), colors, cam)
    # T: 1 -> 0.03 -> 9e-4 -> (2.7e-5 < 1e-4: stop, third and fourth excluded).
    np.testing.assert_allclose(out.image.detach()[4, 4], [0.97, 0.97 * 0.03, 0.0], atol=1e-12)
    np.testing.assert_allclose(out.alpha.detach()[4, 4], 1 - 0.03 ** 2, atol=1e-12)
    # With the rule off (T_min tiny) all four contribute.
    full = rasterize(t([[0, 0, 10.0 + i] for i in range(n)]), t([[1.0, 0, 0, 0]] * n),
                     t([[0.5, 0.5, 0.5]] * n), t([0.97] * n), colors, cam, transmittance_min=1e-12)
    np.testing.assert_allclose(full.alpha.detach()[4, 4], 1 - 0.03 ** 4, atol=1e-12)


def test_alpha_is_clamped_at_alpha_max():
    out, _ = _single([0.0, 0.0, 20.0], 2.0, 0.999, [1.0, 1.0, 1.0])
    assert float(out.alpha[12, 15]) == pytest.approx(0.99, abs=1e-12)


def test_projected_means_equal_cv2_project_points():
    cam = _camera(64, 48)
    rng = np.random.default_rng(5)
    R, t, K = (np.asarray(x) for x in (cam.R_cam_world, cam.t_cam_world, cam.K))
    p_cam = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(-3, 3, 50), rng.uniform(5, 20, 50)])
    world = (p_cam - t) @ R
    out = rasterize(torch.tensor(world), torch.tensor(rng.normal(size=(50, 4))),
                    torch.full((50, 3), 0.2, dtype=torch.float64),
                    torch.full((50,), 0.5, dtype=torch.float64),
                    torch.full((50, 3), 0.5, dtype=torch.float64), cam)
    rvec, _ = cv2.Rodrigues(R)
    expect, _ = cv2.projectPoints(world, rvec, t, K, np.zeros(5))
    np.testing.assert_allclose(out.means2d.detach(), expect[:, 0], atol=1e-9)


# ----------------------------------------------------------------------------- edge cases
def test_background_is_added_with_one_minus_alpha(random_case):
    cam, scene, out, _ = random_case
    black = rasterize(*_args(scene), cam)
    bg = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    np.testing.assert_allclose((out.image - black.image).detach(),
                               ((1 - black.alpha)[..., None] * bg).detach(), atol=1e-12)
    empty_px = black.alpha == 0
    assert empty_px.any() and torch.equal(out.image[empty_px], bg.expand(int(empty_px.sum()), 3))


def test_empty_scene_renders_background():
    cam = _camera()
    z = lambda *s: torch.zeros(*s, dtype=torch.float32, requires_grad=True)  # noqa: E731
    inputs = [z(0, 3), z(0, 4), z(0, 3), z(0), z(0, 3)]
    out = rasterize(*inputs, cam, background=(0.5, 0.25, 1.0))
    assert torch.equal(out.image, torch.tensor([0.5, 0.25, 1.0]).expand(20, 24, 3))
    assert torch.equal(out.alpha, torch.zeros(20, 24)) and torch.equal(out.depth, torch.zeros(20, 24))
    assert out.means2d.shape == (0, 2) and out.radii.shape == (0,) and out.n_pairs == 0
    out.image.sum().backward()                      # still part of the graph
    assert all(x.grad is not None and x.grad.numel() == 0 for x in inputs)


def test_all_culled_scene_gives_background_and_zero_gradients():
    cam = _camera()
    scene = _random_scene(cam, n=12, seed=4)
    with torch.no_grad():
        R, t = torch.tensor(np.asarray(cam.R_cam_world)), torch.tensor(np.asarray(cam.t_cam_world))
        pc = scene["means"] @ R.T + t
        pc[:, 2] = -pc[:, 2].abs() - 1.0            # everything behind the camera
        scene["means"].copy_((pc - t) @ R)
    out = rasterize(*_args(scene), cam, background=(0.2, 0.2, 0.2))
    assert torch.equal(out.image, torch.full((20, 24, 3), 0.2, dtype=torch.float64))
    assert (out.radii == 0).all() and out.n_pairs == 0
    grads = torch.autograd.grad(out.image.sum() + out.alpha.sum(), _args(scene))
    assert all(torch.equal(g, torch.zeros_like(g)) for g in grads)


def test_deterministic():
    cam = _camera()
    runs = []
    for _ in range(2):
        scene = _random_scene(cam, seed=7, dtype=torch.float32)
        out = rasterize(*_args(scene), cam)
        grads = torch.autograd.grad(out.image.sum() + out.depth.sum(), _args(scene))
        runs.append((out.image, out.alpha, out.depth, out.means2d, out.radii) + grads)
    for a, b in zip(*runs):
        assert torch.equal(a, b)


def test_no_grad_and_tensor_camera_give_the_same_render(random_case):
    cam, scene, out, _ = random_case
    as_t = lambda x: torch.tensor(np.asarray(x))  # noqa: E731
    tensor_cam = RasterCamera(K=as_t(cam.K), R_cam_world=as_t(cam.R_cam_world),
                              t_cam_world=as_t(cam.t_cam_world), width=24, height=20)
    with torch.no_grad():
        plain = rasterize(*_args(scene), tensor_cam, background=(0.1, 0.2, 0.3))
    assert not plain.image.requires_grad
    for name in ("image", "alpha", "depth", "means2d", "radii"):
        assert torch.equal(getattr(plain, name), getattr(out, name).detach()), name


def test_bad_inputs_raise_input_error():
    cam = _camera()
    scene = _random_scene(cam, n=12)
    args = _args(scene)
    with pytest.raises(InputError, match="quats"):
        rasterize(args[0], args[1][:, :3], *args[2:], cam)
    with pytest.raises(InputError, match="backend"):
        rasterize(*args, cam, backend="vulkan")
    with pytest.raises(InputError, match="RasterCamera.K"):
        RasterCamera(K=np.eye(2), R_cam_world=np.eye(3), t_cam_world=np.zeros(3), width=4, height=4)
    with pytest.raises(InputError, match="width"):
        RasterCamera(K=np.eye(3), R_cam_world=np.eye(3), t_cam_world=np.zeros(3), width=0, height=4)


def _numba_only(backend):
    if backend != "numba":
        pytest.skip("about the numba backend itself: once")


def test_numba_backend_refuses_tensors_off_the_cpu(backend):
    _numba_only(backend)
    cam = _camera()
    meta = [x.detach().to("meta") for x in _args(_random_scene(cam, n=12))]
    with pytest.raises(InputError, match='numba.*CPU tensors'):
        rasterize(*meta, cam, backend="numba")


def test_numba_backend_without_numba_names_the_extra(backend, monkeypatch):
    from vessel4d.reconstruct import jit

    _numba_only(backend)
    monkeypatch.setattr(jit, "njit", None)                     # as if numba did not import
    assert not jit.numba_available()
    cam = _camera()
    with pytest.raises(InputError, match=r'numba.*\.\[reconstruct\]'):
        rasterize(*_args(_random_scene(cam, n=12)), cam, backend="numba")


def test_numba_matches_torch_on_a_training_sized_float32_scene(backend):
    """Thousands of overlapping Gaussians in float32, as in training: the two CPU
    backends agree to float32 rounding in the render and every gradient."""
    _numba_only(backend)
    rng = np.random.default_rng(11)
    n, size = 3000, 64
    cam = RasterCamera(K=[[90.0, 0, 31.5], [0, 90.0, 31.5], [0, 0, 1]], R_cam_world=np.eye(3),
                       t_cam_world=np.zeros(3), width=size, height=size)
    scene = {"means": np.column_stack([rng.normal(0, 1.5, (n, 2)), rng.uniform(8, 12, n)]),
             "quats": rng.normal(size=(n, 4)), "scales": rng.uniform(0.02, 0.2, (n, 3)),
             "opacities": rng.uniform(0.05, 0.99, n), "colors": rng.uniform(0, 1, (n, 3))}
    renders, grads = [], []
    for name in ("torch", "numba"):
        x = {k: torch.tensor(v, dtype=torch.float32, requires_grad=True) for k, v in scene.items()}
        out = _rasterize(*_args(x), cam, backend=name)
        g = torch.Generator().manual_seed(0)
        w = [torch.rand(out.image.shape, generator=g), torch.rand(out.alpha.shape, generator=g)]
        grads.append(_grads(x, (out.image, out.alpha), w))
        renders.append(out)
    a, b = renders
    assert b.n_pairs > 100_000 and float(b.alpha.max()) > 0.999   # deep, saturated pixels
    assert abs(a.n_pairs - b.n_pairs) <= 1e-4 * a.n_pairs
    np.testing.assert_allclose(b.image.detach(), a.image.detach(), atol=2e-5)
    np.testing.assert_allclose(b.alpha.detach(), a.alpha.detach(), atol=2e-5)
    np.testing.assert_allclose(b.max_weight, a.max_weight, atol=2e-5)
    for name, x, y in zip(("means", "quats", "scales", "opacities", "colors"), *grads):
        scale = float(x.abs().max())
        assert scale > 0
        np.testing.assert_allclose(y, x, atol=2e-3 * scale, err_msg=name)


def test_camera_from_views_dict():
    views = {"K": np.stack([np.eye(3) * [[5], [6], [1]]] * 2), "R_cam_world": np.stack([np.eye(3)] * 2),
             "t_cam_world": np.array([[0, 0, 1.0], [0, 0, 2.0]]), "image_size": np.array([[8, 6], [10, 7]])}
    cam = RasterCamera.from_views(views, 1)
    assert (cam.width, cam.height) == (10, 7) and float(cam.t_cam_world[2]) == 2.0


# ----------------------------------------------------------------------------- gsplat
def test_gsplat_backend_without_gsplat_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "gsplat", None)   # makes `import gsplat` fail
    cam = _camera()
    with pytest.raises(InputError, match=r'pip install "\.\[gpu\]".*CUDA'):
        rasterize(*_args(_random_scene(cam, n=12)), cam, backend="gsplat")
    assert raster_gsplat.gsplat_available() is False


def _fake_gsplat(calls):
    """Stand-in for gsplat.rasterization with gsplat's conventions (pixel centres at
    j + 0.5, alpha clamp 0.999, stop at T <= 1e-4, outputs batched over cameras), built
    on the dense reference, so the wrapper's argument and output mapping can be tested
    without CUDA."""
    def rasterization(means, quats, scales, opacities, colors, *, viewmats, Ks, width, height,
                      near_plane, far_plane, eps2d, sh_degree, packed, rasterize_mode, render_mode,
                      backgrounds):
        calls.append(dict(viewmats=viewmats, Ks=Ks, width=width, height=height, near_plane=near_plane,
                          far_plane=far_plane, eps2d=eps2d, sh_degree=sh_degree, packed=packed,
                          rasterize_mode=rasterize_mode, render_mode=render_mode,
                          backgrounds=backgrounds, quat_norms=quats.norm(dim=-1)))
        ref = reference_render(means, quats, scales, opacities, colors, Ks[0], viewmats[0, :3, :3],
                               viewmats[0, :3, 3], width, height, background=backgrounds[0].tolist(),
                               alpha_max=0.999, pixel_offset=0.5, stop_inclusive=True)
        render = torch.cat([ref["image"], ref["depth"][..., None]], -1)[None].float()
        radii = torch.where(ref["visible"], 3, 0)[None, :, None].expand(1, -1, 2)
        meta = {"means2d": ref["means2d_batched"], "radii": radii, "isect_ids": torch.zeros(7),
                "tile_size": 16}
        return render, ref["alpha"][None, ..., None].float(), meta
    return types.SimpleNamespace(rasterization=rasterization, __version__="1.5.3")


def _install_fake_gsplat(monkeypatch, calls, *, version="1.5.3", extension=True):
    """Put the stand-in gsplat, of ``version``, and its CUDA extension module (``_C``
    None when ``extension`` is false, as gsplat leaves it without nvcc) in sys.modules."""
    fake = _fake_gsplat(calls)
    fake.__version__ = version
    monkeypatch.setitem(sys.modules, "gsplat", fake)
    monkeypatch.setitem(sys.modules, "gsplat.cuda._backend",
                        types.SimpleNamespace(_C=object() if extension else None))


def test_gsplat_wrapper_maps_arguments_and_outputs(monkeypatch):
    calls = []
    _install_fake_gsplat(monkeypatch, calls)
    monkeypatch.setattr(raster_gsplat, "_require_cuda", lambda means: None)
    cam = _camera()
    scene = _random_scene(cam, seed=11, dtype=torch.float32)
    with torch.no_grad():
        scene["opacities"].clamp_(max=0.98)             # below both alpha clamps
    out = rasterize(*_args(scene), cam, backend="gsplat", background=(0.1, 0.2, 0.3))
    (call,) = calls
    assert call["packed"] is False and call["rasterize_mode"] == "classic"
    assert call["render_mode"] == "RGB+ED" and call["sh_degree"] is None
    assert (call["width"], call["height"], call["near_plane"], call["eps2d"]) == (24, 20, NEAR, EPS2D)
    view = np.eye(4)
    view[:3, :3], view[:3, 3] = cam.R_cam_world, cam.t_cam_world
    np.testing.assert_allclose(call["viewmats"][0], view, atol=1e-6)
    K_shift = np.asarray(cam.K).copy()
    K_shift[:2, 2] += 0.5
    np.testing.assert_allclose(call["Ks"][0], K_shift, atol=1e-6)
    np.testing.assert_allclose(call["backgrounds"], [[0.1, 0.2, 0.3]], atol=1e-7)
    np.testing.assert_allclose(call["quat_norms"].detach(), 1.0, atol=1e-6)

    torch_out = rasterize(*_args(scene), cam, background=(0.1, 0.2, 0.3))
    assert out.image.shape == (20, 24, 3) and out.alpha.shape == (20, 24) and out.depth.shape == (20, 24)
    np.testing.assert_allclose(out.image.detach(), torch_out.image.detach(), atol=1e-5)
    np.testing.assert_allclose(out.alpha.detach(), torch_out.alpha.detach(), atol=1e-5)
    np.testing.assert_allclose(out.means2d.detach(), torch_out.means2d.detach()[:, :], atol=1e-4)
    assert out.radii.shape == (30,) and out.radii.dtype == torch.int32
    # (N, 2) per-axis radii of gsplat >= 1.5 become one radius; culled stay 0.
    assert set(out.radii.tolist()) <= {0, 3} and (out.radii > 0).sum() > 10
    assert not (out.radii > 0)[10:12].any() and out.n_pairs == 7 * 256
    # Screen-space gradient reaches the returned (N, 2) means2d through the hook.
    w = torch.rand(20, 24, 3, generator=torch.Generator().manual_seed(3))
    for o in (out, torch_out):
        o.means2d.retain_grad()
        (o.image * w).sum().backward()
    assert out.means2d.grad.abs().max() > 1e-3
    np.testing.assert_allclose(out.means2d.grad, torch_out.means2d.grad, rtol=1e-3, atol=1e-5)


def test_gsplat_rejects_unsupported_thresholds(monkeypatch):
    _install_fake_gsplat(monkeypatch, [])
    monkeypatch.setattr(raster_gsplat, "_require_cuda", lambda means: None)
    cam = _camera()
    scene = _random_scene(cam, n=12, dtype=torch.float32)
    with pytest.raises(InputError, match="transmittance_min"):
        rasterize(*_args(scene), cam, backend="gsplat", transmittance_min=1e-3)
    with pytest.raises(InputError, match="float32"):
        rasterize(*_args(_random_scene(cam, n=12)), cam, backend="gsplat")


@pytest.mark.parametrize("version, extension, message", [
    ("1.3.0", True, r'checked against gsplat>=1\.4,<1\.6 .* gsplat 1\.3\.0 is installed'),
    ("1.6.0", True, r"gsplat 1\.6\.0 is installed"),
    ("1.7.0rc1", True, r"gsplat 1\.7\.0rc1 is installed"),
    ("1.5.3+pt24cu124", False, r"gsplat 1\.5\.3\+pt24cu124 imports, but its CUDA extension "
                               r"is missing.*nvcc"),
])
def test_gsplat_of_another_version_or_without_its_extension_is_refused(monkeypatch, version,
                                                                      extension, message):
    _install_fake_gsplat(monkeypatch, [], version=version, extension=extension)
    monkeypatch.setattr(raster_gsplat, "_require_cuda", lambda means: None)
    cam = _camera()
    with pytest.raises(InputError, match=message):
        rasterize(*_args(_random_scene(cam, n=12, dtype=torch.float32)), cam, backend="gsplat")
    assert raster_gsplat.gsplat_available() is False
    assert re.search(message, raster_gsplat.gsplat_problem())


def test_gsplat_of_a_checked_version_with_its_extension_needs_only_cuda(monkeypatch):
    _install_fake_gsplat(monkeypatch, [], version="1.4.0")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert "sees no CUDA device" in raster_gsplat.gsplat_problem()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert raster_gsplat.gsplat_problem() is None and raster_gsplat.gsplat_available()


@pytest.mark.gpu
@pytest.mark.skipif(not raster_gsplat.gsplat_available(), reason="needs gsplat and CUDA")
def test_gsplat_matches_torch_backend_on_cuda():
    # Tolerance 5e-3: gsplat clamps alpha at 0.999 (opacities here stay below 0.99),
    # finds pixels through 16 px tiles from a 3-sigma radius (pixels between 3 and
    # 3.33 sigma, alpha < 0.012, can be missed), and uses CUDA's fast exp.
    cam = _camera(64, 48)
    scene = _random_scene(cam, n=300, seed=12, dtype=torch.float32)
    cuda = {k: v.detach().cuda().clamp(max=0.98) if k == "opacities" else v.detach().cuda()
            for k, v in scene.items()}
    args = [cuda[k].requires_grad_() for k in ("means", "quats", "scales", "opacities", "colors")]
    ours = rasterize(*args, cam, backend="torch")
    theirs = rasterize(*args, cam, backend="gsplat")
    assert (ours.image - theirs.image).abs().max() < 5e-3
    assert (ours.alpha - theirs.alpha).abs().max() < 5e-3
    vis = ours.radii > 0
    assert (ours.means2d[vis] - theirs.means2d[vis]).abs().max() < 1e-3
    g_ours = torch.autograd.grad(ours.image.sum(), args[4])[0]
    g_theirs = torch.autograd.grad(theirs.image.sum(), args[4])[0]
    assert (g_ours - g_theirs).abs().max() < 5e-2 * float(g_ours.abs().max())
