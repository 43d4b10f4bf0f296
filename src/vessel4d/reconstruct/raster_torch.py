"""Pure-PyTorch differentiable Gaussian rasterizer (CPU or any device, plain autograd).

Pipeline (one view):

1. **EWA projection** in the OpenCV convention: ``Sigma = R S S^T R^T`` in the world,
   ``Sigma_2d = J W Sigma W^T J^T + eps2d I`` with ``W = R_cam_world`` and ``J`` the
   Jacobian of ``(fx x/z + cx, fy y/z + cy)`` at the camera-space mean. As in gsplat,
   ``x/z`` and ``y/z`` inside ``J`` are clamped to 30 % of the half field of view
   beyond the image edges, so Gaussians far off-screen do not get huge footprints.
2. **Exact footprints**: alpha = ``opacity * exp(-d^T Sigma_2d^-1 d / 2) >= alpha_min``
   is the ellipse ``d^T Sigma_2d^-1 d <= 2 ln(opacity / alpha_min)``; every pixel of
   its axis-aligned bounding box (half-widths ``sqrt(r2 Sigma_xx)``,
   ``sqrt(r2 Sigma_yy)``) is enumerated as a (Gaussian, pixel) pair and pairs below
   ``alpha_min`` are dropped, so no pixel with alpha >= alpha_min is missed.
3. **Per-pixel front-to-back order**: Gaussians are ranked by the camera z of their
   centre; pairs are generated in rank order and stably sorted by pixel.
4. **Compositing in float64**: ``log T`` is a segmented cumulative sum of
   ``log(1 - alpha)`` per pixel; the 3DGS stopping rule (a pixel stops before the
   Gaussian that would bring ``T`` below ``transmittance_min``) keeps exactly the pairs
   whose inclusive ``log T >= log(transmittance_min)`` (a prefix of each pixel's list,
   as ``log T`` only decreases).

Memory: 60-110 bytes of saved autograd state per composited pair. Above
``max_pairs`` candidate pairs the image is split into bands of rows, each rendered
under activation checkpointing, so peak memory stays bounded at the cost of a
second forward pass in backward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch.utils.checkpoint import checkpoint

from vessel4d.reconstruct.raster_types import RasterCamera, RasterSettings, RenderOutput

__all__ = ["DEFAULT_MAX_PAIRS", "PreparedScene", "finish_render", "prepare_scene",
           "project_gaussians", "rasterize_torch"]

# ~0.2 kB of peak memory per candidate pair (~1.5 GB); beyond, row bands + checkpointing.
DEFAULT_MAX_PAIRS = 8_000_000

# Beyond-edge margin of the Jacobian clamp, as a fraction of the half field of view
# (gsplat persp_proj; 3DGS uses 1.3 x the half fov for a centred principal point).
_FOV_MARGIN = 0.3


def _quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """(N, 4) ``(w, x, y, z)`` -> (N, 3, 3) rotation matrices (quaternions normalised)."""
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(q.shape[:-1] + (3, 3))


def project_gaussians(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    camera: RasterCamera,
    *,
    eps2d: float = 0.3,
    near_mm: float = 1.0,
) -> dict[str, torch.Tensor]:
    """EWA projection of 3D Gaussians into one pinhole view.

    Parameters
    ----------
    means : Tensor, shape (N, 3)
        World mm.
    quats : Tensor, shape (N, 4)
        ``(w, x, y, z)``, normalised here.
    scales : Tensor, shape (N, 3)
        Linear 1-sigma extents in mm.
    camera : RasterCamera
    eps2d : float
        px^2 added to the diagonal of ``Sigma_2d`` (low-pass dilation).
    near_mm : float
        Camera z at or below which a Gaussian is invalid.

    Returns
    -------
    dict
        ``means2d`` (N, 2) px, ``cov2d`` (N, 3) as ``(a, b, c)`` of
        ``[[a, b], [b, c]]`` in px^2, ``conic`` (N, 3) the same for the inverse,
        ``depth`` (N,) camera z in mm, ``in_front`` (N,) bool ``z > near_mm``.
    """
    dtype, device = means.dtype, means.device
    K, R, t = camera.tensors(dtype=dtype, device=device)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    p_cam = means @ R.T + t
    z = p_cam[:, 2]
    in_front = z > near_mm
    # Culled entries get z = 1 so nothing downstream divides by ~0 (no NaN gradients).
    z_safe = torch.where(in_front, z, torch.ones_like(z))
    x_over_z = p_cam[:, 0] / z_safe
    y_over_z = p_cam[:, 1] / z_safe
    means2d = torch.stack([fx * x_over_z + cx, fy * y_over_z + cy], dim=-1)

    # Jacobian clamp: limits in normalised coordinates from the image edges at
    # u = -0.5 and u = W - 0.5 (pixel centres at integers).
    w, h = camera.width, camera.height
    half_fov_x, half_fov_y = 0.5 * w / fx, 0.5 * h / fy
    tx = torch.clamp(x_over_z, min=-((cx + 0.5) / fx + _FOV_MARGIN * half_fov_x),
                     max=(w - 0.5 - cx) / fx + _FOV_MARGIN * half_fov_x)
    ty = torch.clamp(y_over_z, min=-((cy + 0.5) / fy + _FOV_MARGIN * half_fov_y),
                     max=(h - 0.5 - cy) / fy + _FOV_MARGIN * half_fov_y)
    zero = torch.zeros_like(z)
    J = torch.stack([fx / z_safe, zero, -fx * tx / z_safe,
                     zero, fy / z_safe, -fy * ty / z_safe], dim=-1).reshape(-1, 2, 3)
    # Sigma_2d = (J W R S)(J W R S)^T: two 2x3 rows instead of full 3x3 products.
    A = (J @ R) @ (_quat_to_rotmat(quats) * scales[:, None, :])
    a = (A[:, 0] * A[:, 0]).sum(-1) + eps2d
    b = (A[:, 0] * A[:, 1]).sum(-1)
    c = (A[:, 1] * A[:, 1]).sum(-1) + eps2d
    det = (a * c - b * b).clamp_min(1e-12)
    return {
        "means2d": means2d,
        "cov2d": torch.stack([a, b, c], dim=-1),
        "conic": torch.stack([c / det, -b / det, a / det], dim=-1),
        "depth": z,
        "in_front": in_front,
    }


@torch.no_grad()
def _footprints(means2d, cov2d, opacities, in_front, width, height, alpha_min):
    """Integer pixel boxes of the alpha >= alpha_min ellipses and eigen radii.

    Returns ``visible`` (N,) bool, ``u0, v0, nu, nv`` (N,) int64 box origin and size
    (0 where invisible) and ``radii`` (N,) int32.
    """
    opacity = opacities.detach().to(torch.float64)
    r2 = 2.0 * torch.log(opacity.clamp_min(1e-300) / alpha_min)
    cov = cov2d.detach().to(torch.float64)
    a, b, c = cov.unbind(-1)
    mean = means2d.detach().to(torch.float64)
    ok = in_front & (r2 > 0) & torch.isfinite(mean).all(-1)
    r2 = torch.where(ok, r2, torch.zeros_like(r2))
    # A hair of slack so float rounding never drops a pixel on the ellipse boundary
    # (extra pixels are removed by the alpha test).
    hx = torch.sqrt(r2 * a) * (1 + 1e-6) + 1e-6
    hy = torch.sqrt(r2 * c) * (1 + 1e-6) + 1e-6
    u0 = torch.ceil(mean[:, 0] - hx).clamp(0, width)
    u1 = torch.floor(mean[:, 0] + hx).clamp(-1, width - 1)
    v0 = torch.ceil(mean[:, 1] - hy).clamp(0, height)
    v1 = torch.floor(mean[:, 1] + hy).clamp(-1, height - 1)
    nu = (u1 - u0 + 1).clamp_min(0)
    nv = (v1 - v0 + 1).clamp_min(0)
    visible = ok & (nu > 0) & (nv > 0)
    lam_max = 0.5 * (a + c) + torch.sqrt((0.25 * (a - c) ** 2 + b * b).clamp_min(0))
    radii = torch.where(visible, torch.ceil(torch.sqrt(r2 * lam_max)), torch.zeros_like(r2))
    zero = torch.zeros_like(nu)
    return (visible, u0.long(), v0.long(), torch.where(visible, nu, zero).long(),
            torch.where(visible, nv, zero).long(), radii.to(torch.int32))


@torch.no_grad()
def _row_bands(v0, nv, nu, height, max_pairs):
    """Split rows into bands holding at most ``max_pairs`` candidate pairs each."""
    per_row = torch.zeros(height + 1, dtype=torch.int64, device=v0.device)
    per_row.index_add_(0, v0, nu)
    per_row.index_add_(0, v0 + nv, -nu)
    per_row = torch.cumsum(per_row[:height], 0).cpu().tolist()
    bands, start, acc = [], 0, 0
    for row, count in enumerate(per_row):
        if acc and acc + count > max_pairs:
            bands.append((start, row))
            start, acc = row, 0
        acc += count
    bands.append((start, height))
    return bands


def _composite(features, u0, v0, nu, nv, row_lo, row_hi, width, alpha_min, alpha_max, log_t_min):
    """Composite rows ``[row_lo, row_hi)`` of the image.

    ``features`` (10, M) holds, for the visible Gaussians front to back, ``means2d``
    (2), ``conic`` (3), ``opacity``, ``rgb`` (3) and camera ``z``; ``u0, v0, nu, nv``
    are their pixel boxes. All selection (alpha threshold, per-pixel order, stopping
    rule) is decided without autograd; the differentiable part then recomputes alpha
    for the surviving pairs only, which keeps the autograd graph small.

    Returns colour (rows*W, 3) and weighted-depth (rows*W,) sums in ``features.dtype``,
    ``1 - T_final`` (rows*W,) in float64, and the number of pairs with alpha >=
    ``alpha_min``.
    """
    device = features.device
    fdt = features.dtype
    n_pix = (row_hi - row_lo) * width

    def take(values, index):
        return values.index_select(0, index)  # much faster than values[index] on CPU

    with torch.no_grad():
        # Clip each box to the band, then enumerate its pixels (rank-major order).
        bv0 = v0.clamp(min=row_lo)
        bnv = ((v0 + nv).clamp(max=row_hi) - bv0).clamp_min(0)
        counts = nu * bnv
        rank = torch.repeat_interleave(torch.arange(len(counts), device=device), counts)
        local = torch.arange(rank.numel(), device=device) - take(torch.cumsum(counts, 0) - counts, rank)
        row_len = take(nu, rank)
        row = torch.div(local, row_len, rounding_mode="floor")
        pu = take(u0, rank) + (local - row * row_len)
        pv = take(bv0, rank) + row
        # Pixel centres at integer coordinates; the threshold needs mean, conic, opacity.
        cols = features.detach()[:6].index_select(1, rank)
        alpha = cols[5] * _falloff(cols, pu.to(fdt), pv.to(fdt))[2]
        keep = torch.nonzero(alpha >= alpha_min).squeeze(1)
        n_kept = int(keep.numel())
        pix = take((pv - row_lo) * width + pu, keep).to(torch.int32)
        # Stable sort by pixel keeps the front-to-back order within each pixel.
        pix, perm = torch.sort(pix, stable=True)
        sel = take(keep, perm)
        log1m = torch.log1p(-take(alpha, sel).clamp(max=alpha_max).to(torch.float64))
        csum = torch.cumsum(log1m, 0)
        is_start = torch.ones(pix.shape, dtype=torch.bool, device=device)
        is_start[1:] = pix[1:] != pix[:-1]
        start_of = take(torch.nonzero(is_start).squeeze(1), torch.cumsum(is_start, 0) - 1)
        # 3DGS stop: a pair counts iff T after it is still >= transmittance_min.
        used = torch.nonzero(csum - take(csum - log1m, start_of) >= log_t_min).squeeze(1)
        sel = take(sel, used)
        pix = take(pix, used).long()
        rank = take(rank, sel)
        pu_f, pv_f = take(pu, sel).to(fdt), take(pv, sel).to(fdt)
        # Used pairs are a prefix of each pixel's list, so segments keep their starts.
        is_start = torch.ones(pix.shape, dtype=torch.bool, device=device)
        is_start[1:] = pix[1:] != pix[:-1]
        start_of = take(torch.nonzero(is_start).squeeze(1), torch.cumsum(is_start, 0) - 1)

    sums, alpha_pix, max_weight = _Composite.apply(features, rank, pix, start_of, pu_f, pv_f,
                                                   n_pix, alpha_max)
    return sums[:3].T, alpha_pix, sums[3], n_kept, max_weight


def _falloff(cols, pu, pv):
    """Offsets ``(dx, dy)`` of pixel centres ``(pu, pv)`` from the pairs' means and the
    Gaussian falloff ``exp(-q(d))`` with the conic quadratic ``q`` (rows 0-4 of ``cols``:
    means2d, conic)."""
    mx, my, ca, cb, cc = cols[:5]
    dx, dy = pu - mx, pv - my
    return dx, dy, torch.exp(-(0.5 * (ca * dx * dx + cc * dy * dy) + cb * dx * dy))


def _segment_totals(values, pix, n_pix):
    """Per-pixel sums of the per-pair ``values`` (P,), gathered back per pair."""
    return torch.zeros(n_pix, dtype=values.dtype, device=values.device).index_add(
        0, pix, values).index_select(0, pix)


class _Composite(torch.autograd.Function):
    """Front-to-back compositing of the selected (Gaussian, pixel) pairs with an analytic
    backward, so that autograd keeps no graph over the per-pair operations.

    Forward, per pair ``p`` of pixel ``k`` (pairs sorted by pixel, front to back):
    ``alpha_p = min(o exp(-q(d)), alpha_max)`` with the conic quadratic ``q``, the
    exclusive transmittance ``T_p = prod_{r<p} (1 - alpha_r)``, the weight
    ``w_p = alpha_p T_p``, ``sums_k = sum_p w_p values_p`` (RGB and z, input dtype) and
    ``alpha_k = 1 - prod_p (1 - alpha_p)`` (float64).

    Backward, with ``g_p = values_p . dL/dsums_k`` and ``S_p = sum_{r>p} g_r w_r``:
    ``dL/dalpha_p = g_p T_p - S_p / (1 - alpha_p) + dL/dalpha_k T_k / (1 - alpha_p)``,
    zero where the clamp is active, chained through ``o exp(-q)`` to the means, conic and
    opacity, and ``dL/dvalues_p = w_p dL/dsums_k``; per-pair gradients are summed back
    into ``features`` by the pair's Gaussian.
    """

    @staticmethod
    def forward(ctx, features, rank, pix, start_of, pu, pv, n_pix, alpha_max):
        fdt = features.dtype
        cols = features.index_select(1, rank)
        values = cols[6:]
        dx, dy, gauss = _falloff(cols, pu, pv)
        raw = cols[5] * gauss
        alpha = raw.clamp(max=alpha_max).to(torch.float64)
        log1m = torch.log1p(-alpha)
        csum_excl = torch.cumsum(log1m, 0) - log1m
        # Exclusive per-pixel log T: global prefix sum minus the prefix before the pixel.
        trans = torch.exp(csum_excl - csum_excl.index_select(0, start_of))
        weight = alpha * trans
        # Colour and depth sums in the input dtype (a handful of terms per pixel); the
        # transmittance and the final alpha stay float64.
        sums = torch.zeros((4, n_pix), dtype=fdt, device=features.device).index_add(
            1, pix, values * weight.to(fdt))
        log_t = torch.zeros(n_pix, dtype=torch.float64, device=features.device).index_add(
            0, pix, log1m)
        alpha_pix = 0.0 - torch.expm1(log_t)  # 0 - x: no -0.0
        max_weight = torch.zeros(features.shape[1], dtype=torch.float64,
                                 device=features.device).scatter_reduce(0, rank, weight, "amax")
        ctx.mark_non_differentiable(max_weight)
        ctx.save_for_backward(rank, pix, start_of, dx, dy, cols, gauss, raw, alpha, trans,
                              weight, log_t)
        ctx.alpha_max, ctx.n_features = alpha_max, features.shape[1]
        return sums, alpha_pix, max_weight

    @staticmethod
    def backward(ctx, grad_sums, grad_alpha_pix, grad_max_weight):
        (rank, pix, start_of, dx, dy, cols, gauss, raw, alpha, trans, weight,
         log_t) = ctx.saved_tensors
        fdt = cols.dtype
        n_pix = log_t.shape[0]
        values = cols[6:]
        g_pair = grad_sums.index_select(1, pix)                       # (4, P)
        grad_values = g_pair * weight.to(fdt)
        g = (values * g_pair).sum(0).to(torch.float64)               # dL/dw_p
        gw = g * weight
        # S_p: the g w of the pairs behind p in its pixel (segment total minus inclusive).
        csum = torch.cumsum(gw, 0)
        inclusive = csum - (csum - gw).index_select(0, start_of)
        behind = _segment_totals(gw, pix, n_pix) - inclusive
        one_minus = 1.0 - alpha
        d_alpha = g * trans - behind / one_minus
        if grad_alpha_pix is not None:
            t_final = torch.exp(log_t).index_select(0, pix)
            d_alpha = d_alpha + grad_alpha_pix.index_select(0, pix) * t_final / one_minus
        d_raw = torch.where(raw <= ctx.alpha_max, d_alpha, torch.zeros_like(d_alpha)).to(fdt)
        mx, my, ca, cb, cc, opacity = cols[:6]
        d_power = -d_raw * raw
        grad_cols = torch.empty_like(cols)
        grad_cols[0] = -d_power * (ca * dx + cb * dy)
        grad_cols[1] = -d_power * (cc * dy + cb * dx)
        grad_cols[2] = d_power * 0.5 * dx * dx
        grad_cols[3] = d_power * dx * dy
        grad_cols[4] = d_power * 0.5 * dy * dy
        grad_cols[5] = d_raw * gauss
        grad_cols[6:] = grad_values
        grad_features = torch.zeros((cols.shape[0], ctx.n_features), dtype=fdt,
                                    device=cols.device).index_add(1, rank, grad_cols)
        return grad_features, None, None, None, None, None, None, None


def rasterize_torch(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    opacities: torch.Tensor,
    colors: torch.Tensor,
    camera: RasterCamera,
    settings: RasterSettings = RasterSettings(),
    *,
    max_pairs: int = DEFAULT_MAX_PAIRS,
) -> RenderOutput:
    """Render with the pure-PyTorch backend (see :func:`vessel4d.reconstruct.raster.rasterize`).

    Parameters are those of :func:`~vessel4d.reconstruct.raster.rasterize`, plus

    max_pairs : int
        Candidate (Gaussian, pixel) pairs above which the image is rendered in row
        bands of at most ``max_pairs`` candidates each, under activation
        checkpointing (bounded memory; backward repeats each band's forward).

    Returns
    -------
    RenderOutput
        ``image`` and ``alpha`` in ``colors.dtype``, ``depth`` in ``means.dtype``.
    """
    scene = prepare_scene(means, quats, scales, opacities, colors, camera, settings)
    u0, v0, nu, nv = scene.boxes
    width, height = camera.width, camera.height
    log_t_min = math.log(settings.transmittance_min)
    with torch.no_grad():
        bands = _row_bands(v0, nv, nu, height, max_pairs) if int((nu * nv).sum()) > max_pairs \
            else [(0, height)]

    def band(lo, hi):
        def run(feats):
            return _composite(feats, u0, v0, nu, nv, lo, hi, width, settings.alpha_min,
                              settings.alpha_max, log_t_min)
        if len(bands) > 1 and torch.is_grad_enabled():
            return checkpoint(run, scene.features, use_reentrant=False)
        return run(scene.features)

    parts = [band(lo, hi) for lo, hi in bands]
    rgb, alpha, zsum = ((torch.cat([p[k] for p in parts]) if len(parts) > 1 else parts[0][k])
                        for k in range(3))
    n_pairs = sum(int(p[3]) for p in parts)
    # Per visible Gaussian (depth order) the largest weight over the bands.
    max_weight = torch.stack([p[4] for p in parts]).amax(0).detach() if len(scene.order) else None
    return finish_render(scene, rgb, alpha, zsum, n_pairs, max_weight, camera, settings)


@dataclass(frozen=True)
class PreparedScene:
    """One view's projected, culled and depth-ordered Gaussians (shared by the CPU backends).

    Attributes
    ----------
    features : Tensor, shape (10, M)
        Per visible Gaussian, front to back: ``means2d`` (2, px), ``conic`` (3, px^-2),
        ``opacity``, ``rgb`` (3) and camera ``z`` (mm); differentiable.
    boxes : tuple of 4 Tensor, shape (M,), int64
        ``u0, v0, nu, nv``: origin and size of each one's alpha >= alpha_min pixel box.
    order : Tensor, shape (M,), int64
        Input index of each visible Gaussian.
    means2d : Tensor, shape (N, 2)
        Projected centres of every input Gaussian (px).
    radii : Tensor, shape (N,), int32
        Footprint radii (px), 0 where culled.
    n_inputs : int
        N.
    out_dtype : torch.dtype
        The colours' dtype, that of the rendered image and alpha.
    """

    features: torch.Tensor
    boxes: tuple
    order: torch.Tensor
    means2d: torch.Tensor
    radii: torch.Tensor
    n_inputs: int
    out_dtype: torch.dtype


def prepare_scene(means, quats, scales, opacities, colors, camera: RasterCamera,
                  settings: RasterSettings) -> PreparedScene:
    """Project, cull and depth-order the Gaussians of one view (steps 1-3 of the module)."""
    width, height = camera.width, camera.height
    proj = project_gaussians(means, quats, scales, camera, eps2d=settings.eps2d,
                             near_mm=settings.near_mm)
    means2d = proj["means2d"]
    visible, u0, v0, nu, nv, radii = _footprints(
        means2d, proj["cov2d"], opacities, proj["in_front"], width, height, settings.alpha_min)
    with torch.no_grad():
        idx = torch.nonzero(visible).squeeze(1)
        order = idx[torch.argsort(proj["depth"].detach()[idx], stable=True)]
    features = torch.cat([means2d, proj["conic"], opacities[:, None], colors,
                          proj["depth"][:, None]], dim=1).index_select(0, order).T.contiguous()
    return PreparedScene(features, (u0[order], v0[order], nu[order], nv[order]), order,
                         means2d, radii, int(means.shape[0]), colors.dtype)


def finish_render(scene: PreparedScene, rgb, alpha, zsum, n_pairs: int, max_weight,
                  camera: RasterCamera, settings: RasterSettings) -> RenderOutput:
    """The RenderOutput of composited sums: ``rgb`` (H*W, 3) and ``zsum`` (H*W,) in the
    features' dtype, ``alpha`` (H*W,) float64 and ``max_weight`` (M,) per visible Gaussian
    in depth order (None when none is visible)."""
    width, height = camera.width, camera.height
    means2d = scene.means2d
    out_dtype = scene.out_dtype
    weights = torch.zeros(scene.n_inputs, dtype=torch.float64, device=means2d.device)
    if max_weight is not None:
        weights[scene.order] = max_weight
    bg = torch.as_tensor(settings.background, dtype=out_dtype, device=means2d.device)
    alpha_out = alpha.to(out_dtype)
    image = rgb.to(out_dtype) + (1.0 - alpha_out)[:, None] * bg
    depth = zsum.to(torch.float64) / alpha.clamp_min(1e-10)
    return RenderOutput(
        image=image.to(out_dtype).reshape(height, width, 3),
        alpha=alpha_out.reshape(height, width),
        depth=depth.to(means2d.dtype).reshape(height, width),
        means2d=means2d,
        radii=scene.radii,
        n_pairs=n_pairs,
        max_weight=weights,
    )
