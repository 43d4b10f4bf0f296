"""Gaussian model, HexPlane field, deformation field, densification strategy and optimiser."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

# The imports below need torch, hence after the importorskip.
from vessel4d.errors import InputError  # noqa: E402
from vessel4d.reconstruct.deformation import DeformationConfig, DeformationField  # noqa: E402
from vessel4d.reconstruct.gaussians import (  # noqa: E402
    SH_C0,
    GaussianModel,
    evaluate_sh,
    knn_scale,
    quaternion_to_matrix,
)
from vessel4d.reconstruct.hexplane import (PLANE_AXES, TIME_PLANES, HexPlaneField,  # noqa: E402
                                           sample_plane)
from vessel4d.reconstruct.optim import (  # noqa: E402
    ExponentialDecay,
    OptimConfig,
    group_by_name,
    make_optimizer,
    make_optimizer_from_config,
    step_schedule,
)
from vessel4d.reconstruct.strategy import (  # noqa: E402
    DensificationStrategy,
    DensifyConfig,
    clone_gaussians,
    prune_gaussians,
    reset_opacity,
    split_gaussians,
)


def bilinear_by_hand(plane: np.ndarray, ua: float, ub: float) -> np.ndarray:
    """Independent align_corners=True bilinear interpolation of a (C, R_b, R_a) array."""
    _, rb, ra = plane.shape
    x = (ua + 1.0) / 2.0 * (ra - 1)
    y = (ub + 1.0) / 2.0 * (rb - 1)
    x0, y0 = min(int(math.floor(x)), ra - 2), min(int(math.floor(y)), rb - 2)
    fx, fy = x - x0, y - y0
    return (
        (1 - fx) * (1 - fy) * plane[:, y0, x0]
        + fx * (1 - fy) * plane[:, y0, x0 + 1]
        + (1 - fx) * fy * plane[:, y0 + 1, x0]
        + fx * fy * plane[:, y0 + 1, x0 + 1]
    )


def small_field(**kw) -> HexPlaneField:
    args = dict(resolution=(5, 6, 7, 4), multires=(1, 2), feature_dim=3)
    args.update(kw)
    return HexPlaneField([-10.0, -20.0, 0.0], [10.0, 20.0, 30.0], **args)


# ------------------------------------------------------------------------------- Gaussians
def test_from_points_knn_scale_colour_opacity():
    g = np.stack(np.meshgrid(*[np.arange(4) * 2.0] * 3, indexing="ij"), -1).reshape(-1, 3)
    rgb = np.random.default_rng(0).uniform(size=(len(g), 3))
    m = GaussianModel.from_points(g, rgb)
    # Interior points of a 2 mm lattice: the 3 nearest neighbours are all at 2 mm.
    interior = np.all((g > 0) & (g < 6), axis=1)
    np.testing.assert_allclose(m.scales().detach().numpy()[interior], 2.0, rtol=1e-6)
    # Corner point: neighbours at 2, 2, 2 too (three axis neighbours).
    np.testing.assert_allclose(
        knn_scale(np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 2.0]]))[0],
        math.sqrt((1 + 4 + 4) / 3),
    )
    np.testing.assert_allclose(m.colors().detach().numpy(), rgb, atol=1e-6)
    np.testing.assert_allclose(m.sh_dc.detach().numpy(), (rgb - 0.5) / SH_C0, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(m.opacities().detach().numpy(), 0.1, rtol=1e-6)
    np.testing.assert_array_equal(
        m.normalized_quats().detach().numpy(), np.tile([1.0, 0, 0, 0], (len(g), 1))
    )
    assert m.means.dtype == torch.float32
    fixed = GaussianModel.from_points(g, init_scale=0.7)
    np.testing.assert_allclose(fixed.scales().detach().numpy(), 0.7, rtol=1e-6)
    with pytest.raises(InputError, match="points_mm"):
        GaussianModel.from_points(np.zeros((5, 2)))
    with pytest.raises(InputError, match="colors"):
        GaussianModel.from_points(g, rgb[:3])


def test_sh_degree1_colour_and_covariance():
    m = GaussianModel(2, sh_degree=1)
    assert m.sh_rest.shape == (2, 3, 3)
    with torch.no_grad():
        m.sh_rest[:, 1] = 1.0  # the z-coefficient of band 1
        m.quats.copy_(torch.tensor([[math.cos(0.3), 0, 0, math.sin(0.3)]] * 2) * 3.0)
        m.log_scales.copy_(torch.log(torch.tensor([[1.0, 2.0, 3.0]] * 2)))
    dirs = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(
        m.colors(dirs).detach().numpy(),
        [[0.5 + 0.4886025119029199] * 3, [0.5 - 0.4886025119029199] * 3],
        atol=1e-6,
    )
    # Rotation by 0.6 rad about z; covariance = R diag(1, 4, 9) R^T.
    c, s = math.cos(0.6), math.sin(0.6)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(quaternion_to_matrix(m.quats)[0].detach().numpy(), rot, atol=1e-6)
    np.testing.assert_allclose(
        m.covariances()[0].detach().numpy(), rot @ np.diag([1, 4, 9.0]) @ rot.T, atol=1e-5
    )


def test_sh_basis_up_to_degree3_is_orthonormal_on_the_sphere():
    """Each coefficient alone must give a real SH basis function: int Y_i Y_j dOmega = delta_ij."""
    n = 10_000
    k = np.arange(n) + 0.5  # Fibonacci sphere: near-uniform quadrature points
    z = 1 - 2 * k / n
    phi = math.pi * (1 + 5**0.5) * k
    dirs = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], 1)
    dirs = torch.from_numpy(dirs).float()
    basis = []
    for j in range(16):
        dc, rest = torch.zeros(n, 3), torch.zeros(n, 15, 3)
        if j == 0:
            dc[:, 0] = 1.0
        else:
            rest[:, j - 1, 0] = 1.0
        basis.append(evaluate_sh(dc, rest, dirs, 3)[:, 0].double().numpy())
    gram = np.stack(basis) @ np.stack(basis).T * (4 * math.pi / n)
    np.testing.assert_allclose(gram, np.eye(16), atol=2e-3)


def test_state_dict_round_trip_exact_including_size_change():
    rng = np.random.default_rng(1)
    m = GaussianModel.from_points(rng.normal(size=(50, 3)), rng.uniform(size=(50, 3)), sh_degree=2)
    with torch.no_grad():
        m.sh_rest.normal_()
        m.quats.normal_()
    m.active_sh_degree = 1
    buf = io.BytesIO()
    torch.save(m.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)  # the project never unpickles
    restored = GaussianModel.from_state_dict(state)
    other = GaussianModel(7)  # wrong N and degree: resized by load_state_dict
    other.load_state_dict(state)
    for r in (restored, other):
        assert r.num_gaussians == 50 and r.sh_degree == 2 and r.active_sh_degree == 1
        for name, p in m.per_gaussian_parameters().items():
            assert torch.equal(getattr(r, name), p), name
            assert isinstance(getattr(r, name), torch.nn.Parameter)


# ------------------------------------------------------------------------------- HexPlane
def test_sample_plane_matches_hand_bilinear():
    rng = np.random.default_rng(2)
    plane = rng.normal(size=(3, 6, 5)).astype(np.float32)
    coords = np.array([[-1, -1], [1, 1], [0.3, -0.7], [-0.91, 0.55], [1.0, -0.2]], np.float32)
    got = sample_plane(torch.from_numpy(plane)[None], torch.from_numpy(coords)).numpy()
    want = np.stack([bilinear_by_hand(plane, *c) for c in coords])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    # Corners are exactly the corner cells (align_corners=True).
    np.testing.assert_allclose(got[0], plane[:, 0, 0], atol=1e-7)
    np.testing.assert_allclose(got[1], plane[:, -1, -1], atol=1e-7)


def test_field_is_product_of_planes_and_concatenates_levels():
    torch.manual_seed(0)
    field = small_field()
    with torch.no_grad():
        for planes in field.levels:
            for p in planes:
                p.uniform_(0.5, 1.5)
    xyz = torch.tensor([[-9.0, 15.0, 3.0], [2.5, -3.0, 29.0], [0.0, 0.0, 15.0]])
    t = torch.tensor([0.0, 0.37, 1.0])
    got = field(xyz, t).detach().numpy()
    lo, hi = np.array([-10.0, -20.0, 0.0]), np.array([10.0, 20.0, 30.0])
    u = np.concatenate([(xyz.numpy() - lo) / (hi - lo) * 2 - 1, 2 * t.numpy()[:, None] - 1], 1)
    assert got.shape == (3, 6)
    for i in range(3):
        want = []
        for planes in field.levels:
            prod = np.ones(3)
            for (a, b), p in zip(PLANE_AXES, planes):
                prod *= bilinear_by_hand(p.detach().numpy()[0], u[i, a], u[i, b])
            want.append(prod)
        np.testing.assert_allclose(got[i], np.concatenate(want), rtol=1e-5)
    # Level 2 doubles the spatial resolution only.
    assert tuple(field.levels[1][0].shape) == (1, 3, 12, 10)
    assert tuple(field.levels[1][3].shape) == (1, 3, 4, 10)


def test_initialisation_and_time_uses_full_grid():
    field = small_field(resolution=(4, 4, 4, 5), multires=(1,), feature_dim=2)
    spatial = torch.cat([field.levels[0][i].detach().flatten() for i in range(3)])
    assert float(spatial.min()) >= 0.1 and float(spatial.max()) <= 0.5
    for i in range(3, 6):
        assert torch.equal(field.levels[0][i], torch.ones_like(field.levels[0][i]))
    # Static at init: features do not depend on t.
    xyz = torch.tensor([[1.0, 2.0, 3.0]])
    torch.testing.assert_close(field(xyz, 0.0), field(xyz, 0.8), rtol=1e-6, atol=0)
    with torch.no_grad():
        for i in range(3):
            field.levels[0][i].fill_(1.0)
        # xt plane value = time-cell index + 1; the other time planes stay 1.
        field.levels[0][3].copy_(torch.arange(1.0, 6.0)[None, None, :, None].expand(1, 2, 5, 4))
    feats = [float(field(xyz, t)[0, 0].detach()) for t in (0.0, 0.25, 0.5, 1.0)]
    # t = 0 -> first cell, t = 1 -> last cell (the reference mapping t -> grid coordinate t would
    # give 3 and 5 for t = 0, 1: the middle and last cells).
    np.testing.assert_allclose(feats, [1.0, 2.0, 3.0, 5.0], rtol=1e-6)


def test_regularisers_zero_for_constant_and_match_formula():
    field = small_field(resolution=(5, 6, 7, 4), multires=(1, 2), feature_dim=2).requires_grad_(
        False
    )
    for planes in field.levels:
        for p in planes:
            p.fill_(0.3)
    assert float(field.plane_tv()) == 0.0 and float(field.time_smoothness()) == 0.0
    assert float(field.plane_tv(form="reference")) == 0.0
    np.testing.assert_allclose(float(field.l1_time_planes()), 0.7 * 6, rtol=1e-6)
    alpha, beta = 0.2, -0.05
    with torch.no_grad():
        for planes in field.levels:
            for i, p in enumerate(planes):
                rb, ra = p.shape[-2:]
                a = torch.arange(ra, dtype=torch.float32)[None, :]
                b = torch.arange(rb, dtype=torch.float32)[:, None]
                if i < 3:  # ramps: first differences alpha (along a) and beta (along b)
                    p.copy_((alpha * a + beta * b).expand(p.shape))
                else:  # quadratic in t: second difference 2 * 0.1 everywhere
                    p.copy_((1.0 + 0.1 * b**2 + 0.0 * a).expand(p.shape))
    n_spatial = 3 * 2
    np.testing.assert_allclose(
        float(field.plane_tv()), n_spatial * 2 * (alpha**2 + beta**2), rtol=1e-5
    )
    np.testing.assert_allclose(float(field.plane_tv(form="reference")), 0.0, atol=1e-10)
    with torch.no_grad():  # quadratic along the second axis: second difference 0.2
        for planes in field.levels:
            for i in range(3):
                b = torch.arange(planes[i].shape[-2], dtype=torch.float32)[:, None]
                planes[i].copy_((0.1 * b**2).expand(planes[i].shape))
    np.testing.assert_allclose(float(field.plane_tv(form="reference")), 6 * 0.2**2, rtol=1e-4)
    np.testing.assert_allclose(float(field.time_smoothness()), 6 * 0.2**2, rtol=1e-5)
    # |1 - w| = 0.1 b^2 averaged over b = 0..3 -> 0.1 * 14 / 4, for 6 time planes.
    np.testing.assert_allclose(float(field.l1_time_planes()), 6 * 0.1 * 14 / 4, rtol=1e-5)
    total = field.regularization(
        plane_tv_weight=2.0, time_smoothness_weight=3.0, l1_time_planes_weight=5.0
    )
    np.testing.assert_allclose(
        float(total),
        2 * float(field.plane_tv())
        + 3 * float(field.time_smoothness())
        + 5 * float(field.l1_time_planes()),
        rtol=1e-6,
    )


def test_cumulative_time_planes_hold_the_last_fitted_value():
    torch.manual_seed(0)
    plain = small_field(multires=(1,))
    torch.manual_seed(0)
    cumulative = small_field(multires=(1,), cumulative_time=True)
    xyz = torch.tensor([[1.0, 2.0, 3.0], [-5.0, 7.0, 20.0]])
    for t in (0.0, 0.45, 1.0):      # identical fields at initialisation
        torch.testing.assert_close(cumulative(xyz, t), plain(xyz, t))
    i = TIME_PLANES[0]
    with torch.no_grad():
        cumulative.levels[0][i][:, :, 1] += 0.5      # an increment at time cell 1 ...
    plane = cumulative.plane(0, i)
    # ... shows in cell 1 and every later cell (cumsum along t), not in cell 0.
    torch.testing.assert_close(plane[:, :, 0], torch.ones_like(plane[:, :, 0]))
    torch.testing.assert_close(plane[:, :, 1:], torch.full_like(plane[:, :, 1:], 1.5))
    # Mean of |1 - w| over that plane: 3 of its 4 time rows are 1.5; the others are 1.
    assert float(cumulative.l1_time_planes()) == pytest.approx(0.5 * 3 / 4, rel=1e-6)


@pytest.mark.parametrize("cumulative", [False, True])
def test_numba_kernel_equals_grid_sample_in_values_and_gradients(cumulative):
    """The compiled sampler against the six grid_sample calls it replaces: two levels,
    points outside the box (border clamp, zero coordinate gradient there) and inside,
    float64 to rounding; then torch's gradcheck on the compiled path alone."""
    pytest.importorskip("numba")
    torch.manual_seed(3)
    fields = {k: small_field(cumulative_time=cumulative, kernel=k).double()
              for k in ("torch", "numba")}
    with torch.no_grad():
        for planes in fields["torch"].levels:
            for p in planes:
                p.uniform_(0.3, 1.6)
    fields["numba"].load_state_dict(fields["torch"].state_dict())
    g = torch.Generator().manual_seed(4)
    xyz = torch.rand(60, 3, generator=g, dtype=torch.float64) * torch.tensor([30.0, 50.0, 40.0]) \
        - torch.tensor([15.0, 25.0, 5.0])
    assert ((xyz < torch.tensor([-10.0, -20.0, 0.0])) | (xyz > torch.tensor([10.0, 20.0, 30.0]))).any()
    t = torch.rand(60, generator=g, dtype=torch.float64)
    weights = torch.rand(60, 6, generator=g, dtype=torch.float64)
    results = {}
    for kernel, field in fields.items():
        x = xyz.clone().requires_grad_()
        out = field(x, t)
        grads = torch.autograd.grad((out * weights).sum(), [x] + list(field.parameters()))
        results[kernel] = (out.detach(),) + grads
    for a, b in zip(results["torch"], results["numba"]):
        assert float(a.abs().max()) > 0
        torch.testing.assert_close(b, a, rtol=1e-10, atol=1e-12)
    field = fields["numba"]
    x = xyz[:8].clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda p: field(p, 0.3), (x,), eps=1e-6, atol=1e-7)
    # A NaN point samples NaN in the loops (which never index outside a plane for it);
    # grid_sample's border clamp maps it to a finite position instead. Others unchanged.
    bad = xyz[:3].clone()
    bad[1, 0] = float("nan")
    with torch.no_grad():
        got, ref = fields["numba"](bad, 0.3), fields["torch"](bad, 0.3)
    assert torch.isnan(got).any(dim=1).tolist() == [False, True, False]
    torch.testing.assert_close(got[[0, 2]], ref[[0, 2]], rtol=1e-10, atol=1e-12)
    with pytest.raises(InputError, match="kernel"):
        small_field(kernel="opencl")


