"""Differentiable Gaussian rasterization: shared camera/output types and backend dispatch.

Three backends render the same 3D Gaussians through the same pinhole camera and return
the same :class:`RenderOutput`:

- ``"torch"`` (:mod:`vessel4d.reconstruct.raster_torch`): pure PyTorch, any device,
  plain autograd; the reference of the other two.
- ``"numba"`` (:mod:`vessel4d.reconstruct.raster_numba`): the torch backend's
  projection with its compositing and its backward as compiled loops; CPU only, the
  study's CPU path (``cpu-demo``).
- ``"gsplat"`` (:mod:`vessel4d.reconstruct.raster_gsplat`): ``gsplat.rasterization``
  on CUDA (extra ``vessel4d[gpu]``).

Conventions: world millimetres, OpenCV camera (x right, y down, z forward),
``p_cam = R_cam_world @ p_world + t_cam_world``, pixel centres at integer coordinates
(pixel ``(u, v)`` covers ``[u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]``). See
``docs/reconstruction_raster.md``.
"""

from __future__ import annotations

import dataclasses

import torch

from vessel4d.errors import InputError
from vessel4d.reconstruct.raster_types import RasterCamera, RasterSettings, RenderOutput

__all__ = ["BACKENDS", "RasterCamera", "RasterSettings", "RenderOutput", "rasterize"]

BACKENDS = ("torch", "numba", "gsplat")


def _check_inputs(means, quats, scales, opacities, colors) -> None:
    names = ("means", "quats", "scales", "opacities", "colors")
    tensors = (means, quats, scales, opacities, colors)
    for name, value in zip(names, tensors):
        if not isinstance(value, torch.Tensor):
            raise InputError(f"rasterize: {name} must be a torch.Tensor, got {type(value).__name__}")
    n = means.shape[0] if means.dim() == 2 else -1
    expected = {"means": (n, 3), "quats": (n, 4), "scales": (n, 3), "opacities": (n,), "colors": (n, 3)}
    for name, value in zip(names, tensors):
        if n < 0 or tuple(value.shape) != expected[name]:
            raise InputError(f"rasterize: {name} expected shape {expected[name] if n >= 0 else '(N, 3)'}, "
                             f"got {tuple(value.shape)}")
        if value.device != means.device:
            raise InputError(f"rasterize: {name} is on {value.device}, means on {means.device}")


def rasterize(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    opacities: torch.Tensor,
    colors: torch.Tensor,
    camera: RasterCamera,
    *,
    backend: str = "torch",
    settings: RasterSettings | None = None,
    **overrides,
) -> RenderOutput:
    """Render 3D Gaussians into one pinhole view, differentiably.

    Parameters
    ----------
    means : Tensor, shape (N, 3)
        Centres in world mm.
    quats : Tensor, shape (N, 4)
        Rotations as ``(w, x, y, z)`` quaternions, normalised here.
    scales : Tensor, shape (N, 3)
        Linear (activated) 1-sigma extents in mm along the rotated axes.
    opacities : Tensor, shape (N,)
        Activated opacities in (0, 1).
    colors : Tensor, shape (N, 3)
        Activated RGB in [0, 1].
    camera : RasterCamera
        The view.
    backend : {"torch", "numba", "gsplat"}
        ``"numba"`` needs CPU tensors, ``"gsplat"`` CUDA and ``pip install ".[gpu]"``.
    settings : RasterSettings, optional
        Splatting and compositing settings (default: ``RasterSettings()``).
    **overrides
        Fields of :class:`RasterSettings` replacing those of ``settings``
        (``background=(0.1, 0.2, 0.3)``).

    Returns
    -------
    RenderOutput
    """
    _check_inputs(means, quats, scales, opacities, colors)
    settings = dataclasses.replace(settings or RasterSettings(), **overrides)
    if backend == "torch":
        from vessel4d.reconstruct.raster_torch import rasterize_torch

        return rasterize_torch(means, quats, scales, opacities, colors, camera, settings)
    if backend == "numba":
        from vessel4d.reconstruct.raster_numba import rasterize_numba

        return rasterize_numba(means, quats, scales, opacities, colors, camera, settings)
    if backend == "gsplat":
        from vessel4d.reconstruct.raster_gsplat import rasterize_gsplat

        return rasterize_gsplat(means, quats, scales, opacities, colors, camera, settings)
    raise InputError(f"rasterize: backend expected one of {BACKENDS}, got {backend!r}")
