"""Adam with per-parameter-group learning rates and 3DGS exponential decay schedules.

Groups (one per per-Gaussian parameter, so that densification can edit each one's Adam state):
``means``, ``log_scales``, ``quats``, ``opacity_logits``, ``sh_dc``, ``sh_rest`` and, for the
deformation field, ``deformation`` (MLP) and ``grid`` (HexPlane). Defaults are the reference
4DGaussians values (``arguments/__init__.py`` with the D-NeRF overrides of
``arguments/dnerf/dnerf_default.py``).

Units. The reference multiplies the position, deformation-MLP and grid learning rates by the
scene extent ``spatial_lr_scale`` so that a step moves a Gaussian by a fixed *fraction* of the
scene. Our scene is in mm (extent ~40-60), so ``scene_extent`` (mm) multiplies the ``means``
rate and, because the MLP's position head outputs mm, the ``deformation`` rate. The HexPlane
features are dimensionless (inputs are box-normalised), so by default the ``grid`` rate is NOT
multiplied by a length in mm (``grid_lr_scales_with_extent=False``); see the docs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from vessel4d.errors import InputError
from vessel4d.reconstruct.deformation import DeformationField
from vessel4d.reconstruct.gaussians import GaussianModel


@dataclass(frozen=True)
class ExponentialDecay:
    """Log-linear learning-rate decay with optional warm-up delay (3DGS ``get_expon_lr_func``).

    ``lr(step) = delay(step) * exp((1 - u) log(lr_init) + u log(lr_final))``, u = clip(step /
    max_steps, 0, 1); with ``lr_delay_steps > 0``, ``delay = lr_delay_mult + (1 -
    lr_delay_mult) sin(pi/2 clip(step / lr_delay_steps, 0, 1))``, else 1.
    """

    lr_init: float
    lr_final: float
    max_steps: int = 20_000
    lr_delay_steps: int = 0
    lr_delay_mult: float = 1.0

    def __call__(self, step: int) -> float:
        if step < 0 or (self.lr_init == 0.0 and self.lr_final == 0.0):
            return 0.0
        if self.lr_delay_steps > 0:
            frac = min(max(step / self.lr_delay_steps, 0.0), 1.0)
            delay = self.lr_delay_mult + (1.0 - self.lr_delay_mult) * math.sin(0.5 * math.pi * frac)
        else:
            delay = 1.0
        u = min(max(step / self.max_steps, 0.0), 1.0)
        return delay * math.exp(math.log(self.lr_init) * (1.0 - u) + math.log(self.lr_final) * u)


@dataclass(frozen=True)
class OptimConfig:
    """Optimiser settings; reference 4DGS defaults (D-NeRF config where it overrides).

    Rates for ``means`` are per mm of scene extent (multiplied by ``scene_extent`` in
    :func:`make_optimizer`); the others are absolute unless their ``*_scales_with_extent``
    flag is set.
    """

    lr_means_init: float = 1.6e-4
    lr_means_final: float = 1.6e-6
    lr_means_delay_mult: float = 0.01
    # The reference multiplies 1.6e-4 -> 1.6e-6 by its spatial_lr_scale (~4.4 for D-NeRF
    # scenes, in scene units). The MLP weights are dimensionless, so in mm that scaling
    # (x ~270 for our rig) kills the heads' ReLUs; we use the reference's effective
    # absolute rates instead (deformation_lr_scales_with_extent=False).
    lr_deformation_init: float = 7.0e-4
    lr_deformation_final: float = 7.0e-6
    lr_deformation_delay_mult: float = 0.01
    deformation_lr_scales_with_extent: bool = False
    lr_grid_init: float = 1.6e-3
    lr_grid_final: float = 1.6e-5
    grid_lr_scales_with_extent: bool = False
    lr_max_steps: int = 20_000
    lr_delay_steps: int = 0
    lr_scales: float = 5e-3
    lr_quats: float = 1e-3
    lr_opacity: float = 5e-2
    lr_sh_dc: float = 2.5e-3
    lr_sh_rest: float = 2.5e-3 / 20.0
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-15


def make_optimizer(model: GaussianModel, deformation: DeformationField | None = None, *,
                   scene_extent: float, lr_means_init: float = 1.6e-4,
                   lr_means_final: float = 1.6e-6, lr_means_delay_mult: float = 0.01,
                   lr_deformation_init: float = 7.0e-4, lr_deformation_final: float = 7.0e-6,
                   lr_deformation_delay_mult: float = 0.01,
                   deformation_lr_scales_with_extent: bool = False, lr_grid_init: float = 1.6e-3,
                   lr_grid_final: float = 1.6e-5, grid_lr_scales_with_extent: bool = False,
                   lr_max_steps: int = 20_000, lr_delay_steps: int = 0, lr_scales: float = 5e-3,
                   lr_quats: float = 1e-3, lr_opacity: float = 5e-2, lr_sh_dc: float = 2.5e-3,
                   lr_sh_rest: float = 2.5e-3 / 20.0, betas: tuple[float, float] = (0.9, 0.999),
                   eps: float = 1e-15) -> torch.optim.Adam:
    """Adam over the Gaussians (and deformation field) with named, scheduled groups.

    Parameters
    ----------
    model : GaussianModel
        Canonical Gaussians; one group per per-Gaussian parameter (named as the attribute).
    deformation : DeformationField, optional
        Adds groups ``deformation`` (MLP) and ``grid`` (HexPlane).
    scene_extent : float
        Scene size, mm (3DGS: 1.1 x the largest camera-centre distance from their mean; the
        trainer may use the diagonal of the object's box instead). Multiplies the ``means``
        rates (and ``deformation`` / ``grid`` if ``deformation_lr_scales_with_extent`` /
        ``grid_lr_scales_with_extent``).
    lr_* : float
        See :class:`OptimConfig` (same names and defaults). ``*_init``/``*_final`` decay
        log-linearly over ``lr_max_steps``; the other groups are constant.
    lr_delay_steps : int
        Warm-up steps for the decaying groups (reference 0, so ``*_delay_mult`` have no effect).
    betas, eps : Adam settings (reference eps 1e-15).

    Returns
    -------
    torch.optim.Adam
        Every group has ``name``; decaying groups also ``lr_schedule`` (a dict of
        :class:`ExponentialDecay` fields) used by :func:`step_schedule`.
    """
    if not scene_extent > 0.0 or not math.isfinite(scene_extent):
        raise InputError(f"make_optimizer: field 'scene_extent' must be > 0 mm, got {scene_extent}")

    def schedule(init: float, final: float, mult: float, scale: float) -> dict:
        return dataclasses.asdict(ExponentialDecay(init * scale, final * scale, lr_max_steps,
                                                   lr_delay_steps, mult))

    groups = [
        {"params": [model.means], "name": "means", "lr": lr_means_init * scene_extent,
         "lr_schedule": schedule(lr_means_init, lr_means_final, lr_means_delay_mult, scene_extent)},
        {"params": [model.log_scales], "name": "log_scales", "lr": lr_scales},
        {"params": [model.quats], "name": "quats", "lr": lr_quats},
        {"params": [model.opacity_logits], "name": "opacity_logits", "lr": lr_opacity},
        {"params": [model.sh_dc], "name": "sh_dc", "lr": lr_sh_dc},
        {"params": [model.sh_rest], "name": "sh_rest", "lr": lr_sh_rest},
    ]
    if deformation is not None:
        grid_scale = scene_extent if grid_lr_scales_with_extent else 1.0
        mlp_scale = scene_extent if deformation_lr_scales_with_extent else 1.0
        groups += [
            {"params": deformation.mlp_parameters(), "name": "deformation",
             "lr": lr_deformation_init * mlp_scale,
             "lr_schedule": schedule(lr_deformation_init, lr_deformation_final,
                                     lr_deformation_delay_mult, mlp_scale)},
            {"params": deformation.grid_parameters(), "name": "grid",
             "lr": lr_grid_init * grid_scale,
             # The reference's grid schedule reuses the deformation delay multiplier.
             "lr_schedule": schedule(lr_grid_init, lr_grid_final, lr_deformation_delay_mult,
                                     grid_scale)},
        ]
    return torch.optim.Adam(groups, lr=0.0, betas=betas, eps=eps)


def make_optimizer_from_config(model: GaussianModel, deformation: DeformationField | None,
                               config: OptimConfig, *, scene_extent: float) -> torch.optim.Adam:
    """:func:`make_optimizer` with the settings of an :class:`OptimConfig`."""
    return make_optimizer(model, deformation, scene_extent=scene_extent,
                          **dataclasses.asdict(config))


def step_schedule(optimizer: torch.optim.Optimizer, step: int) -> dict[str, float]:
    """Set the learning rate of every scheduled group for iteration ``step``.

    Use the same iteration number as the densification strategy (1-based, restarting with
    each stage, as the reference calls ``update_learning_rate(iteration)`` for iteration =
    1 .. iterations after building a new optimiser per stage).

    Returns
    -------
    dict
        Group name -> learning rate now in effect (all groups).
    """
    rates = {}
    for group in optimizer.param_groups:
        if "lr_schedule" in group:
            group["lr"] = ExponentialDecay(**group["lr_schedule"])(step)
        rates[group.get("name", str(len(rates)))] = group["lr"]
    return rates


def group_by_name(optimizer: torch.optim.Optimizer, name: str) -> dict:
    """The parameter group called ``name`` (KeyError if none)."""
    for group in optimizer.param_groups:
        if group.get("name") == name:
            return group
    raise KeyError(name)
