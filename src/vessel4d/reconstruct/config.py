"""Configuration of a 4DGS reconstruction and its presets (``paper``, ``cpu-demo``).

One frozen dataclass nests the settings of every part: the deformation field
(:class:`~vessel4d.reconstruct.deformation.DeformationConfig`), densification
(:class:`~vessel4d.reconstruct.strategy.DensifyConfig`) and the optimiser
(:class:`~vessel4d.reconstruct.optim.OptimConfig`), all with the reference 4DGS
defaults, plus the schedule, losses, initialisation and backend of the trainer. No
torch import here, so configs can be built and validated anywhere.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from vessel4d.errors import InputError


@dataclass(frozen=True)
class ReconstructionConfig:
    """Everything a reconstruction run depends on (defaults: the ``paper`` preset).

    Attributes
    ----------
    coarse_iterations, fine_iterations : int
        Static stage on frame 0, then the dynamic stage (paper/reference: 3000, 20000).
    views_per_iteration : int
        Views of one (random) frame rendered per iteration; the loss is their mean
        (reference D-NeRF: one camera per iteration).
    image_px : int or None
        Train on views resized to this side (exact K); None keeps ``views.h5``'s size.
    frames : int or None
        Train on at most this many evenly spaced frames (first and last included); the
        export is still at every frame time. None: all frames.
    init : {"visual-hull", "random"}
        Initial centres: the visual hull of the frame-0 masks, or uniform in the box
        the views see.
    init_points : int
        Initial Gaussians.
    init_voxel_mm : float
        Voxel of the visual-hull carving (mm).
    bounds_padding_mm : float
        Margin around the initial points of the deformation field's box (moving
        Gaussians must stay inside it).
    time_ramp : float
        Fine stage: fraction of its iterations over which the frames it draws from widen
        from the first to all (0: all from the start, as the reference); see
        :func:`~vessel4d.reconstruct.train.frames_open`.
    global_motion : {"none", "translation"}
        "translation": before training, estimate one rigid translation per training frame
        from the masks (:func:`~vessel4d.reconstruct.registration.silhouette_translations`)
        and add it to the deformation field, which then learns only the motion relative to
        it (not in the reference; needed when the object moves further than it is wide).
    global_motion_truncation_px : tuple of float
        Decreasing residual truncations (px) of that registration.
    lambda_dssim : float
        Weight of D-SSIM in the photometric loss (reference 4DGS: 0, L1 only).
    lambda_mask : float
        Weight of an L1 loss between rendered alpha and the mask (0: off).
    densify_extent_from : {"cameras", "object"}
        What the split boundary and the prune size are fractions of: the spread of the
        camera centres (reference 3DGS) or of the initial Gaussians (the object). The
        position learning rate always follows the cameras' spread, as the reference.
    backend : {"torch", "numba", "gsplat"}
        Rasteriser (:func:`vessel4d.reconstruct.raster.rasterize`): numba is the CPU one
        of ``cpu-demo``, gsplat needs CUDA.
    device : str
        Torch device.
    threads : int or None
        torch intra-op threads on CPU (None: torch's default).
    checkpoint_every : int
        Iterations between checkpoints (and resume points).
    seed : int
        Seeds the initialisation, view/frame sampling and splits.
    deformation, densify, optim
        Nested settings of the parts.
    """

    coarse_iterations: int = 3000
    fine_iterations: int = 20_000
    views_per_iteration: int = 1
    image_px: int | None = None
    frames: int | None = None
    init: str = "visual-hull"
    init_points: int = 20_000
    init_voxel_mm: float = 0.5
    bounds_padding_mm: float = 5.0
    time_ramp: float = 0.0
    global_motion: str = "none"
    global_motion_truncation_px: tuple[float, ...] = (20.0, 6.0, 2.0)
    lambda_dssim: float = 0.0
    lambda_mask: float = 0.0
    densify_extent_from: str = "cameras"
    backend: str = "torch"
    device: str = "cpu"
    threads: int | None = None
    checkpoint_every: int = 1000
    seed: int = 0
    deformation: Any = None
    densify: Any = None
    optim: Any = None

    def __post_init__(self) -> None:
        from vessel4d.reconstruct.deformation import DeformationConfig
        from vessel4d.reconstruct.optim import OptimConfig
        from vessel4d.reconstruct.strategy import DensifyConfig

        for name, cls in (("deformation", DeformationConfig), ("densify", DensifyConfig),
                          ("optim", OptimConfig)):
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, cls())
            elif isinstance(value, Mapping):
                object.__setattr__(self, name, _build(cls, value, name))
        object.__setattr__(self, "global_motion_truncation_px",
                           tuple(self.global_motion_truncation_px))
        _check_types(self)
        checks = {
            "coarse_iterations": self.coarse_iterations >= 0,
            "fine_iterations": self.fine_iterations >= 0,
            "views_per_iteration": self.views_per_iteration >= 1,
            "init_points": self.init_points >= 1,
            "checkpoint_every": self.checkpoint_every >= 1,
            "lambda_dssim": 0.0 <= self.lambda_dssim <= 1.0,
            "lambda_mask": self.lambda_mask >= 0.0,
            "time_ramp": 0.0 <= self.time_ramp <= 1.0,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise InputError(f"reconstruction config: invalid value(s) for {bad}: "
                             f"{ {name: getattr(self, name) for name in bad} }")
        if self.init not in ("visual-hull", "random"):
            raise InputError(f"reconstruction config: init must be 'visual-hull' or 'random', "
                             f"got {self.init!r}")
        if self.global_motion not in ("none", "translation"):
            raise InputError(f"reconstruction config: global_motion must be 'none' or "
                             f"'translation', got {self.global_motion!r}")
        taus = self.global_motion_truncation_px
        if not taus or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                               and x > 0 for x in taus):
            raise InputError(f"reconstruction config: global_motion_truncation_px must be "
                             f"positive numbers (px), got {list(taus)}")
        if self.densify_extent_from not in ("cameras", "object"):
            raise InputError(f"reconstruction config: densify_extent_from must be 'cameras' or "
                             f"'object', got {self.densify_extent_from!r}")
        if self.backend not in ("torch", "numba", "gsplat"):
            raise InputError(f"reconstruction config: backend must be 'torch', 'numba' or "
                             f"'gsplat', got {self.backend!r}")
        if self.image_px is not None and self.image_px < 8:
            raise InputError(f"reconstruction config: image_px must be >= 8, got {self.image_px}")
        if self.frames is not None and self.frames < 2:
            raise InputError(f"reconstruction config: frames must be >= 2, got {self.frames}")

    def as_dict(self) -> dict:
        """Plain JSON-able dict of every setting (recorded in the artifact params)."""
        return _jsonable(dataclasses.asdict(self))

    def replace(self, overrides: Mapping[str, Any] | None) -> "ReconstructionConfig":
        """Copy with ``overrides`` (nested mappings update the nested configs)."""
        if not overrides:
            return self
        _check_known(type(self), overrides, "reconstruction config")
        values = {}
        for key, value in overrides.items():
            current = getattr(self, key)
            if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
                value = _build(type(current), {**dataclasses.asdict(current), **value}, key)
            values[key] = value
        return dataclasses.replace(self, **values)


_INTEGERS = ("coarse_iterations", "fine_iterations", "views_per_iteration", "init_points",
             "checkpoint_every", "seed")
_OPTIONAL_INTEGERS = ("image_px", "frames", "threads")
_NUMBERS = ("init_voxel_mm", "bounds_padding_mm", "lambda_dssim", "lambda_mask",
            "time_ramp")


def _check_types(config: "ReconstructionConfig") -> None:
    """Name the setting and the expected type (a config value may arrive as text)."""
    def is_int(value):
        return isinstance(value, int) and not isinstance(value, bool)

    bad = {}
    for name in _INTEGERS + _OPTIONAL_INTEGERS + _NUMBERS:
        value = getattr(config, name)
        if name in _OPTIONAL_INTEGERS and value is None:
            continue
        ok = is_int(value) or (name in _NUMBERS and isinstance(value, float))
        if not ok:
            bad[name] = value
    if bad:
        raise InputError(f"reconstruction config: expected numbers (integers except "
                         f"{list(_NUMBERS)}) for {bad}")


def _check_known(cls, values: Mapping[str, Any], where: str) -> None:
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(f"{where}: unknown setting(s) {unknown}; expected some of "
                         f"{sorted(known)}")


def _build(cls, values: Mapping[str, Any], name: str):
    _check_known(cls, values, f"reconstruction config {name}")
    typed = {}
    for f in dataclasses.fields(cls):
        if f.name in values:
            value = values[f.name]
            typed[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**typed)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


#: ``paper``: the reference schedule at the views' full resolution (for a GPU).
#: ``cpu-demo``: reduced resolution, frames, Gaussians and iterations so a trial trains in
#: minutes on 2 CPU cores; densification and the learning-rate decay follow the shorter
#: schedule.
PRESETS: dict[str, dict] = {
    "paper": {},
    "cpu-demo": {
        # Measured on the synthetic 3 mm pull (views 240 px; docs/reconstruction.md): at
        # 120 px the vessel (3-4 px wide) was fitted by fat Gaussians near its axis
        # (tracked points ~1 mm inside the wall); at the views' own size, with a longer
        # coarse stage, splits sized on the object, a lower clone threshold (bead-sized
        # detail covers few pixels, so its gradients are small) and a stronger mask
        # loss, the points sit ~0.6 mm inside the wall and every bead gets a cluster.
        "coarse_iterations": 800,
        "fine_iterations": 1200,
        "image_px": None,
        "frames": 10,
        "init_points": 6000,
        "lambda_mask": 0.3,
        "densify_extent_from": "object",
        # The 14 mm bulk control moves the vessel ~5x its width: without the rigid
        # pre-registration the short schedule never finds it (median |sigma_e| 0.41 MPa at
        # the last frame); with it 0.0025 MPa, and the pulls are unchanged (measured).
        "global_motion": "translation",
        "threads": 1,
        # The compiled CPU rasterizer: the torch backend's renders and gradients (to
        # rounding), 2-2.5x its speed per view (benchmarks/render.py).
        "backend": "numba",
        "checkpoint_every": 250,
        "densify": {"densify_from": 100, "densify_until": 1200, "densify_interval": 100,
                    "grad_threshold": 5e-5, "reset_interval": 100_000, "max_gaussians": 20_000},
        # The short schedule needs a 10x grid rate, and no HexPlane regularisers: with them
        # the time planes stayed pinned at 1 (L1/smoothness gradients outweigh the tiny
        # photometric ones while the zero-initialised heads grow), so nothing moved
        # (measured on the synthetic 3 mm pull: 0.004 mm vs 2.2 mm true; without: 1.8 mm).
        "optim": {"lr_max_steps": 1200, "lr_grid_init": 1.6e-2, "lr_grid_final": 1.6e-4},
        # One HexPlane level (reference: 1 and 2): the grid sampling dominates an
        # iteration on CPU; 15 % faster at the same accuracy (measured). A 5 mm unit of
        # the position head: with 1 mm the 5 mm pull's fast-moving beads were lost
        # (ROI R4 0.6 mm low); with 5 mm every ROI is within 0.2 mm.
        # The HexPlane sampled by compiled loops (grid_sample's values and gradients to
        # rounding; its backward dominated a fine-stage iteration on one core).
        "deformation": {"resolution": (32, 32, 32, 10), "multires": (1,), "kernel": "numba",
                        "displacement_scale_mm": 5.0, "plane_tv_weight": 0.0,
                        "time_smoothness_weight": 0.0, "l1_time_planes_weight": 0.0},
    },
}


def preset_config(name: str, overrides: Mapping[str, Any] | None = None) -> ReconstructionConfig:
    """The :class:`ReconstructionConfig` of preset ``name`` with ``overrides`` applied."""
    if name not in PRESETS:
        raise InputError(f"unknown reconstruction preset {name!r}; known: {sorted(PRESETS)}")
    return ReconstructionConfig().replace(PRESETS[name]).replace(overrides)


__all__ = ["PRESETS", "ReconstructionConfig", "preset_config"]
