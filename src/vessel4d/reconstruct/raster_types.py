"""Types shared by the rasterizer and its backends: the camera, the output and the
compositing settings (one definition, so that :mod:`~vessel4d.reconstruct.raster` and the
backends :mod:`~vessel4d.reconstruct.raster_torch` / :mod:`~vessel4d.reconstruct.raster_gsplat`
import it without importing each other). Conventions: see :mod:`vessel4d.reconstruct.raster`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from vessel4d.errors import InputError


def _matrix(value: Any, shape: tuple[int, ...], field: str) -> Any:
    """Shape-checked copy-free view of a camera field (tensor kept as tensor)."""
    if isinstance(value, torch.Tensor):
        out = value
    else:
        out = np.asarray(value, dtype=np.float64)
    if tuple(out.shape) != shape:
        raise InputError(f"RasterCamera.{field}: expected shape {shape}, got {tuple(out.shape)}")
    finite = torch.isfinite(out).all().item() if isinstance(out, torch.Tensor) else np.isfinite(out).all()
    if not finite:
        raise InputError(f"RasterCamera.{field}: expected finite values")
    return out


@dataclass(frozen=True)
class RasterCamera:
    """One calibrated pinhole view (no distortion).

    Attributes
    ----------
    K : array_like or Tensor, shape (3, 3)
        Intrinsics in px (``fx, fy, cx, cy``; skew must be 0), pixel centres at
        integer coordinates (OpenCV).
    R_cam_world : array_like or Tensor, shape (3, 3)
        World -> camera rotation.
    t_cam_world : array_like or Tensor, shape (3,)
        World -> camera translation in mm.
    width, height : int
        Image size in px.

    Raises
    ------
    InputError
        On a wrong shape, non-finite value, non-positive size or focal length, or a
        non-zero skew.
    """

    K: Any
    R_cam_world: Any
    t_cam_world: Any
    width: int
    height: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _matrix(self.K, (3, 3), "K"))
        object.__setattr__(self, "R_cam_world", _matrix(self.R_cam_world, (3, 3), "R_cam_world"))
        object.__setattr__(self, "t_cam_world", _matrix(self.t_cam_world, (3,), "t_cam_world"))
        for field in ("width", "height"):
            value = getattr(self, field)
            if int(value) != value or int(value) <= 0:
                raise InputError(f"RasterCamera.{field}: expected a positive integer, got {value!r}")
            object.__setattr__(self, field, int(value))
        K = self.K.detach().cpu().numpy() if isinstance(self.K, torch.Tensor) else self.K
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError("RasterCamera.K: expected positive focal lengths, "
                             f"got fx={K[0, 0]}, fy={K[1, 1]}")
        if K[0, 1] != 0 or np.any(K[2] != (0.0, 0.0, 1.0)) or K[1, 0] != 0:
            raise InputError("RasterCamera.K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")

    @classmethod
    def from_views(cls, views: dict, view: int) -> "RasterCamera":
        """Camera ``view`` of a ``views`` artifact read with ``vessel4d.io.read_artifact``.

        Parameters
        ----------
        views : dict
            Needs ``K`` (V, 3, 3), ``R_cam_world`` (V, 3, 3), ``t_cam_world`` (V, 3) mm
            and ``image_size`` (V, 2) as ``(width, height)`` px.
        view : int
            0-based view index.
        """
        width, height = (int(v) for v in np.asarray(views["image_size"])[view])
        return cls(K=np.asarray(views["K"])[view], R_cam_world=np.asarray(views["R_cam_world"])[view],
                   t_cam_world=np.asarray(views["t_cam_world"])[view], width=width, height=height)

    def tensors(self, *, dtype: torch.dtype, device: torch.device | str | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(K, R_cam_world, t_cam_world)`` as tensors of ``dtype`` on ``device``."""
        return tuple(torch.as_tensor(x, dtype=dtype, device=device)
                     for x in (self.K, self.R_cam_world, self.t_cam_world))


@dataclass
class RenderOutput:
    """What a backend returns for one view.

    Attributes
    ----------
    image : Tensor, shape (H, W, 3)
        Composited colour, background added as ``(1 - alpha) * background``.
    alpha : Tensor, shape (H, W)
        Accumulated opacity, ``1 - T_final``.
    depth : Tensor, shape (H, W)
        Expected camera z in mm, ``sum_i w_i z_i / alpha`` (gsplat's ``"ED"``); 0 where
        nothing was composited.
    means2d : Tensor, shape (N, 2)
        Projected centres in px, part of the autograd graph: call
        ``means2d.retain_grad()`` before ``backward()`` to read the screen-space
        gradient used for densification. Values of culled Gaussians are not meaningful.
    radii : Tensor, shape (N,), int32
        Footprint radius in px (0 = culled / not visible).
    n_pairs : int
        Gaussian-pixel pairs with alpha >= ``alpha_min``, counted before the stopping
        rule drops the ones behind an opaque pixel (the work done), for benchmarks.
    max_weight : Tensor, shape (N,), float64, or None
        Each Gaussian's largest compositing weight ``alpha T`` over the image's pixels
        (0 where it reaches no pixel: culled, or hidden behind opaque ones); no
        gradient. None from backends that do not report it (gsplat).
    """

    image: torch.Tensor
    alpha: torch.Tensor
    depth: torch.Tensor
    means2d: torch.Tensor
    radii: torch.Tensor
    n_pairs: int
    max_weight: torch.Tensor | None = None


@dataclass(frozen=True)
class RasterSettings:
    """How Gaussians are splatted and composited (3DGS / gsplat semantics).

    Attributes
    ----------
    background : tuple of 3 float
        RGB added as ``(1 - alpha) * background``.
    eps2d : float
        px^2 added to the diagonal of every projected covariance (low-pass dilation of
        3DGS/gsplat; opacity is not compensated).
    near_mm : float
        Gaussians with camera z <= ``near_mm`` are culled.
    alpha_min : float
        Pairs with ``opacity * G < alpha_min`` are skipped (3DGS: 1/255).
    alpha_max : float
        Per-pair alpha clamp (3DGS: 0.99; gsplat hard-codes 0.999).
    transmittance_min : float
        A pixel stops before the Gaussian that would bring its transmittance below
        this (3DGS: 1e-4).

    Raises
    ------
    InputError
        Unless 0 < alpha_min < alpha_max < 1, 0 < transmittance_min < 1, eps2d >= 0,
        near_mm > 0 and three background values.
    """

    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    eps2d: float = 0.3
    near_mm: float = 1.0
    alpha_min: float = 1.0 / 255.0
    alpha_max: float = 0.99
    transmittance_min: float = 1e-4

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha_min < self.alpha_max < 1.0:
            raise InputError(f"rasterize: expected 0 < alpha_min < alpha_max < 1, got "
                             f"{self.alpha_min}, {self.alpha_max}")
        if not 0.0 < self.transmittance_min < 1.0 or self.eps2d < 0 or self.near_mm <= 0:
            raise InputError("rasterize: expected 0 < transmittance_min < 1, eps2d >= 0, "
                             "near_mm > 0")
        if len(tuple(self.background)) != 3:
            raise InputError(f"rasterize: background expected 3 values (RGB), got "
                             f"{self.background!r}")
        object.__setattr__(self, "background", tuple(float(c) for c in self.background))
