"""Deformation field of Wu et al. 4DGS: HexPlane features -> small MLP -> per-Gaussian deltas.

For a canonical Gaussian (centre x, log-scales s, quaternion q) at time t in [0, 1]:

    h = MLP(HexPlane(x, t));   x_t = x + D_x(h) + T(t);   s_t = s + D_s(h);   q_t = q + D_q(h)

(optionally opacity logit and SH-DC colour deltas). ``T(t)`` is an optional fixed rigid
translation of the whole object, piecewise linear in time through per-frame values
estimated before training (:mod:`vessel4d.reconstruct.registration`; not in the
reference, 0 unless set). Each head is ReLU-Linear-ReLU-Linear as
the reference. Unlike the reference (Xavier initialisation everywhere), the last Linear of each
head is zero-initialised, so the field is exactly the identity at initialisation and the fine
stage starts from the coarse (static) solution.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from vessel4d.errors import InputError
from vessel4d.reconstruct.hexplane import HexPlaneField


@dataclass(frozen=True)
class DeformationConfig:
    """HexPlane + MLP settings and regulariser weights (reference 4DGS D-NeRF defaults).

    See :class:`~vessel4d.reconstruct.hexplane.HexPlaneField` and :class:`DeformationField`
    for the meaning of each field; the weights multiply the terms of
    :meth:`HexPlaneField.regularization` in the fine stage.
    """

    resolution: tuple[int, int, int, int] = (64, 64, 64, 25)
    multires: tuple[int, ...] = (1, 2)
    feature_dim: int = 32
    net_width: int = 64
    defor_depth: int = 0
    deform_opacity: bool = False
    deform_color: bool = False
    displacement_scale_mm: float = 1.0
    cumulative_time: bool = False
    plane_tv_weight: float = 1e-4
    time_smoothness_weight: float = 1e-2
    l1_time_planes_weight: float = 1e-4
    plane_tv_form: str = "tv"
    kernel: str = "torch"

    def build(self, bounds_min: Sequence[float], bounds_max: Sequence[float]) -> "DeformationField":
        """A fresh (identity) :class:`DeformationField` over the box bounds_min..bounds_max (mm)."""
        field = HexPlaneField(bounds_min, bounds_max, resolution=self.resolution,
                              multires=self.multires, feature_dim=self.feature_dim,
                              cumulative_time=self.cumulative_time, kernel=self.kernel)
        return DeformationField(field, net_width=self.net_width, defor_depth=self.defor_depth,
                                deform_opacity=self.deform_opacity, deform_color=self.deform_color,
                                displacement_scale_mm=self.displacement_scale_mm)


def _head(width: int, out_dim: int) -> nn.Sequential:
    head = nn.Sequential(nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, out_dim))
    nn.init.zeros_(head[-1].weight)
    nn.init.zeros_(head[-1].bias)
    return head


class DeformationField(nn.Module):
    """HexPlane + MLP deformation of canonical Gaussians over normalised time.

    Parameters
    ----------
    hexplane : HexPlaneField
        The spatio-temporal feature field (its parameters form the optimiser's "grid" group).
    net_width : int
        Hidden width W (reference 64).
    defor_depth : int
        Depth of the feature MLP with the reference's meaning: one Linear(features, W) followed
        by ``defor_depth - 1`` (ReLU, Linear(W, W)) pairs, so 0 and 1 both mean a single Linear.
        Reference D-NeRF config: 0.
    deform_position, deform_scale, deform_rotation : bool
        Which deltas to apply (reference: all three; ``no_dx``/``no_ds``/``no_dr`` False).
    deform_opacity : bool
        Also add a delta to the opacity logit (reference ``no_do=True``: off).
    deform_color : bool
        Also add a delta to the SH-DC coefficients (reference ``no_dshs=True``: off).
    displacement_scale_mm : float
        Length (mm) one unit of the position head's output stands for (reference: 1, the
        scene unit). Adam moves each weight by about its learning rate per step, so the
        displacement the head can reach in a short schedule is proportional to this:
        with 1 mm, 1200 steps recovered the 3-5 mm pulls but only ~3 of the 14 mm bulk
        translation (measured).
    """

    def __init__(self, hexplane: HexPlaneField, *, net_width: int = 64, defor_depth: int = 0,
                 deform_position: bool = True, deform_scale: bool = True,
                 deform_rotation: bool = True, deform_opacity: bool = False,
                 deform_color: bool = False, displacement_scale_mm: float = 1.0) -> None:
        super().__init__()
        if not displacement_scale_mm > 0:
            raise InputError(f"DeformationField: displacement_scale_mm must be > 0, got "
                             f"{displacement_scale_mm}")
        self.displacement_scale_mm = float(displacement_scale_mm)
        self.hexplane = hexplane
        self.net_width = int(net_width)
        self.defor_depth = int(defor_depth)
        layers: list[nn.Module] = [nn.Linear(hexplane.output_dim, self.net_width)]
        for _ in range(self.defor_depth - 1):
            layers += [nn.ReLU(), nn.Linear(self.net_width, self.net_width)]
        self.feature_mlp = nn.Sequential(*layers)
        for module in self.feature_mlp:
            if isinstance(module, nn.Linear):
                nn.init.xavier_uniform_(module.weight)
        self.flags = {"position": bool(deform_position), "scale": bool(deform_scale),
                      "rotation": bool(deform_rotation), "opacity": bool(deform_opacity),
                      "color": bool(deform_color)}
        dims = {"position": 3, "scale": 3, "rotation": 4, "opacity": 1, "color": 3}
        self.heads = nn.ModuleDict({key: _head(self.net_width, dims[key])
                                    for key, on in self.flags.items() if on})
        for head in self.heads.values():
            nn.init.xavier_uniform_(head[1].weight)
        # Buffers (saved in checkpoints, not optimised); empty: no global translation.
        self.register_buffer("global_times", torch.zeros(0))
        self.register_buffer("global_translation_mm", torch.zeros(0, 3))

    def set_global_translation(self, times, translations_mm) -> None:
        """Add the rigid translation ``T(t)`` to every position (see the module docstring).

        Parameters
        ----------
        times : array_like, shape (K,)
            Increasing normalised times of the knots (K >= 2).
        translations_mm : array_like, shape (K, 3)
            ``T`` at each knot (mm); linear in between, constant outside.
        """
        times = torch.as_tensor(np.asarray(times, dtype=np.float32))
        translations = torch.as_tensor(np.asarray(translations_mm, dtype=np.float32))
        if (times.ndim != 1 or len(times) < 2 or translations.shape != (len(times), 3)
                or not bool(torch.all(times[1:] > times[:-1]))):
            raise InputError(f"global translation: expected K >= 2 increasing times and (K, 3) "
                             f"translations, got {tuple(times.shape)} and "
                             f"{tuple(translations.shape)}")
        device = self.global_times.device
        self.global_times = times.to(device)
        self.global_translation_mm = translations.to(device)

    def global_translation(self, t) -> torch.Tensor | None:
        """``T(t)`` (mm), shape (3,) for a scalar ``t`` or (N, 3); None when not set."""
        knots = self.global_times
        if len(knots) == 0:
            return None
        t = torch.as_tensor(t, dtype=knots.dtype, device=knots.device).clamp(knots[0], knots[-1])
        upper = torch.searchsorted(knots, t.reshape(-1)).clamp(1, len(knots) - 1)
        lower = upper - 1
        w = ((t.reshape(-1) - knots[lower]) / (knots[upper] - knots[lower]))[:, None]
        values = (1 - w) * self.global_translation_mm[lower] + w * self.global_translation_mm[upper]
        return values[0] if t.ndim == 0 else values

    # The optimiser gives the grid and the MLP different learning rates (reference).
    def mlp_parameters(self) -> list[nn.Parameter]:
        """Parameters of the feature MLP and heads (optimiser group "deformation")."""
        return list(self.feature_mlp.parameters()) + list(self.heads.parameters())

    def grid_parameters(self) -> list[nn.Parameter]:
        """Parameters of the HexPlane (optimiser group "grid")."""
        return list(self.hexplane.parameters())

    def forward(self, means: torch.Tensor, log_scales: torch.Tensor, quats: torch.Tensor,
                t: torch.Tensor | float | None, opacity_logits: torch.Tensor | None = None,
                sh_dc: torch.Tensor | None = None, *, static: bool = False) -> tuple:
        """Deform canonical Gaussians to time ``t``.

        Parameters
        ----------
        means : torch.Tensor
            (N, 3) canonical centres, mm.
        log_scales : torch.Tensor
            (N, 3) canonical log 1-sigma scales.
        quats : torch.Tensor
            (N, 4) canonical quaternions (w, x, y, z), unnormalised; the delta is added to them
            before any normalisation, as the reference.
        t : float or torch.Tensor or None
            Normalised time in [0, 1] (first frame 0, last frame 1), a scalar or (N,). None
            means static (no deformation).
        opacity_logits : torch.Tensor, optional
            (N,) opacity logits; returned (deformed if ``deform_opacity``) when given.
        sh_dc : torch.Tensor, optional
            (N, 3) SH-DC colour; returned (deformed if ``deform_color``) when given.
        static : bool
            Coarse stage: return the inputs unchanged without evaluating the field.

        Returns
        -------
        tuple
            ``(means_t, log_scales_t, quats_t)`` followed by ``opacity_t`` and/or ``sh_dc_t``
            for each optional input that was given (in that order).
        """
        extras = tuple(x for x in (opacity_logits, sh_dc) if x is not None)
        if static or t is None:
            return (means, log_scales, quats) + extras
        hidden = self.feature_mlp(self.hexplane(means, t))
        heads = self.heads
        if "position" in heads:
            means = means + self.displacement_scale_mm * heads["position"](hidden)
        shift = self.global_translation(t)
        if shift is not None:
            means = means + shift.to(means.dtype)
        if "scale" in heads:
            log_scales = log_scales + heads["scale"](hidden)
        if "rotation" in heads:
            quats = quats + heads["rotation"](hidden)
        out = [means, log_scales, quats]
        if opacity_logits is not None:
            if "opacity" in heads:
                opacity_logits = opacity_logits + heads["opacity"](hidden)[:, 0]
            out.append(opacity_logits)
        if sh_dc is not None:
            if "color" in heads:
                sh_dc = sh_dc + heads["color"](hidden)
            out.append(sh_dc)
        return tuple(out)

    def regularization(self, config: DeformationConfig) -> torch.Tensor:
        """HexPlane regularisers weighted as in ``config`` (add to the fine-stage loss)."""
        return self.hexplane.regularization(
            plane_tv_weight=config.plane_tv_weight,
            time_smoothness_weight=config.time_smoothness_weight,
            l1_time_planes_weight=config.l1_time_planes_weight, plane_tv_form=config.plane_tv_form)

    def extra_repr(self) -> str:
        return (f"net_width={self.net_width}, defor_depth={self.defor_depth}, "
                f"displacement_scale_mm={self.displacement_scale_mm}, "
                f"deltas={[k for k, v in self.flags.items() if v]}")
