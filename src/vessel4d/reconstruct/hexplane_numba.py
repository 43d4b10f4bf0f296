"""Compiled CPU sampling of one HexPlane level: the six bilinear samples and their product.

:meth:`vessel4d.reconstruct.hexplane.HexPlaneField.forward` with ``kernel="numba"``: the
same values as six ``grid_sample`` calls (``bilinear``, ``border``, ``align_corners=True``)
multiplied together, with an analytic backward to the planes and the coordinates, as
loops compiled by Numba. On one CPU core ``grid_sample``'s backward dominates a
fine-stage iteration; these loops read each plane channel-last (contiguous channels)
and are sequential, so deterministic. CPU tensors only.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from vessel4d.errors import InputError
from vessel4d.reconstruct.jit import compiled, require_numba

__all__ = ["sample_level"]


@compiled
def _cell(u, size):
    """Grid position of a normalised coordinate: (lower cell, fraction, d position/du).

    A NaN coordinate gives cell 0 and a NaN fraction: a NaN sample (grid_sample's border
    clamp gives a finite one), never an index outside the plane (the loops do not
    bounds-check)."""
    x = (u + 1.0) * 0.5 * (size - 1)
    slope = 0.5 * (size - 1)
    if x != x:
        return 0, x, 0.0
    if x <= 0.0:
        x, slope = 0.0, 0.0
    elif x >= size - 1:
        x, slope = size - 1.0, 0.0
    x0 = min(int(math.floor(x)), size - 2)
    return x0, x - x0, slope


@compiled
def _forward_loops(planes, axes, coords, samples, out):
    """``samples[k, n, c]``: plane ``k`` (R_b, R_a, C) at point ``n``; ``out`` their product."""
    n_points, n_channels = out.shape
    for n in range(n_points):
        for c in range(n_channels):
            out[n, c] = 1.0
        for k in range(len(planes)):
            plane = planes[k]
            xa, fa, _ = _cell(coords[n, axes[k, 0]], plane.shape[1])
            xb, fb, _ = _cell(coords[n, axes[k, 1]], plane.shape[0])
            w00, w01 = (1.0 - fa) * (1.0 - fb), fa * (1.0 - fb)
            w10, w11 = (1.0 - fa) * fb, fa * fb
            for c in range(n_channels):
                s = (w00 * plane[xb, xa, c] + w01 * plane[xb, xa + 1, c]
                     + w10 * plane[xb + 1, xa, c] + w11 * plane[xb + 1, xa + 1, c])
                samples[k, n, c] = s
                out[n, c] *= s


@compiled
def _backward_loops(planes, axes, coords, samples, grad_out, grad_planes, grad_coords):
    """Gradients of ``sum(grad_out * out)`` into ``grad_planes`` (like ``planes``) and
    ``grad_coords`` (N, 4), both zeroed float64."""
    n_planes = len(planes)
    n_points, n_channels = grad_out.shape
    for n in range(n_points):
        for k in range(n_planes):
            plane, grad = planes[k], grad_planes[k]
            xa, fa, da = _cell(coords[n, axes[k, 0]], plane.shape[1])
            xb, fb, db = _cell(coords[n, axes[k, 1]], plane.shape[0])
            w00, w01 = (1.0 - fa) * (1.0 - fb), fa * (1.0 - fb)
            w10, w11 = (1.0 - fa) * fb, fa * fb
            g_a = 0.0
            g_b = 0.0
            for c in range(n_channels):
                others = grad_out[n, c]
                for j in range(n_planes):
                    if j != k:
                        others *= samples[j, n, c]
                grad[xb, xa, c] += others * w00
                grad[xb, xa + 1, c] += others * w01
                grad[xb + 1, xa, c] += others * w10
                grad[xb + 1, xa + 1, c] += others * w11
                p00, p01 = plane[xb, xa, c], plane[xb, xa + 1, c]
                p10, p11 = plane[xb + 1, xa, c], plane[xb + 1, xa + 1, c]
                g_a += others * ((1.0 - fb) * (p01 - p00) + fb * (p11 - p10))
                g_b += others * ((1.0 - fa) * (p10 - p00) + fa * (p11 - p01))
            grad_coords[n, axes[k, 0]] += g_a * da
            grad_coords[n, axes[k, 1]] += g_b * db


class _SampleLevel(torch.autograd.Function):
    @staticmethod
    def forward(ctx, coords, axes, *planes):
        # Channel-last copies: the loops run over contiguous channels.
        last = tuple(np.ascontiguousarray(p.detach()[0].permute(1, 2, 0).numpy(), np.float64)
                     for p in planes)
        xy = np.ascontiguousarray(coords.detach().numpy(), np.float64)
        n_channels = planes[0].shape[1]
        samples = np.empty((len(planes), xy.shape[0], n_channels))
        out = np.empty((xy.shape[0], n_channels))
        _forward_loops(last, axes, xy, samples, out)
        ctx.saved = (last, axes, xy, samples)
        ctx.dtypes = (coords.dtype, planes[0].dtype)
        return torch.from_numpy(out).to(planes[0].dtype)

    @staticmethod
    def backward(ctx, grad_out):
        last, axes, xy, samples = ctx.saved
        grad_planes = tuple(np.zeros_like(p) for p in last)
        grad_coords = np.zeros_like(xy)
        _backward_loops(last, axes, xy, samples,
                        np.ascontiguousarray(grad_out.detach().numpy(), np.float64),
                        grad_planes, grad_coords)
        coords_dtype, plane_dtype = ctx.dtypes
        return ((torch.from_numpy(grad_coords).to(coords_dtype), None)
                + tuple(torch.from_numpy(g).permute(2, 0, 1)[None].to(plane_dtype).contiguous()
                        for g in grad_planes))


def sample_level(planes, coords: torch.Tensor, plane_axes) -> torch.Tensor:
    """Product of the bilinear samples of one level's planes.

    Parameters
    ----------
    planes : sequence of torch.Tensor
        The level's planes, each (1, C, R_b, R_a) (storage layout of
        :class:`~vessel4d.reconstruct.hexplane.HexPlaneField`).
    coords : torch.Tensor
        (N, 4) normalised (x, y, z, t) in [-1, 1].
    plane_axes : sequence of (int, int)
        Per plane the coordinates along its last and its second-to-last dimension.

    Returns
    -------
    torch.Tensor
        (N, C): ``prod_k sample_plane(planes[k], coords[:, plane_axes[k]])``, in the
        planes' dtype.

    Raises
    ------
    InputError
        Without numba, or for tensors not on the CPU.
    """
    if coords.device.type != "cpu":
        raise InputError(f'the HexPlane kernel "numba" samples CPU tensors; coords are on '
                         f'{coords.device} (use kernel "torch" there)')
    require_numba('the HexPlane kernel "numba"', 'kernel "torch"')
    axes = np.asarray(plane_axes, dtype=np.int64)
    return _SampleLevel.apply(coords, axes, *planes)
