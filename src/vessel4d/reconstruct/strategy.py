"""Adaptive density control of 3DGS / 4DGS: clone, split, prune and opacity reset.

The trainer, after each ``loss.backward()``, passes the screen-space gradient of the projected
centres (``means2d.grad``, pixels), the visibility (``radii > 0``), the image size and the
radii to :meth:`DensificationStrategy.accumulate`, then calls :meth:`DensificationStrategy.step`
with the 1-based number of the iteration just completed (the reference's ``iteration``).

Every structural change replaces the per-Gaussian ``nn.Parameter`` objects of the
``GaussianModel`` and keeps the Adam optimiser consistent: surviving Gaussians keep their first
and second moments, new Gaussians start with zero moments, the step counter is kept (as the
reference's ``cat_tensors_to_optimizer`` / ``_prune_optimizer``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from vessel4d.errors import InputError
from vessel4d.reconstruct.gaussians import (PER_GAUSSIAN_PARAMETERS, GaussianModel,
                                            quaternion_to_matrix)

log = logging.getLogger("vessel4d")

_MOMENTS = ("exp_avg", "exp_avg_sq", "max_exp_avg_sq")


@dataclass(frozen=True)
class DensifyConfig:
    """Densification settings; defaults from the reference 4DGS / 3DGS (iterations 1-based).

    Attributes
    ----------
    densify_from, densify_until, densify_interval : int
        Densify when ``densify_from < step < densify_until`` and ``step % densify_interval
        == 0`` (reference 500, 15000, 100).
    grad_threshold : float
        Mean screen-space gradient norm, in NDC units (pixel gradient x (W/2, H/2)), above
        which a Gaussian is cloned or split (reference 0.0002).
    percent_dense : float
        Size boundary between clone (max scale <= percent_dense x extent) and split (reference
        0.01).
    n_split, split_scale_divisor : int, float
        A split Gaussian becomes ``n_split`` samples from itself with scales divided by
        ``split_scale_divisor`` (reference 2 and 0.8 x 2 = 1.6).
    prune_opacity : float
        Remove Gaussians with opacity below this at every pruning step (reference 0.005).
    prune_interval : int or None
        Prune when ``densify_from < step < densify_until`` and ``step % prune_interval == 0``;
        None (default): with every densification, as 3DGS (the 4DGS D-NeRF setting is 8000).
    prune_min_gaussians : int
        Prune only when there are more Gaussians than this (3DGS 0; the 4DGS D-NeRF setting
        prunes only above 200000 every 8000 steps).
    prune_screen_size_px : float or None
        After the first opacity reset (step > reset_interval), also remove Gaussians whose
        largest screen radius since the last densification exceeds this (reference 20 px).
    prune_world_size_fraction : float or None
        ... and those whose largest scale exceeds this fraction of the scene extent (0.1).
    reset_interval : int
        Every ``reset_interval`` steps (while ``step < densify_until``) set opacities to
        ``min(opacity, reset_opacity)`` (reference 3000 and 0.01).
    max_gaussians : int
        No growth once there are this many Gaussians (4DGS 360000).
    seed : int
        Split samples of step s use a generator seeded with ``seed + s`` (resumable runs).
    """

    densify_from: int = 500
    densify_until: int = 15_000
    densify_interval: int = 100
    grad_threshold: float = 2e-4
    percent_dense: float = 0.01
    n_split: int = 2
    split_scale_divisor: float = 1.6
    prune_opacity: float = 0.005
    prune_interval: int | None = None
    prune_min_gaussians: int = 0
    prune_screen_size_px: float | None = 20.0
    prune_world_size_fraction: float | None = 0.1
    reset_interval: int = 3000
    reset_opacity: float = 0.01
    max_gaussians: int = 360_000
    seed: int = 0


# ------------------------------------------------------------------------ optimiser editing
def _find_group(optimizer: torch.optim.Optimizer, param: torch.Tensor) -> dict | None:
    for group in optimizer.param_groups:
        for p in group["params"]:
            if p is param:
                if len(group["params"]) != 1:
                    raise InputError("densification: the optimiser group holding a per-Gaussian "
                                     "parameter must hold only that parameter")
                return group
    return None


def _replace_parameter(model: GaussianModel, optimizer: torch.optim.Optimizer | None, name: str,
                       value: torch.Tensor,
                       moments: Callable[[torch.Tensor], torch.Tensor]) -> None:
    """Swap parameter ``name`` for ``value``; map its Adam moments with ``moments``."""
    old = getattr(model, name)
    new = model.set_parameter(name, value)
    if optimizer is None:
        return
    group = _find_group(optimizer, old)
    if group is None:
        return
    group["params"][0] = new
    state = optimizer.state.pop(old, None)
    if state:
        optimizer.state[new] = {key: (moments(v) if key in _MOMENTS else v)
                                for key, v in state.items()}


def select_gaussians(model: GaussianModel, optimizer: torch.optim.Optimizer | None,
                     keep: torch.Tensor) -> None:
    """Keep only the Gaussians where the (N,) bool mask ``keep`` is True (moments selected)."""
    for name in PER_GAUSSIAN_PARAMETERS:
        _replace_parameter(model, optimizer, name, getattr(model, name).detach()[keep],
                           lambda v: v[keep])


def prune_gaussians(model: GaussianModel, optimizer: torch.optim.Optimizer | None,
                    remove: torch.Tensor) -> int:
    """Remove the Gaussians where the (N,) bool mask ``remove`` is True; returns how many."""
    select_gaussians(model, optimizer, ~remove)
    return int(remove.sum())


def append_gaussians(model: GaussianModel, optimizer: torch.optim.Optimizer | None,
                     new: dict[str, torch.Tensor]) -> int:
    """Append Gaussians (a value per per-Gaussian parameter); their Adam moments start at 0."""
    count = int(new["means"].shape[0])
    for name in PER_GAUSSIAN_PARAMETERS:
        extra = new[name].detach().to(getattr(model, name))
        _replace_parameter(model, optimizer, name,
                           torch.cat((getattr(model, name).detach(), extra), dim=0),
                           lambda v, e=extra: torch.cat((v, torch.zeros_like(e)), dim=0))
    return count


def clone_gaussians(model: GaussianModel, optimizer: torch.optim.Optimizer | None,
                    mask: torch.Tensor) -> int:
    """Append an exact copy of every Gaussian selected by the (N,) bool ``mask`` (3DGS clone)."""
    new = {name: getattr(model, name).detach()[mask] for name in PER_GAUSSIAN_PARAMETERS}
    return append_gaussians(model, optimizer, new)


def split_gaussians(model: GaussianModel, optimizer: torch.optim.Optimizer | None,
                    mask: torch.Tensor, *, n_split: int = 2, scale_divisor: float = 1.6,
                    generator: torch.Generator | None = None) -> int:
    """Replace each selected Gaussian by ``n_split`` samples drawn from it (3DGS split).

    Child centres are ``mean + R (s * z)``, z ~ N(0, I) (a sample of the parent Gaussian);
    child scales are the parent's divided by ``scale_divisor``; rotation, opacity and colour
    are copied. The parents are removed; children are appended at the end, ordered
    [all parents' first sample, all parents' second sample, ...].

    Returns
    -------
    int
        Number of parents split.
    """
    count = int(mask.sum())
    if count == 0:
        return 0
    with torch.no_grad():
        scales = model.scales()[mask].repeat(n_split, 1)
        z = torch.randn(scales.shape, generator=generator, dtype=scales.dtype,
                        device=scales.device) if generator is not None else torch.randn_like(scales)
        rot = quaternion_to_matrix(model.quats[mask]).repeat(n_split, 1, 1)
        means = model.means[mask].repeat(n_split, 1) + (rot @ (z * scales)[..., None])[..., 0]
        new = {name: getattr(model, name).detach()[mask].repeat(
            (n_split,) + (1,) * (getattr(model, name).dim() - 1))
            for name in PER_GAUSSIAN_PARAMETERS}
        new["means"] = means
        new["log_scales"] = torch.log(scales / scale_divisor)
    append_gaussians(model, optimizer, new)
    parents = torch.cat((mask, torch.zeros(n_split * count, dtype=torch.bool, device=mask.device)))
    prune_gaussians(model, optimizer, parents)
    return count


def reset_opacity(model: GaussianModel, optimizer: torch.optim.Optimizer | None, *,
                  value: float = 0.01) -> None:
    """Set opacities to ``min(opacity, value)``; their Adam moments restart at 0 (3DGS)."""
    logit_cap = math.log(value / (1.0 - value))
    new = torch.clamp_max(model.opacity_logits.detach(), logit_cap)
    _replace_parameter(model, optimizer, "opacity_logits", new, torch.zeros_like)


# ------------------------------------------------------------------------ the strategy
class DensificationStrategy:
    """Accumulates screen-space gradient statistics and applies 3DGS density control.

    Parameters
    ----------
    config : DensifyConfig
        Thresholds and schedule (reference defaults).
    """

    def __init__(self, config: DensifyConfig = DensifyConfig()) -> None:
        self.config = config
        self.grad_accum: torch.Tensor | None = None  # (N,) sum of NDC gradient norms
        self.count: torch.Tensor | None = None       # (N,) number of views it was visible in
        self.max_radii: torch.Tensor | None = None   # (N,) largest screen radius, px

    def _ensure(self, n: int, device: torch.device) -> None:
        if self.grad_accum is None:
            self._zero(n, device)
        elif self.grad_accum.shape[0] != n:
            raise InputError(f"DensificationStrategy: statistics are for {self.grad_accum.shape[0]}"
                             f" Gaussians but the model/gradient has {n}; the model was changed "
                             "outside the strategy")

    def _zero(self, n: int, device: torch.device) -> None:
        self.grad_accum = torch.zeros(n, device=device)
        self.count = torch.zeros(n, device=device)
        self.max_radii = torch.zeros(n, device=device)

    @torch.no_grad()
    def accumulate(self, means2d_grad: torch.Tensor, visible: torch.Tensor, width: int,
                   height: int, radii: torch.Tensor | None = None, *,
                   loss_views: int = 1) -> None:
        """Add one rendered view's statistics.

        Parameters
        ----------
        means2d_grad : torch.Tensor
            (N, 2) gradient of the loss w.r.t. the projected centres (u, v), per pixel.
        visible : torch.Tensor
            (N,) bool, Gaussians rendered in this view (``radii > 0``).
        width, height : int
            Image size, px. The gradient is converted to NDC units, as the 3DGS rasteriser
            reports it: d/du_ndc = d/du_px * W / 2 (u_px = (u_ndc + 1) W / 2 - 0.5).
        radii : torch.Tensor, optional
            (N,) screen radii, px, for the screen-size pruning.
        loss_views : int
            Number of views the loss was averaged over in this backward pass; the gradient is
            multiplied by it so that the threshold means the same as for one view (gsplat's
            ``n_cameras`` factor). 1 when each view has its own loss term (3DGS, 4DGS D-NeRF).
        """
        n = means2d_grad.shape[0]
        self._ensure(n, means2d_grad.device)
        scale = torch.tensor([width / 2.0 * loss_views, height / 2.0 * loss_views],
                             dtype=means2d_grad.dtype,
                             device=means2d_grad.device)
        norm = torch.linalg.vector_norm(means2d_grad * scale, dim=-1).to(self.grad_accum.dtype)
        vis = visible.to(torch.bool)
        self.grad_accum[vis] += norm[vis]
        self.count[vis] += 1
        if radii is not None:
            r = radii.detach().to(self.max_radii.dtype)
            self.max_radii[vis] = torch.maximum(self.max_radii[vis], r[vis])

    def mean_gradient(self) -> torch.Tensor:
        """(N,) mean NDC gradient norm over the views each Gaussian was visible in (0 if none)."""
        return self.grad_accum / self.count.clamp_min(1.0)

    @torch.no_grad()
    def step(self, model: GaussianModel, optimizer: torch.optim.Optimizer | None, step: int, *,
             scene_extent: float) -> dict:
        """Apply the density control scheduled for iteration ``step`` (1-based).

        Parameters
        ----------
        model : GaussianModel
            Edited in place (its parameters are replaced).
        optimizer : torch.optim.Optimizer or None
            Kept consistent with the model (see module docstring).
        step : int
            Number of the iteration just completed, 1-based.
        scene_extent : float
            Scene size, mm (same as for the optimiser).

        Returns
        -------
        dict
            ``cloned``, ``split``, ``pruned`` counts, ``reset`` (bool) and ``num_gaussians``.
        """
        c = self.config
        report = {"step": int(step), "cloned": 0, "split": 0, "pruned": 0, "reset": False}
        n0 = model.num_gaussians
        self._ensure(n0, model.means.device)
        if step < c.densify_until and step > c.densify_from:
            changed = False
            if step % c.densify_interval == 0 and n0 < c.max_gaussians:
                report["cloned"], report["split"] = self._grow(model, optimizer, step, scene_extent)
                changed = True
            prune_every = c.densify_interval if c.prune_interval is None else c.prune_interval
            if step % prune_every == 0 and model.num_gaussians > c.prune_min_gaussians:
                report["pruned"] = self._prune(model, optimizer, step, scene_extent)
                changed = True
            if changed:
                self._zero(model.num_gaussians, model.means.device)
        if step < c.densify_until and step > 0 and step % c.reset_interval == 0:
            reset_opacity(model, optimizer, value=c.reset_opacity)
            report["reset"] = True
        report["num_gaussians"] = model.num_gaussians
        if report["cloned"] or report["split"] or report["pruned"] or report["reset"]:
            log.debug("densification at step %d: %s", step, report)
        return report

    def _grow(self, model, optimizer, step, scene_extent) -> tuple[int, int]:
        c = self.config
        high = self.mean_gradient() >= c.grad_threshold
        small = model.scales().max(dim=1).values <= c.percent_dense * scene_extent
        clone_mask, split_mask = high & small, high & ~small
        n_clone = clone_gaussians(model, optimizer, clone_mask)
        # Clones are never split in the same step (3DGS pads the mask with False).
        pad = torch.zeros(n_clone, dtype=torch.bool, device=split_mask.device)
        split_mask = torch.cat((split_mask, pad))
        radii = torch.cat((self.max_radii, self.max_radii[clone_mask]))
        generator = torch.Generator(device=model.means.device).manual_seed(c.seed + int(step))
        n_split = split_gaussians(model, optimizer, split_mask, n_split=c.n_split,
                                  scale_divisor=c.split_scale_divisor, generator=generator)
        # Carry the screen radii so that the screen-size pruning sees real values (3DGS zeroes
        # them before pruning, which disables that test; graphdeco-inria/gaussian-splatting#123).
        children = radii[split_mask].repeat(c.n_split) / c.split_scale_divisor
        self.max_radii = torch.cat((radii[~split_mask], children))
        return n_clone, n_split

    def _prune(self, model, optimizer, step, scene_extent) -> int:
        c = self.config
        remove = model.opacities() < c.prune_opacity
        if step > c.reset_interval:
            if c.prune_screen_size_px is not None:
                remove |= self.max_radii > c.prune_screen_size_px
            if c.prune_world_size_fraction is not None:
                limit = c.prune_world_size_fraction * scene_extent
                remove |= model.scales().max(dim=1).values > limit
        return prune_gaussians(model, optimizer, remove) if bool(remove.any()) else 0

    # ----------------------------------------------------------------- persistence
    def state_dict(self) -> dict:
        """Statistics needed to resume (tensors or None)."""
        return {"grad_accum": self.grad_accum, "count": self.count, "max_radii": self.max_radii}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output."""
        self.grad_accum = None if state["grad_accum"] is None else state["grad_accum"].clone()
        self.count = None if state["count"] is None else state["count"].clone()
        self.max_radii = None if state["max_radii"] is None else state["max_radii"].clone()
