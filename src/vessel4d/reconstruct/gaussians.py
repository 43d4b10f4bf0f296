"""Canonical 3D Gaussians: the learnable parameters of a Gaussian-splatting scene.

Each Gaussian carries a centre (mm), per-axis log standard deviations (log mm), a rotation
quaternion (w, x, y, z; stored unnormalised, normalised on use), an opacity logit and
spherical-harmonic colour coefficients. The parameters are plain ``torch.nn.Parameter``
attributes so that the densification strategy can replace them (with a different number of
Gaussians) while keeping the optimiser consistent; see ``vessel4d.reconstruct.strategy``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from vessel4d.errors import InputError

#: Zeroth-order real spherical-harmonic constant, 1 / (2 sqrt(pi)).
SH_C0 = 0.28209479177387814
# Higher-order real SH constants (the standard real basis used by 3DGS; pure math).
_SH_C1 = 0.4886025119029199
_SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
          0.5462742152960396)
_SH_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
          -0.4570457994644658, 1.445305721320277, -0.5900435899266435)

#: Names of the per-Gaussian parameters, in the order the optimiser groups use.
PER_GAUSSIAN_PARAMETERS = ("means", "log_scales", "quats", "opacity_logits", "sh_dc", "sh_rest")

_STATE_VERSION = 1


def rgb_to_sh_dc(rgb: torch.Tensor) -> torch.Tensor:
    """Degree-0 SH coefficient whose colour is ``rgb`` (``rgb = 0.5 + SH_C0 * dc``)."""
    return (rgb - 0.5) / SH_C0


def inverse_sigmoid(p: torch.Tensor) -> torch.Tensor:
    """Logit, ``log(p / (1 - p))``."""
    return torch.log(p / (1.0 - p))


def quaternion_to_matrix(quats: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of unit quaternions.

    Parameters
    ----------
    quats : torch.Tensor
        (N, 4) quaternions (w, x, y, z); they are normalised here.

    Returns
    -------
    torch.Tensor
        (N, 3, 3) rotation matrices R such that a body-frame vector v maps to ``R @ v``.
    """
    q = torch.nn.functional.normalize(quats, dim=-1)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ),
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))


def evaluate_sh(sh_dc: torch.Tensor, sh_rest: torch.Tensor, directions: torch.Tensor,
                degree: int) -> torch.Tensor:
    """Evaluate real spherical harmonics up to ``degree`` (0..3) in unit ``directions``.

    Parameters
    ----------
    sh_dc : torch.Tensor
        (N, 3) degree-0 coefficients per colour channel.
    sh_rest : torch.Tensor
        (N, K, 3) higher coefficients, K = (max_degree + 1)**2 - 1 >= (degree + 1)**2 - 1.
    directions : torch.Tensor
        (N, 3) unit viewing directions (camera centre -> Gaussian), world frame.
    degree : int
        Highest band used.

    Returns
    -------
    torch.Tensor
        (N, 3) SH value (before the +0.5 offset).
    """
    result = SH_C0 * sh_dc
    if degree < 1:
        return result
    x, y, z = (directions[:, i:i + 1] for i in range(3))
    result = result - _SH_C1 * y * sh_rest[:, 0] + _SH_C1 * z * sh_rest[:, 1] \
        - _SH_C1 * x * sh_rest[:, 2]
    if degree < 2:
        return result
    xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
    result = (result + _SH_C2[0] * xy * sh_rest[:, 3] + _SH_C2[1] * yz * sh_rest[:, 4]
              + _SH_C2[2] * (2.0 * zz - xx - yy) * sh_rest[:, 5]
              + _SH_C2[3] * xz * sh_rest[:, 6] + _SH_C2[4] * (xx - yy) * sh_rest[:, 7])
    if degree < 3:
        return result
    return (result + _SH_C3[0] * y * (3 * xx - yy) * sh_rest[:, 8]
            + _SH_C3[1] * xy * z * sh_rest[:, 9]
            + _SH_C3[2] * y * (4 * zz - xx - yy) * sh_rest[:, 10]
            + _SH_C3[3] * z * (2 * zz - 3 * xx - 3 * yy) * sh_rest[:, 11]
            + _SH_C3[4] * x * (4 * zz - xx - yy) * sh_rest[:, 12]
            + _SH_C3[5] * z * (xx - yy) * sh_rest[:, 13]
            + _SH_C3[6] * x * (xx - 3 * yy) * sh_rest[:, 14])