# ------------------------------------------------------------------------------- deformation
@pytest.mark.parametrize("depth", [0, 2])
def test_deformation_identity_at_init(depth):
    rng = np.random.default_rng(3)
    m = GaussianModel.from_points(rng.uniform(-9, 9, size=(40, 3)), rng.uniform(size=(40, 3)))
    with torch.no_grad():
        m.quats.normal_()
    d = DeformationField(
        small_field(), net_width=16, defor_depth=depth, deform_opacity=True, deform_color=True
    )
    for t in (0.0, 0.4, torch.linspace(0, 1, 40)):
        out = d(m.means, m.log_scales, m.quats, t, m.opacity_logits, m.sh_dc)
        assert len(out) == 5
        for a, b in zip(out, (m.means, m.log_scales, m.quats, m.opacity_logits, m.sh_dc)):
            assert torch.equal(a, b)
    assert len(d(m.means, m.log_scales, m.quats, 0.5)) == 3
    static = d(m.means, m.log_scales, m.quats, 0.5, static=True)
    assert all(a is b for a, b in zip(static, (m.means, m.log_scales, m.quats)))
    # The last layers receive gradient, so the field can leave the identity.
    out = d(m.means, m.log_scales, m.quats, 0.3)
    out[0].sum().backward()
    assert float(d.heads["position"][-1].weight.grad.abs().sum()) > 0


