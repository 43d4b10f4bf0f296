"""Compiled CPU rasterizer: the torch backend's compositing as Numba loops.

Projection, culling and depth order are the torch backend's
(:func:`~vessel4d.reconstruct.raster_torch.prepare_scene`, differentiable through plain
autograd). What the torch backend does with whole-array operations over the
(Gaussian, pixel) pairs, it does with loops compiled by Numba (``vessel4d[reconstruct]``):

1. **Pairs**: every pixel of each visible Gaussian's box, front to back, with
   ``alpha = opacity * exp(-q(d)) >= alpha_min`` (float64), is kept.
2. **Per-pixel order** by a counting sort on the pixel index: stable, so each pixel's
   pairs stay front to back; O(pairs), where the torch backend sorts.
3. **Compositing**, one pixel at a time, front to back in float64, with the 3DGS stop
   (a pixel stops before the pair that would bring ``T`` below ``transmittance_min``) and
   the alpha clamp ``alpha_max``.
4. **Backward**: the same analytic gradient as the torch backend's ``_Composite``
   (``dL/dalpha_p = g_p T_p - S_p / (1 - alpha_p) + dL/dalpha_k T_k / (1 - alpha_p)``,
   ``S_p`` the ``g w`` of the pairs behind ``p``), accumulated per Gaussian in float64.

Single-threaded and sequential, so deterministic (same inputs, bit-identical outputs);
about 20 bytes of saved state per used pair, so no row bands are needed. CPU tensors
only. The first call in a process compiles the loops (a few seconds; cached on disk).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from vessel4d.errors import InputError
from vessel4d.reconstruct.jit import compiled, require_numba
from vessel4d.reconstruct.raster_types import RasterCamera, RasterSettings, RenderOutput

__all__ = ["rasterize_numba"]


@compiled
def _forward_loops(feats, u0, v0, nu, nv, width, n_pix, alpha_min, alpha_max, t_min):
    """Steps 1-3 (see the module)."""
    n = feats.shape[1]
    n_cand = 0
    for g in range(n):
        n_cand += nu[g] * nv[g]
    cand_pix = np.empty(n_cand, np.int32)
    cand_rank = np.empty(n_cand, np.int32)
    cand_raw = np.empty(n_cand, np.float64)
    count = np.zeros(n_pix + 1, np.int64)
    kept = 0
    for g in range(n):
        mx, my = float(feats[0, g]), float(feats[1, g])
        ca, cb, cc = float(feats[2, g]), float(feats[3, g]), float(feats[4, g])
        opacity = float(feats[5, g])
        for v in range(v0[g], v0[g] + nv[g]):
            dy = v - my
            for u in range(u0[g], u0[g] + nu[g]):
                dx = u - mx
                raw = opacity * math.exp(-(0.5 * (ca * dx * dx + cc * dy * dy) + cb * dx * dy))
                if raw >= alpha_min:
                    k = v * width + u
                    cand_pix[kept] = k
                    cand_rank[kept] = g
                    cand_raw[kept] = raw
                    count[k + 1] += 1
                    kept += 1
    # Counting sort by pixel; pairs are visited front to back, so the order is stable.
    start = np.cumsum(count)
    cursor = start[:-1].copy()
    rank = np.empty(kept, np.int32)
    raw_sorted = np.empty(kept, np.float64)
    for i in range(kept):
        k = cand_pix[i]
        pos = cursor[k]
        rank[pos] = cand_rank[i]
        raw_sorted[pos] = cand_raw[i]
        cursor[k] = pos + 1
    trans = np.empty(kept, np.float64)
    n_used = np.zeros(n_pix, np.int64)
    sums = np.zeros((4, n_pix), np.float64)
    t_final = np.ones(n_pix, np.float64)
    max_weight = np.zeros(n, np.float64)
    for k in range(n_pix):
        T = 1.0
        used = 0
        for p in range(start[k], start[k + 1]):
            a = min(raw_sorted[p], alpha_max)
            t_next = T * (1.0 - a)
            if t_next < t_min:
                break
            g = rank[p]
            w = a * T
            for c in range(4):
                sums[c, k] += w * feats[6 + c, g]
            if w > max_weight[g]:
                max_weight[g] = w
            trans[p] = T
            T = t_next
            used += 1
        n_used[k] = used
        t_final[k] = T
    return start, rank, raw_sorted, trans, n_used, sums, t_final, max_weight, kept


@compiled
def _backward_loops(feats, start, rank, raw_sorted, trans, n_used, t_final, grad_sums,
             grad_alpha, width, alpha_max):
    """Step 4 (see the module): the gradient (10, M) float64 of the features."""
    n_pix = n_used.shape[0]
    grad = np.zeros(feats.shape, np.float64)
    for k in range(n_pix):
        v, u = k // width, k % width
        first = start[k]
        behind = 0.0
        g_alpha = grad_alpha[k] * t_final[k]
        for p in range(first + n_used[k] - 1, first - 1, -1):
            g = rank[p]
            raw = raw_sorted[p]
            a = min(raw, alpha_max)
            T = trans[p]
            w = a * T
            g_w = 0.0
            for c in range(4):
                g_w += feats[6 + c, g] * grad_sums[c, k]
                grad[6 + c, g] += w * grad_sums[c, k]
            d_alpha = g_w * T - (behind - g_alpha) / (1.0 - a)
            behind += g_w * w
            if raw > alpha_max:
                continue
            mx, my = float(feats[0, g]), float(feats[1, g])
            ca, cb, cc = float(feats[2, g]), float(feats[3, g]), float(feats[4, g])
            dx, dy = u - mx, v - my
            gauss = math.exp(-(0.5 * (ca * dx * dx + cc * dy * dy) + cb * dx * dy))
            d_q = -d_alpha * raw                    # dL/dq, alpha = o exp(-q)
            grad[0, g] -= d_q * (ca * dx + cb * dy)
            grad[1, g] -= d_q * (cc * dy + cb * dx)
            grad[2, g] += d_q * 0.5 * dx * dx
            grad[3, g] += d_q * dx * dy
            grad[4, g] += d_q * 0.5 * dy * dy
            grad[5, g] += d_alpha * gauss
    return grad


class _CompositeNumba(torch.autograd.Function):
    """Steps 1-4 of the module on ``features`` (10, M), front to back (see
    :func:`~vessel4d.reconstruct.raster_torch.prepare_scene`)."""

    @staticmethod
    def forward(ctx, features, boxes, width, height, settings):
        feats = features.detach().numpy()
        u0, v0, nu, nv = (b.numpy() for b in boxes)
        (start, rank, raw, trans, n_used, sums, t_final, max_weight, kept) = _forward_loops(
            feats, u0, v0, nu, nv, width, width * height, settings.alpha_min,
            settings.alpha_max, settings.transmittance_min)
        # numpy arrays, not save_for_backward: nothing here is a leaf or modified in place.
        ctx.saved = (feats, start, rank, raw, trans, n_used, t_final, width, settings.alpha_max)
        ctx.dtype = features.dtype
        max_weight, kept = torch.from_numpy(max_weight), torch.tensor(int(kept))
        ctx.mark_non_differentiable(max_weight, kept)
        return (torch.from_numpy(sums).to(features.dtype), torch.from_numpy(1.0 - t_final),
                max_weight, kept)

    @staticmethod
    def backward(ctx, grad_sums, grad_alpha, grad_max_weight, grad_kept):
        feats, start, rank, raw, trans, n_used, t_final, width, alpha_max = ctx.saved
        n_pix = n_used.shape[0]
        g_sums = (np.zeros((4, n_pix)) if grad_sums is None
                  else grad_sums.detach().to(torch.float64).numpy())
        g_alpha = (np.zeros(n_pix) if grad_alpha is None
                   else grad_alpha.detach().to(torch.float64).numpy())
        grad = _backward_loops(feats, start, rank, raw, trans, n_used, t_final,
                               np.ascontiguousarray(g_sums), np.ascontiguousarray(g_alpha),
                               width, alpha_max)
        return torch.from_numpy(grad).to(ctx.dtype), None, None, None, None


def rasterize_numba(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    opacities: torch.Tensor,
    colors: torch.Tensor,
    camera: RasterCamera,
    settings: RasterSettings = RasterSettings(),
) -> RenderOutput:
    """Render with the compiled CPU backend (see :func:`vessel4d.reconstruct.raster.rasterize`).

    Parameters and returns are those of :func:`~vessel4d.reconstruct.raster.rasterize`.

    Raises
    ------
    InputError
        When numba is missing, or the tensors are not on the CPU.
    """
    from vessel4d.reconstruct.raster_torch import finish_render, prepare_scene

    if means.device.type != "cpu":
        raise InputError(f'backend="numba" renders CPU tensors; means are on {means.device} '
                         f'(use backend="torch" or "gsplat" there)')
    require_numba('backend="numba"', 'backend="torch"')
    scene = prepare_scene(means, quats, scales, opacities, colors, camera, settings)
    sums, alpha, max_weight, kept = _CompositeNumba.apply(
        scene.features, scene.boxes, camera.width, camera.height, settings)
    return finish_render(scene, sums[:3].T, alpha, sums[3], int(kept),
                         max_weight if len(scene.order) else None, camera, settings)