def knn_scale(points_mm: np.ndarray, *, k: int = 3, min_distance_mm: float = 1e-4) -> np.ndarray:
    """Initial isotropic scale per point as in 3DGS: RMS distance to the ``k`` nearest neighbours.

    3DGS (``distCUDA2``) averages the *squared* distances to the 3 nearest neighbours and takes
    the square root; we do the same with scipy's cKDTree.

    Parameters
    ----------
    points_mm : numpy.ndarray
        (N, 3) positions, mm. N >= 2.
    k : int
        Number of neighbours.
    min_distance_mm : float
        Floor (mm) so that coincident points do not get a zero (log -inf) scale.

    Returns
    -------
    numpy.ndarray
        (N,) float64 scales, mm.
    """
    points = np.asarray(points_mm, dtype=np.float64)
    kk = min(k, len(points) - 1)
    dist, _ = cKDTree(points).query(points, k=kk + 1)
    dist = dist.reshape(len(points), -1)[:, 1:]  # drop the point itself
    return np.maximum(np.sqrt(np.mean(dist**2, axis=1)), min_distance_mm)


class GaussianModel(nn.Module):
    """N canonical 3D Gaussians (mm, OpenCV world frame).

    Parameters
    ----------
    n : int
        Number of Gaussians; all parameters are zero-initialised (quaternions identity). Use
        :meth:`from_points` to initialise from a point cloud.
    sh_degree : int
        Highest spherical-harmonic band (0..3). Default 0: our views of the silicone phantom
        are nearly Lambertian, and view-dependent colour only gives the optimiser a way to
        explain geometry errors with colour.

    Attributes
    ----------
    means : nn.Parameter
        (N, 3) centres, mm.
    log_scales : nn.Parameter
        (N, 3) log of the 1-sigma extents along the Gaussian's body axes (log mm).
    quats : nn.Parameter
        (N, 4) rotation quaternions (w, x, y, z), unnormalised.
    opacity_logits : nn.Parameter
        (N,) opacity before the sigmoid.
    sh_dc : nn.Parameter
        (N, 3) degree-0 SH coefficients (rgb = 0.5 + SH_C0 * sh_dc).
    sh_rest : nn.Parameter
        (N, (sh_degree + 1)**2 - 1, 3) higher SH coefficients (K = 0 for degree 0).
    active_sh_degree : int
        Bands currently used by :meth:`colors` (3DGS raises it during training).
    """

    def __init__(self, n: int = 0, *, sh_degree: int = 0) -> None:
        super().__init__()
        if not 0 <= int(sh_degree) <= 3:
            raise InputError(f"GaussianModel: field 'sh_degree' must be 0..3, got {sh_degree}")
        if int(n) < 0:
            raise InputError(f"GaussianModel: field 'n' must be >= 0, got {n}")
        self.sh_degree = int(sh_degree)
        self.active_sh_degree = self.sh_degree
        n = int(n)
        quats = torch.zeros(n, 4)
        quats[:, 0] = 1.0
        self.means = nn.Parameter(torch.zeros(n, 3))
        self.log_scales = nn.Parameter(torch.zeros(n, 3))
        self.quats = nn.Parameter(quats)
        self.opacity_logits = nn.Parameter(torch.zeros(n))
        self.sh_dc = nn.Parameter(torch.zeros(n, 3))
        self.sh_rest = nn.Parameter(torch.zeros(n, self.n_sh_rest, 3))

    # ----------------------------------------------------------------------------------
    @property
    def n_sh_rest(self) -> int:
        """Number of higher-order SH coefficients per channel, (degree + 1)**2 - 1."""
        return (self.sh_degree + 1) ** 2 - 1

    @property
    def num_gaussians(self) -> int:
        """Current number of Gaussians N."""
        return int(self.means.shape[0])

    def __len__(self) -> int:
        return self.num_gaussians

    def per_gaussian_parameters(self) -> dict[str, nn.Parameter]:
        """The per-Gaussian parameters by name (first dimension N), in a fixed order."""
        return {name: getattr(self, name) for name in PER_GAUSSIAN_PARAMETERS}

    def set_parameter(self, name: str, value: torch.Tensor) -> nn.Parameter:
        """Replace a per-Gaussian parameter by a new leaf ``nn.Parameter`` holding ``value``."""
        if name not in PER_GAUSSIAN_PARAMETERS:
            raise KeyError(name)
        param = nn.Parameter(value.detach().clone().contiguous(),
                             requires_grad=getattr(self, name).requires_grad)
        setattr(self, name, param)
        return param

    # ---------------------------------------------------------------- activations
    def scales(self) -> torch.Tensor:
        """(N, 3) 1-sigma extents, mm (``exp(log_scales)``)."""
        return torch.exp(self.log_scales)

    def opacities(self) -> torch.Tensor:
        """(N,) opacities in (0, 1) (``sigmoid(opacity_logits)``)."""
        return torch.sigmoid(self.opacity_logits)

    def normalized_quats(self) -> torch.Tensor:
        """(N, 4) unit quaternions (w, x, y, z)."""
        return torch.nn.functional.normalize(self.quats, dim=-1)

    def rotation_matrices(self) -> torch.Tensor:
        """(N, 3, 3) rotation matrices of the Gaussians' body axes."""
        return quaternion_to_matrix(self.quats)

    def covariances(self) -> torch.Tensor:
        """(N, 3, 3) world covariances ``R diag(s^2) R^T``, mm^2."""
        rot = self.rotation_matrices()
        rs = rot * self.scales()[:, None, :]
        return rs @ rs.transpose(1, 2)

    def colors(self, directions: torch.Tensor | None = None) -> torch.Tensor:
        """(N, 3) RGB colours in [0, inf) (clamped at 0 as 3DGS), usually within [0, 1].

        Parameters
        ----------
        directions : torch.Tensor, optional
            (N, 3) unit viewing directions (camera centre -> Gaussian). Needed only when
            ``active_sh_degree > 0``; without them only the view-independent DC term is used.
        """
        if directions is None or self.active_sh_degree == 0:
            value = SH_C0 * self.sh_dc
        else:
            value = evaluate_sh(self.sh_dc, self.sh_rest, directions, self.active_sh_degree)
        return torch.clamp_min(value + 0.5, 0.0)

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_points(cls, points_mm: np.ndarray | torch.Tensor, colors: np.ndarray | torch.Tensor
                    | None = None, *, init_scale: str | float = "knn", init_opacity: float = 0.1,
                    sh_degree: int = 0) -> "GaussianModel":
        """Gaussians centred on a point cloud, as 3DGS initialises from SfM points.

        Parameters
        ----------
        points_mm : array-like
            (N, 3) centres, mm (N >= 2 for ``init_scale="knn"``).
        colors : array-like, optional
            (N, 3) RGB in [0, 1]; default mid grey (0.5).
        init_scale : {"knn"} or float
            ``"knn"``: isotropic scale = RMS distance to the 3 nearest neighbours (3DGS).
            A float: the same isotropic 1-sigma scale (mm) for every Gaussian.
        init_opacity : float
            Initial opacity in (0, 1); 0.1 as 3DGS / 4DGS.
        sh_degree : int
            Highest SH band (higher coefficients start at 0).

        Returns
        -------
        GaussianModel
            Float32 parameters on the CPU; quaternions identity.
        """
        points = np.asarray(torch.as_tensor(points_mm).detach().cpu().numpy(), dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
            raise InputError("GaussianModel.from_points: field 'points_mm' must be a finite "
                             f"(N, 3) array in mm, got shape {points.shape}")
        n = len(points)
        if colors is None:
            rgb = np.full((n, 3), 0.5)
        else:
            rgb = np.asarray(torch.as_tensor(colors).detach().cpu().numpy(), dtype=np.float64)
            if rgb.shape != (n, 3):
                raise InputError("GaussianModel.from_points: field 'colors' must be (N, 3) RGB "
                                 f"in [0, 1] matching points_mm (N={n}), got {rgb.shape}")
        if not 0.0 < init_opacity < 1.0:
            raise InputError("GaussianModel.from_points: field 'init_opacity' must be in (0, 1),"
                             f" got {init_opacity}")
        if isinstance(init_scale, str):
            if init_scale != "knn":
                raise InputError("GaussianModel.from_points: field 'init_scale' must be 'knn' or"
                                 f" a positive number (mm), got {init_scale!r}")
            if n < 2:
                raise InputError("GaussianModel.from_points: init_scale='knn' needs at least 2 "
                                 f"points, got {n}")
            scale = knn_scale(points)
        else:
            if not float(init_scale) > 0.0:
                raise InputError("GaussianModel.from_points: field 'init_scale' must be > 0 mm,"
                                 f" got {init_scale}")
            scale = np.full(n, float(init_scale))
        model = cls(n, sh_degree=sh_degree)
        with torch.no_grad():
            model.means.copy_(torch.from_numpy(points))
            model.log_scales.copy_(torch.from_numpy(np.log(scale))[:, None].expand(n, 3))
            model.opacity_logits.fill_(math.log(init_opacity / (1.0 - init_opacity)))
            model.sh_dc.copy_(rgb_to_sh_dc(torch.from_numpy(rgb)))
        return model

    # ---------------------------------------------------------------- persistence
    def get_extra_state(self) -> dict[str, Any]:
        """Non-tensor state stored in ``state_dict()['_extra_state']``."""
        return {"version": _STATE_VERSION, "num_gaussians": self.num_gaussians,
                "sh_degree": self.sh_degree, "active_sh_degree": self.active_sh_degree}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        if state.get("version") != _STATE_VERSION:
            raise InputError("GaussianModel.load_state_dict: field '_extra_state.version' must"
                             f" be {_STATE_VERSION}, got {state.get('version')}")
        self.active_sh_degree = int(state["active_sh_degree"])

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Load a state saved by :meth:`state_dict`, resizing to its N and SH degree.

        The number of Gaussians changes during training (densification), so, unlike a plain
        ``nn.Module``, the parameters are replaced by new ones of the saved shapes first. Any
        optimiser built on the old parameters must be rebuilt afterwards (then its own
        ``load_state_dict`` restores the moments).
        """
        extra = state_dict.get("_extra_state")
        if extra is None:
            raise InputError("GaussianModel.load_state_dict: field '_extra_state' is missing; "
                             "expected a state saved by GaussianModel.state_dict()")
        self.sh_degree = int(extra["sh_degree"])
        for name in PER_GAUSSIAN_PARAMETERS:
            if name in state_dict:
                self.set_parameter(name, torch.empty_like(state_dict[name]))
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        if self.num_gaussians != int(extra["num_gaussians"]):
            raise InputError("GaussianModel.load_state_dict: field 'means' has "
                             f"{self.num_gaussians} rows, expected {extra['num_gaussians']}")
        return result

    @classmethod
    def from_state_dict(cls, state_dict) -> "GaussianModel":
        """A new model holding exactly the state saved by :meth:`state_dict`."""
        model = cls(0, sh_degree=int(state_dict["_extra_state"]["sh_degree"]))
        model.load_state_dict(state_dict)
        return model

    def extra_repr(self) -> str:
        return f"num_gaussians={self.num_gaussians}, sh_degree={self.sh_degree}"
