"""Multi-resolution HexPlane feature field over (x, y, z, t), as in Wu et al. 4DGS (K-Planes).

Six learnable 2D feature planes per resolution level -- xy, xz, yz (spatial) and xt, yt, zt
(spatio-temporal) -- are sampled bilinearly at a Gaussian's normalised (x, y, z, t); the six
samples are multiplied elementwise and the levels are concatenated.

Storage layout. The plane over axes (a, b) is a tensor (1, C, R_b, R_a): grid_sample indexes
the last dimension with the first coordinate. For the spatio-temporal planes b = t, so the time
axis is dimension -2, the axis the time-smoothness regulariser differentiates along.

Coordinates. xyz is mapped by the axis-aligned bounding box to [-1, 1]; t in [0, 1] is mapped
to the FULL [-1, 1] of the time axis (the reference feeds t in [0, 1] unmapped and so uses
only the upper half of every time plane). ``align_corners=True``: -1 and +1 are the centres of
the first and last cells; out-of-box points clamp to the border (as the reference).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from vessel4d.errors import InputError

#: Plane axes in storage order: (first coordinate, second coordinate); 0..2 = x, y, z; 3 = t.
PLANE_AXES: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3))
PLANE_NAMES = ("xy", "xz", "yz", "xt", "yt", "zt")
SPATIAL_PLANES = (0, 1, 2)
TIME_PLANES = (3, 4, 5)


def sample_plane(plane: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """Bilinearly sample a feature plane at normalised coordinates.

    Parameters
    ----------
    plane : torch.Tensor
        (1, C, R_b, R_a) feature grid.
    coords : torch.Tensor
        (N, 2) coordinates (u_a, u_b) in [-1, 1]; -1 / +1 are the first / last cell centres.

    Returns
    -------
    torch.Tensor
        (N, C) interpolated features.
    """
    grid = coords.reshape(1, 1, -1, 2).to(plane.dtype)
    out = F.grid_sample(plane, grid, mode="bilinear", padding_mode="border", align_corners=True)
    return out[0, :, 0, :].transpose(0, 1)


def plane_total_variation(plane: torch.Tensor) -> torch.Tensor:
    """K-Planes total variation of a (1, C, R_b, R_a) plane: ``2 (mean dW_b^2 + mean dW_a^2)``."""
    d_b = plane[..., 1:, :] - plane[..., :-1, :]
    d_a = plane[..., :, 1:] - plane[..., :, :-1]
    return 2.0 * (d_b.square().mean() + d_a.square().mean())


def second_difference_smoothness(plane: torch.Tensor) -> torch.Tensor:
    """Mean squared second difference along dimension -2 of a (1, C, R_b, R_a) plane."""
    d1 = plane[..., 1:, :] - plane[..., :-1, :]
    d2 = d1[..., 1:, :] - d1[..., :-1, :]
    return d2.square().mean()


class HexPlaneField(nn.Module):
    """HexPlane feature field over an axis-aligned box (mm) and normalised time [0, 1].

    Parameters
    ----------
    bounds_min, bounds_max : sequence of 3 float
        Box corners, mm (world frame). Usually the extent of the initial Gaussians.
    resolution : sequence of 4 int
        Base resolution (x, y, z, t). Reference 4DGS (``kplanes_config``): (64, 64, 64, 25);
        the reference advises t ~ half the number of frames.
    multires : sequence of int
        Spatial resolution multipliers, one level each (time is not multiplied, as the
        reference's "multi-res only on spatial planes"). Reference D-NeRF config: (1, 2).
    feature_dim : int
        Features per plane and level (reference ``output_coordinate_dim`` = 32). The output has
        ``feature_dim * len(multires)`` features.
    init_range : (float, float)
        Uniform range for the spatial planes (reference 0.1 .. 0.5). Time planes start at 1,
        the multiplicative identity, so the field is time-independent at initialisation.
    cumulative_time : bool
        Store each time plane as increments along t (the plane is their cumulative sum;
        reference: False, the plane itself). A time cell no frame has reached yet then
        holds the value of the last one fitted instead of the identity, so with
        progressively opened frames (``time_ramp``) a new frame starts at the motion
        already found rather than at rest.
    kernel : {"torch", "numba"}
        How a level is sampled: six ``grid_sample`` calls (any device), or compiled CPU
        loops with the same values and gradients
        (:func:`vessel4d.reconstruct.hexplane_numba.sample_level`; several times faster on
        one core, where ``grid_sample``'s backward dominates a fine-stage iteration).
    """

    def __init__(self, bounds_min: Sequence[float], bounds_max: Sequence[float], *,
                 resolution: Sequence[int] = (64, 64, 64, 25), multires: Sequence[int] = (1, 2),
                 feature_dim: int = 32, init_range: tuple[float, float] = (0.1, 0.5),
                 cumulative_time: bool = False, kernel: str = "torch") -> None:
        super().__init__()
        if kernel not in ("torch", "numba"):
            raise InputError(f"HexPlaneField: field 'kernel' must be 'torch' or 'numba', got "
                             f"{kernel!r}")
        self.kernel = kernel
        lo = torch.as_tensor(bounds_min, dtype=torch.float32).reshape(-1)
        hi = torch.as_tensor(bounds_max, dtype=torch.float32).reshape(-1)
        if lo.numel() != 3 or hi.numel() != 3 or not bool(torch.all(hi > lo)):
            raise InputError("HexPlaneField: fields 'bounds_min'/'bounds_max' must be 3 values "
                             "(mm) with max > min on every axis, got "
                             f"{lo.tolist()} / {hi.tolist()}")
        resolution = tuple(int(r) for r in resolution)
        if len(resolution) != 4 or min(resolution) < 2:
            raise InputError("HexPlaneField: field 'resolution' must be 4 integers >= 2 "
                             f"(x, y, z, t), got {resolution}")
        multires = tuple(int(m) for m in multires)
        if not multires or min(multires) < 1:
            raise InputError("HexPlaneField: field 'multires' must be positive integers, "
                             f"got {multires}")
        self.register_buffer("bounds_min", lo)
        self.register_buffer("bounds_max", hi)
        self.resolution = resolution
        self.multires = multires
        self.feature_dim = int(feature_dim)
        self.cumulative_time = bool(cumulative_time)
        self.levels = nn.ModuleList()
        for mult in multires:
            res = [r * mult for r in resolution[:3]] + [resolution[3]]
            planes = nn.ParameterList()
            for a, b in PLANE_AXES:
                grid = torch.empty(1, self.feature_dim, res[b], res[a])
                if b == 3 and self.cumulative_time:
                    grid.zero_()
                    grid[:, :, 0] = 1.0     # increments summing to 1 at every t
                elif b == 3:
                    nn.init.ones_(grid)
                else:
                    nn.init.uniform_(grid, a=init_range[0], b=init_range[1])
                planes.append(nn.Parameter(grid))
            self.levels.append(planes)

    def plane(self, level: int, index: int) -> torch.Tensor:
        """Plane ``index`` (``PLANE_AXES`` order) of ``level`` as sampled: a time plane stored
        as increments is returned as their cumulative sum along t."""
        plane = self.levels[level][index]
        if self.cumulative_time and index in TIME_PLANES:
            return torch.cumsum(plane, dim=-2)
        return plane

    @property
    def output_dim(self) -> int:
        """Number of output features, ``feature_dim * len(multires)``."""
        return self.feature_dim * len(self.multires)

    def normalize(self, xyz: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
        """(N, 4) grid coordinates in [-1, 1] of positions (mm) and times in [0, 1]."""
        n = xyz.shape[0]
        u = (xyz - self.bounds_min) * (2.0 / (self.bounds_max - self.bounds_min)) - 1.0
        t = torch.as_tensor(t, dtype=xyz.dtype, device=xyz.device).reshape(-1, 1)
        t = t.expand(n, 1) if t.shape[0] == 1 else t
        if t.shape[0] != n:
            raise InputError(f"HexPlaneField: field 't' must be a scalar or have N={n} values, "
                             f"got {t.shape[0]}")
        return torch.cat((u, 2.0 * t - 1.0), dim=1)

    def forward(self, xyz: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
        """Features at positions ``xyz`` (N, 3) mm and times ``t`` (scalar or (N,) in [0, 1]).

        Returns
        -------
        torch.Tensor
            (N, feature_dim * len(multires)): per level the product of the six plane samples,
            levels concatenated in ``multires`` order.
        """
        coords = self.normalize(xyz, t)
        outputs = []
        for level in range(len(self.levels)):
            if self.kernel == "numba":
                from vessel4d.reconstruct.hexplane_numba import sample_level

                planes = [self.plane(level, index) for index in range(len(PLANE_AXES))]
                outputs.append(sample_level(planes, coords, PLANE_AXES))
                continue
            product = None
            for index, (a, b) in enumerate(PLANE_AXES):
                sample = sample_plane(self.plane(level, index), coords[:, (a, b)])
                product = sample if product is None else product * sample
            outputs.append(product)
        return torch.cat(outputs, dim=1)

    # ------------------------------------------------------------------ regularisers
    def plane_tv(self, *, form: str = "tv") -> torch.Tensor:
        """Smoothness of the spatial planes, summed over planes and levels.

        Parameters
        ----------
        form : {"tv", "reference"}
            ``"tv"``: K-Planes total variation (squared first differences along both axes,
            see :func:`plane_total_variation`); what Wu et al. describe. ``"reference"``: what
            the reference code's ``_plane_regulation`` actually computes: the time-smoothness
            formula (squared second differences along the plane's second axis) on xy, xz, yz.
        """
        if form == "tv":
            fn = plane_total_variation
        elif form == "reference":
            fn = second_difference_smoothness
        else:
            raise InputError("HexPlaneField.plane_tv: field 'form' must be 'tv' or "
                             f"'reference', got {form!r}")
        return sum(fn(planes[i]) for planes in self.levels for i in SPATIAL_PLANES)

    def time_smoothness(self) -> torch.Tensor:
        """Mean squared second difference along t of the xt, yt, zt planes, summed (all levels)."""
        return sum(second_difference_smoothness(self.plane(level, i))
                   for level in range(len(self.levels)) for i in TIME_PLANES)

    def l1_time_planes(self) -> torch.Tensor:
        """Mean |1 - w| of the xt, yt, zt planes (distance from the static identity), summed."""
        return sum((1.0 - self.plane(level, i)).abs().mean()
                   for level in range(len(self.levels)) for i in TIME_PLANES)

    def regularization(self, *, plane_tv_weight: float = 1e-4,
                       time_smoothness_weight: float = 1e-2, l1_time_planes_weight: float = 1e-4,
                       plane_tv_form: str = "tv") -> torch.Tensor:
        """Weighted sum of the three regularisers (weights: reference D-NeRF config)."""
        return (plane_tv_weight * self.plane_tv(form=plane_tv_form)
                + time_smoothness_weight * self.time_smoothness()
                + l1_time_planes_weight * self.l1_time_planes())

    def extra_repr(self) -> str:
        return (f"resolution={self.resolution}, multires={self.multires}, "
                f"feature_dim={self.feature_dim}, cumulative_time={self.cumulative_time}, "
                f"kernel={self.kernel!r}")