def test_displacement_scale_multiplies_only_the_position_delta():
    rng = np.random.default_rng(5)
    m = GaussianModel.from_points(rng.uniform(-9, 9, size=(30, 3)), rng.uniform(size=(30, 3)))
    torch.manual_seed(0)
    unit = DeformationField(small_field(), net_width=16)
    torch.manual_seed(0)
    scaled = DeformationField(small_field(), net_width=16, displacement_scale_mm=4.0)
    scaled.load_state_dict(unit.state_dict())
    with torch.no_grad():
        for d in (unit, scaled):
            for head in d.heads.values():      # leave the identity
                head[-1].weight.copy_(torch.linspace(-0.3, 0.3, head[-1].weight.numel())
                                      .reshape(head[-1].weight.shape))
        a = unit(m.means, m.log_scales, m.quats, 0.6)
        b = scaled(m.means, m.log_scales, m.quats, 0.6)
    delta = a[0] - m.means
    assert float(delta.abs().max()) > 1e-3
    # float32 positions up to 9 mm: the difference of sums carries ~1e-6 mm rounding.
    torch.testing.assert_close(b[0] - m.means, 4.0 * delta, rtol=1e-5, atol=2e-5)
    torch.testing.assert_close(b[1], a[1])
    torch.testing.assert_close(b[2], a[2])
    assert DeformationConfig(displacement_scale_mm=2.5).build(
        [-1.0] * 3, [1.0] * 3).displacement_scale_mm == 2.5
    from vessel4d.errors import InputError

    with pytest.raises(InputError, match="displacement_scale_mm"):
        DeformationField(small_field(), displacement_scale_mm=0.0)


@pytest.fixture
def one_thread():
    """Tiny matrices: intra-op threads only add overhead (and contend on a loaded 2-core box)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_reference_default_configuration_shapes_and_regularization():
    cfg = DeformationConfig()
    d = cfg.build([-30.0, -30.0, -10.0], [30.0, 30.0, 10.0])
    assert d.hexplane.output_dim == 64 and d.feature_mlp[0].in_features == 64
    assert [tuple(p.shape) for p in d.hexplane.levels[1]] == [(1, 32, 128, 128)] * 3 + [
        (1, 32, 25, 128)
    ] * 3
    n_grid = sum(3 * 32 * (64 * m) ** 2 + 3 * 32 * 25 * 64 * m for m in (1, 2))
    assert sum(p.numel() for p in d.grid_parameters()) == n_grid
    assert len(d.feature_mlp) == 1 and set(d.heads) == {"position", "scale", "rotation"}
    with torch.no_grad():
        reg = d.regularization(cfg)
        want = (
            1e-4 * d.hexplane.plane_tv()
            + 1e-2 * d.hexplane.time_smoothness()
            + 1e-4 * d.hexplane.l1_time_planes()
        )
    assert float(reg) == pytest.approx(float(want), rel=1e-6) and float(reg) > 0


def test_deformation_fits_known_translation(one_thread):
    """Points follow x + (3 mm * t, 0, 0); the learned field must reproduce it to < 0.05 mm."""
    torch.manual_seed(0)
    rng = np.random.default_rng(4)
    pts = torch.from_numpy(rng.uniform(-8, 8, size=(128, 3)).astype(np.float32))
    times = torch.linspace(0, 1, 11)
    field = HexPlaneField(
        [-10.0] * 3, [10.0] * 3, resolution=(8, 8, 8, 6), multires=(1,), feature_dim=8
    )
    d = DeformationField(field, net_width=32)
    m = GaussianModel.from_points(pts.repeat(len(times), 1).numpy(), init_scale=0.5)
    t = times.repeat_interleave(len(pts))
    target = m.means.detach() + torch.tensor([3.0, 0.0, 0.0]) * t[:, None]
    # Rates above the reference ones: 600 full-batch steps instead of thousands of views.
    opt = make_optimizer(
        m,
        d,
        scene_extent=20.0,
        lr_means_init=0.0,
        lr_means_final=0.0,
        lr_deformation_init=5e-4,
        lr_deformation_final=5e-5,
        deformation_lr_scales_with_extent=True,
        lr_grid_init=1e-2,
        lr_grid_final=1e-3,
        lr_max_steps=600,
    )
    for step in range(600):
        step_schedule(opt, step)
        moved = d(m.means, m.log_scales, m.quats, t)[0]
        loss = (moved - target).square().sum(1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        err = (d(m.means, m.log_scales, m.quats, t)[0] - target).norm(dim=1)
    print(f"max fit error {float(err.max()):.4f} mm")
    assert float(err.max()) < 0.05, float(err.max())
    # Canonical Gaussians had rate 0 and did not move.
    np.testing.assert_array_equal(m.means.detach().numpy()[:128], pts.numpy())


# ------------------------------------------------------------------------------- optimiser
def test_exponential_decay_closed_form():
    f = ExponentialDecay(1.6e-4, 1.6e-6, 20_000)
    assert f(0) == pytest.approx(1.6e-4, rel=1e-12)
    assert f(10_000) == pytest.approx(1.6e-5, rel=1e-12)  # geometric mean
    assert f(5_000) == pytest.approx(1.6e-4 * 0.01**0.25, rel=1e-12)
    assert f(20_000) == pytest.approx(1.6e-6, rel=1e-12) and f(30_000) == f(20_000)
    assert f(-1) == 0.0
    g = ExponentialDecay(1.0, 0.01, 100, lr_delay_steps=10, lr_delay_mult=0.1)
    assert g(0) == pytest.approx(0.1)
    assert g(5) == pytest.approx((0.1 + 0.9 * math.sin(math.pi / 4)) * 0.01**0.05)
    assert g(50) == pytest.approx(0.1)


def test_make_optimizer_groups_and_schedule():
    m = GaussianModel.from_points(np.random.default_rng(5).normal(size=(10, 3)))
    d = DeformationField(small_field(), net_width=8)
    opt = make_optimizer_from_config(m, d, OptimConfig(), scene_extent=50.0)
    names = [g["name"] for g in opt.param_groups]
    assert names == [
        "means",
        "log_scales",
        "quats",
        "opacity_logits",
        "sh_dc",
        "sh_rest",
        "deformation",
        "grid",
    ]
    assert group_by_name(opt, "means")["params"][0] is m.means
    n_mlp = sum(p.numel() for p in group_by_name(opt, "deformation")["params"])
    n_grid = sum(p.numel() for p in group_by_name(opt, "grid")["params"])
    assert n_mlp + n_grid == sum(p.numel() for p in d.parameters())
    rates = step_schedule(opt, 10_000)
    assert rates["means"] == pytest.approx(1.6e-5 * 50.0, rel=1e-9)
    # Halfway through the log-linear decay 7e-4 -> 7e-6: 7e-5, not scaled by the extent.
    assert rates["deformation"] == pytest.approx(7e-5, rel=1e-9)
    assert rates["grid"] == pytest.approx(1.6e-4, rel=1e-9)
    assert rates["opacity_logits"] == 0.05 and rates["log_scales"] == 0.005
    assert rates["quats"] == 0.001 and rates["sh_dc"] == 0.0025
    assert step_schedule(
        make_optimizer(m, d, scene_extent=50.0, grid_lr_scales_with_extent=True), 0
    )["grid"] == pytest.approx(1.6e-3 * 50)
    assert step_schedule(
        make_optimizer(m, d, scene_extent=50.0, deformation_lr_scales_with_extent=True), 0
    )["deformation"] == pytest.approx(7e-4 * 50)
    with pytest.raises(InputError, match="scene_extent"):
        make_optimizer(m, d, scene_extent=0.0)


# ------------------------------------------------------------------------------- strategy
def _adam_state(opt, param):
    return {k: v.clone() for k, v in opt.state[param].items()}


def test_structural_changes_keep_adam_consistent_with_hand_adam():
    torch.manual_seed(0)
    m = GaussianModel.from_points(np.random.default_rng(6).normal(size=(6, 3)), init_scale=0.3)
    lr = 0.01
    opt = torch.optim.Adam(
        [{"params": [p], "name": n} for n, p in m.per_gaussian_parameters().items()],
        lr=lr,
        eps=1e-15,
    )
    for _ in range(2):
        opt.zero_grad()
        loss = (
            (m.means**2).sum()
            + (m.log_scales * torch.arange(6.0)[:, None]).sum()
            + m.opacity_logits.pow(3).sum()
            + (m.quats * 0.1).sum()
            + m.sh_dc.sum()
            + m.sh_rest.sum()
        )
        loss.backward()
        opt.step()
    before = {n: _adam_state(opt, p) for n, p in m.per_gaussian_parameters().items()}
    values = {n: p.detach().clone() for n, p in m.per_gaussian_parameters().items()}
    remove = torch.tensor([False, True, False, False, True, False])
    prune_gaussians(m, opt, remove)
    keep = ~remove
    clone_mask = torch.tensor([True, False, True, False])
    clone_gaussians(m, opt, clone_mask)
    assert m.num_gaussians == 6
    for name, p in m.per_gaussian_parameters().items():
        assert opt.param_groups[[g["name"] for g in opt.param_groups].index(name)]["params"][0] is p
        st = opt.state[p]
        want_m = torch.cat(
            (before[name]["exp_avg"][keep], torch.zeros_like(before[name]["exp_avg"][:2]))
        )
        assert torch.equal(st["exp_avg"], want_m), name
        assert torch.equal(st["exp_avg_sq"][:4], before[name]["exp_avg_sq"][keep])
        assert float(st["exp_avg_sq"][4:].abs().sum()) == 0.0
        assert float(st["step"]) == 2.0
        kept = values[name][keep]
        assert torch.equal(p.detach(), torch.cat((kept, kept[clone_mask])))
    # One more step against a hand-written Adam using the carried / zero moments.
    g = torch.randn(6, 3)
    opt.zero_grad()
    (m.means * g).sum().backward()
    m_prev = opt.state[m.means]["exp_avg"].clone()
    v_prev = opt.state[m.means]["exp_avg_sq"].clone()
    x_prev = m.means.detach().clone()
    opt.step()
    b1, b2, t = 0.9, 0.999, 3
    m_new = b1 * m_prev + (1 - b1) * g
    v_new = b2 * v_prev + (1 - b2) * g**2
    x_new = x_prev - lr * (m_new / (1 - b1**t)) / ((v_new / (1 - b2**t)).sqrt() + 1e-15)
    np.testing.assert_allclose(m.means.detach().numpy(), x_new.numpy(), rtol=1e-5, atol=1e-6)
    # The untouched (zero-gradient) parameters with zero moments did not move.
    assert torch.equal(m.log_scales.detach()[4:], values["log_scales"][keep][clone_mask])


def test_split_children_scale_and_distribution():
    n = 4000
    m = GaussianModel(n)
    s = torch.tensor([0.5, 1.5, 3.0])
    q = torch.nn.functional.normalize(torch.tensor([0.8, 0.2, -0.4, 0.3]), dim=0)
    with torch.no_grad():
        m.means.copy_(torch.tensor([10.0, -4.0, 7.0]).expand(n, 3))
        m.log_scales.copy_(torch.log(s).expand(n, 3))
        m.quats.copy_(q.expand(n, 4))
        m.opacity_logits.fill_(0.7)
    cov = m.covariances()[0].detach().double().numpy()
    gen = torch.Generator().manual_seed(0)
    split_gaussians(m, None, torch.ones(n, dtype=torch.bool), generator=gen)
    assert m.num_gaussians == 2 * n
    np.testing.assert_allclose(
        m.scales().detach().numpy(), np.tile(s.numpy() / 1.6, (2 * n, 1)), rtol=1e-6
    )
    assert torch.equal(m.opacity_logits.detach(), torch.full((2 * n,), 0.7))
    x = m.means.detach().double().numpy()
    np.testing.assert_allclose(x.mean(0), [10.0, -4.0, 7.0], atol=4 * 3.0 / math.sqrt(2 * n))
    # Whitened by the parent covariance, the children's covariance is I (each entry has a
    # standard error <= sqrt(2 / n) ~ 0.016; 4 of those allowed).
    whiten = np.linalg.inv(np.linalg.cholesky(cov))
    np.testing.assert_allclose(
        whiten @ np.cov(x.T) @ whiten.T, np.eye(3), atol=4 * math.sqrt(2 / (2 * n))
    )
    d = x - [10.0, -4.0, 7.0]
    maha = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    assert abs(maha.mean() - 3.0) < 0.15  # chi-square with 3 dof


def _model_for_strategy():
    m = GaussianModel(10)
    with torch.no_grad():
        m.means.copy_(torch.arange(30.0).reshape(10, 3))
        small, large = math.log(0.2), math.log(2.0)  # extent 50 -> boundary 0.5 mm
        m.log_scales.copy_(
            torch.tensor([small, small, large, large] + [small] * 6)[:, None].expand(10, 3)
        )
        m.opacity_logits.fill_(2.0)
        m.opacity_logits[5] = -8.0  # opacity 3e-4 < 0.005: pruned
    return m


def test_strategy_clone_split_prune_counts_and_ndc_threshold():
    m = _model_for_strategy()
    opt = make_optimizer(m, None, scene_extent=50.0)
    strat = DensificationStrategy(DensifyConfig(densify_from=0, densify_interval=10))
    w, h = 200, 100
    grad = torch.zeros(10, 2)
    grad[:4, 0] = 3e-6  # NDC 3e-6 * 100 = 3e-4 >= 2e-4 (in pixels far below the threshold)
    grad[6, 0] = 1.9e-6  # NDC 1.9e-4: below
    grad[7, 1] = 3e-6  # NDC along v: 3e-6 * 50 = 1.5e-4: below (height scales v)
    grad[8, 1] = 5e-6  # 2.5e-4: above, small -> clone
    visible = torch.ones(10, dtype=torch.bool)
    for _ in range(3):
        strat.accumulate(grad, visible, w, h, radii=torch.full((10,), 4.0))
    np.testing.assert_allclose(
        strat.mean_gradient().numpy()[[0, 6, 7, 8]], [3e-4, 1.9e-4, 1.5e-4, 2.5e-4], rtol=1e-5
    )
    halved = DensificationStrategy()
    halved.accumulate(grad / 2, visible, w, h, loss_views=2)
    np.testing.assert_allclose(
        halved.mean_gradient().numpy(), strat.mean_gradient().numpy(), rtol=1e-6
    )
    assert strat.step(m, opt, 9, scene_extent=50.0)["num_gaussians"] == 10  # not a multiple of 10
    rep = strat.step(m, opt, 10, scene_extent=50.0)
    assert (rep["cloned"], rep["split"], rep["pruned"]) == (3, 2, 1)
    assert m.num_gaussians == 10 + 3 + 2 * 2 - 2 - 1
    means = m.means.detach().numpy()
    # Survivors in order: originals 0, 1, 4, 6, 7, 8, 9, clones of 0, 1, 8, then 4 split children.
    np.testing.assert_array_equal(
        means[:10], np.arange(30.0).reshape(10, 3)[[0, 1, 4, 6, 7, 8, 9, 0, 1, 8]]
    )
    np.testing.assert_allclose(m.scales().detach().numpy()[10:], 2.0 / 1.6, rtol=1e-6)
    assert float(strat.grad_accum.abs().sum()) == 0.0 and strat.grad_accum.shape == (14,)
    for name, p in m.per_gaussian_parameters().items():
        assert group_by_name(opt, name)["params"][0] is p


def test_resume_after_densification_restores_model_and_adam_exactly():
    m = _model_for_strategy()
    opt = make_optimizer(m, None, scene_extent=50.0)
    strat = DensificationStrategy(DensifyConfig(densify_from=0, densify_interval=2))
    for step in range(1, 5):
        opt.zero_grad()
        (
            m.means.square().sum()
            + m.log_scales.sum()
            + m.opacity_logits.sum()
            + m.quats.sum()
            + m.sh_dc.sum()
            + m.sh_rest.sum()
        ).backward()
        strat.accumulate(
            torch.full((m.num_gaussians, 2), 1e-5),
            torch.ones(m.num_gaussians, dtype=torch.bool),
            64,
            64,
        )
        opt.step()
        strat.step(m, opt, step, scene_extent=50.0)
    assert m.num_gaussians > 10
    buf = io.BytesIO()
    torch.save(
        {"model": m.state_dict(), "optim": opt.state_dict(), "strategy": strat.state_dict()}, buf
    )
    buf.seek(0)
    ckpt = torch.load(buf, weights_only=True)
    m2 = GaussianModel.from_state_dict(ckpt["model"])
    opt2 = make_optimizer(m2, None, scene_extent=50.0)
    opt2.load_state_dict(ckpt["optim"])
    strat2 = DensificationStrategy(strat.config)
    strat2.load_state_dict(ckpt["strategy"])
    for name, p in m.per_gaussian_parameters().items():
        p2 = getattr(m2, name)
        assert torch.equal(p, p2)
        for key in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(opt.state[p][key], opt2.state[p2][key]), (name, key)
    # Continuing both runs (with a split-heavy densification at step 6) gives identical models.
    for step in (5, 6):
        for mm, oo, ss in ((m, opt, strat), (m2, opt2, strat2)):
            oo.zero_grad()
            (mm.means.square().sum() + mm.log_scales.sum()).backward()
            ss.accumulate(
                torch.full((mm.num_gaussians, 2), 1e-5),
                torch.ones(mm.num_gaussians, dtype=torch.bool),
                64,
                64,
            )
            oo.step()
            rep = ss.step(mm, oo, step, scene_extent=50.0)
    assert rep["split"] > 0
    assert torch.equal(m.means, m2.means) and torch.equal(m.log_scales, m2.log_scales)


def test_opacity_reset_happens_on_schedule():
    m = GaussianModel(3)
    with torch.no_grad():
        m.opacity_logits.copy_(torch.logit(torch.tensor([0.5, 0.001, 0.02])))
    opt = make_optimizer(m, None, scene_extent=10.0)
    opt.zero_grad()
    m.opacity_logits.sum().backward()
    opt.step()
    expected = np.minimum(m.opacities().detach().numpy(), 0.01)
    assert expected[1] < 0.01
    strat = DensificationStrategy(
        DensifyConfig(densify_from=1000, densify_until=80, reset_interval=30)
    )
    resets = []
    for step in range(1, 101):
        strat.accumulate(torch.zeros(3, 2), torch.ones(3, dtype=torch.bool), 10, 10)
        if strat.step(m, opt, step, scene_extent=10.0)["reset"]:
            resets.append(step)
    # The gsplat 1.5.x predicate `step % 30 == 0 & step > 0` would give [] here.
    assert resets == [30, 60]
    np.testing.assert_allclose(m.opacities().detach().numpy(), expected, rtol=1e-5)
    assert float(opt.state[m.opacity_logits]["exp_avg"].abs().sum()) == 0.0
    reset_opacity(m, None, value=0.005)
    np.testing.assert_allclose(
        m.opacities().detach().numpy(), [0.005, expected[1], 0.005], rtol=1e-5
    )


def test_large_gaussians_pruned_after_first_reset_and_state_round_trip():
    m = _model_for_strategy()
    with torch.no_grad():
        m.log_scales[9] = math.log(6.0)  # > 0.1 * 50 mm
    cfg = DensifyConfig(densify_from=0, densify_interval=10, reset_interval=20, grad_threshold=1.0)
    strat = DensificationStrategy(cfg)
    radii = torch.full((10,), 4.0)
    radii[3] = 25.0  # > 20 px
    strat.accumulate(torch.zeros(10, 2), torch.ones(10, dtype=torch.bool), 10, 10, radii)
    assert (
        strat.step(m, None, 10, scene_extent=50.0)["pruned"] == 1
    )  # before the first reset: opacity only
    strat.accumulate(
        torch.zeros(9, 2), torch.ones(9, dtype=torch.bool), 10, 10, radii[torch.arange(10) != 5]
    )
    saved = {k: v.clone() for k, v in strat.state_dict().items()}
    other = DensificationStrategy(cfg)
    other.load_state_dict(saved)
    assert all(torch.equal(other.state_dict()[k], saved[k]) for k in saved)
    assert other.step(m, None, 30, scene_extent=50.0)["pruned"] == 2
    np.testing.assert_array_equal(m.means.detach().numpy()[:, 0], [0, 3, 6, 12, 18, 21, 24])


@pytest.mark.gpu
def test_model_and_strategy_on_cuda():
    if not torch.cuda.is_available():
        pytest.skip("needs CUDA")
    dev = torch.device("cuda")
    m = GaussianModel.from_points(np.random.default_rng(7).normal(size=(500, 3)) * 5).to(dev)
    d = DeformationField(small_field()).to(dev)
    opt = make_optimizer(m, d, scene_extent=20.0)
    out = d(m.means, m.log_scales, m.quats, 0.5)
    assert torch.equal(out[0], m.means)
    (out[0].sum() + d.hexplane.regularization()).backward()
    opt.step()
    strat = DensificationStrategy(DensifyConfig(densify_from=0, densify_interval=1))
    strat.accumulate(
        torch.full((500, 2), 1e-3, device=dev),
        torch.ones(500, dtype=torch.bool, device=dev),
        64,
        64,
    )
    rep = strat.step(m, opt, 1, scene_extent=20.0)
    assert rep["num_gaussians"] == 500 + rep["cloned"] + rep["split"] - rep["pruned"]
    assert m.means.device.type == "cuda"
