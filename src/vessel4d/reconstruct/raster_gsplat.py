"""CUDA backend: a thin wrapper of ``gsplat.rasterization`` (extra ``vessel4d[gpu]``).

Maps :class:`~vessel4d.reconstruct.raster.RasterCamera` and the activated Gaussian
parameters onto gsplat's documented API and gsplat's outputs back onto
:class:`~vessel4d.reconstruct.raster.RenderOutput`, so the trainer does not care which
backend ran. Differences from the ``torch`` backend that cannot be configured in
gsplat 1.4-1.5 (see ``docs/reconstruction_raster.md``): alpha is clamped at 0.999 instead of
``alpha_max``, a pixel stops when ``T <= 1e-4`` (torch: ``T < transmittance_min``), and
gsplat finds (tile, Gaussian) pairs from its own footprint radius.
"""

from __future__ import annotations

import importlib
import logging

import torch

from vessel4d.errors import InputError
from vessel4d.reconstruct.raster_types import RasterCamera, RasterSettings, RenderOutput

__all__ = ["GSPLAT_ALPHA_MIN", "GSPLAT_TRANSMITTANCE_MIN", "GSPLAT_VERSIONS", "gsplat_available",
           "gsplat_problem", "rasterize_gsplat"]

log = logging.getLogger("vessel4d")

# Constants hard-coded in gsplat's rasterize_to_pixels kernels (classic mode).
GSPLAT_ALPHA_MIN = 1.0 / 255.0
GSPLAT_TRANSMITTANCE_MIN = 1e-4
_FAR_MM = 1e10  # no far culling (the torch backend has none either)

_INSTALL_HINT = ('backend="gsplat" needs the gsplat package and a CUDA GPU: install the extra with '
                 'pip install ".[gpu]" on a machine with CUDA, or use backend="torch"')
#: gsplat releases this wrapper was checked against, [low, high) (the extra ``gpu``):
#: gsplat's main branch lowers the alpha clamp from 0.999 to 0.99 and culls more.
GSPLAT_VERSIONS = ((1, 4), (1, 6))


def _release(text: str) -> tuple[int, ...]:
    """``"1.5.3"`` -> (1, 5, 3); a suffix (``1.5.3+pt24cu121``, ``1.6.0rc1``) ends it."""
    parts = []
    for piece in str(text).split("."):
        digits = len(piece) - len(piece.lstrip("0123456789"))
        if digits == 0:
            break
        parts.append(int(piece[:digits]))
        if digits < len(piece):
            break
    return tuple(parts)


def _import_gsplat():
    """The gsplat module, once its version is in :data:`GSPLAT_VERSIONS` and its CUDA
    extension has loaded (gsplat compiles it at first use; without the CUDA toolkit
    it stays absent and the first render would fail with a raw ImportError)."""
    try:
        import gsplat  # noqa: PLC0415 (optional dependency, imported on use)
    except Exception as exc:  # ImportError, or a CUDA build failure at import
        raise InputError(f"{_INSTALL_HINT} (import gsplat failed: {exc})") from exc
    version = getattr(gsplat, "__version__", "unknown")
    (low, high), found = GSPLAT_VERSIONS, _release(version)
    if not low <= found < high:
        pin = f"gsplat>={'.'.join(map(str, low))},<{'.'.join(map(str, high))}"
        raise InputError(f'backend="gsplat" is checked against {pin} (its alpha clamp and '
                         f"culling are part of the comparison with the torch backend); gsplat "
                         f"{version} is installed: pip install \"{pin}\"")
    try:
        extension = importlib.import_module("gsplat.cuda._backend")._C
    except Exception as exc:  # the JIT build raised
        raise InputError(f"gsplat {version} imports, but building its CUDA extension "
                         f"failed ({exc}); see its build log, or install a prebuilt gsplat "
                         f"wheel for this torch and CUDA") from exc
    if extension is None:
        raise InputError(f"gsplat {version} imports, but its CUDA extension is missing: "
                         "gsplat compiles it at first use, which needs the CUDA toolkit "
                         "(nvcc on PATH or CUDA_HOME, the CUDA version of torch "
                         f"{torch.version.cuda}); install it, or a prebuilt gsplat wheel "
                         "for this torch and CUDA")
    return gsplat


def gsplat_problem() -> str | None:
    """Why ``backend="gsplat"`` cannot run here (None when it can): gsplat missing, of
    an unchecked version, without its compiled CUDA extension, or no CUDA device."""
    try:
        _import_gsplat()
    except InputError as exc:
        return str(exc)
    if not torch.cuda.is_available():
        return f"{_INSTALL_HINT} (torch {torch.__version__} sees no CUDA device)"
    return None


def gsplat_available() -> bool:
    """True when gsplat (a checked version, its CUDA extension built) and a CUDA device
    are there: what the GPU tests need."""
    return gsplat_problem() is None


def _require_cuda(means: torch.Tensor) -> None:
    if means.device.type != "cuda":
        raise InputError(f"{_INSTALL_HINT}; the Gaussian tensors are on {means.device}, "
                         "expected a CUDA device")


def _deliver_screen_grad(proxy: torch.Tensor):
    """Hook on gsplat's ``means2d`` that hands its gradient to our (N, 2) proxy.

    gsplat composites from its own ``meta["means2d"]`` (1, N, 2); any tensor we derive
    from it is not upstream of the loss, so ``retain_grad`` on it would see no
    gradient. The hook writes (accumulates) the gradient the loss has w.r.t. gsplat's
    centres into ``proxy.grad``; a shift of the origin by 0.5 px does not change it.
    """
    def hook(grad: torch.Tensor) -> None:
        g = grad[0].detach()
        proxy.grad = g.clone() if proxy.grad is None else proxy.grad + g

    return hook


def rasterize_gsplat(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    opacities: torch.Tensor,
    colors: torch.Tensor,
    camera: RasterCamera,
    settings: RasterSettings = RasterSettings(),
) -> RenderOutput:
    """Render with ``gsplat.rasterization`` (see :func:`vessel4d.reconstruct.raster.rasterize`).

    Parameters are those of :func:`~vessel4d.reconstruct.raster.rasterize`;
    ``alpha_min`` and ``transmittance_min`` must equal gsplat's fixed 1/255 and 1e-4,
    and ``alpha_max`` is accepted but gsplat always clamps at 0.999.

    Returns
    -------
    RenderOutput
        ``means2d`` is an (N, 2) tensor in our pixel convention (centres at integer
        coordinates); after ``means2d.retain_grad()`` and ``backward()`` its ``.grad``
        holds the loss gradient w.r.t. gsplat's projected centres (delivered by a
        hook). ``n_pairs`` counts the pixel evaluations of gsplat's (tile, Gaussian)
        intersections (tile_size^2 each), an upper bound of the pairs composited.
        ``radii`` is gsplat's radius (the larger of its x/y radii in gsplat
        >= 1.5), 0 for culled Gaussians.

    Raises
    ------
    InputError
        If gsplat cannot be imported, the tensors are not float32 on a CUDA device,
        or ``alpha_min``/``transmittance_min`` differ from gsplat's constants.
    """
    background, eps2d, near_mm = settings.background, settings.eps2d, settings.near_mm
    alpha_min, alpha_max = settings.alpha_min, settings.alpha_max
    transmittance_min = settings.transmittance_min
    gsplat = _import_gsplat()
    _require_cuda(means)
    if means.dtype != torch.float32:
        raise InputError(f"rasterize(backend='gsplat'): expected float32 tensors, got {means.dtype}")
    for name, value, fixed in (("alpha_min", alpha_min, GSPLAT_ALPHA_MIN),
                               ("transmittance_min", transmittance_min, GSPLAT_TRANSMITTANCE_MIN)):
        if abs(value - fixed) > 1e-12:
            raise InputError(f"rasterize(backend='gsplat'): {name}={value} is not supported; "
                             f"gsplat hard-codes {fixed}")
    if alpha_max != 0.999:
        log.debug("gsplat clamps alpha at 0.999 (alpha_max=%s is not configurable there)", alpha_max)
    device, dtype = means.device, torch.float32
    K, R, t = camera.tensors(dtype=dtype, device=device)
    viewmat = torch.eye(4, dtype=dtype, device=device)
    viewmat[:3, :3] = R
    viewmat[:3, 3] = t
    # gsplat puts pixel centres at (j + 0.5, i + 0.5); ours are at integers.
    Ks = K.clone()
    Ks[0, 2] += 0.5
    Ks[1, 2] += 0.5
    quats = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    backgrounds = torch.as_tensor(background, dtype=dtype, device=device).reshape(1, 3)
    render, alphas, meta = gsplat.rasterization(
        means, quats, scales, opacities, colors,
        viewmats=viewmat[None], Ks=Ks[None], width=camera.width, height=camera.height,
        near_plane=near_mm, far_plane=_FAR_MM, eps2d=eps2d, sh_degree=None,
        packed=False, rasterize_mode="classic", render_mode="RGB+ED", backgrounds=backgrounds,
    )
    screen = meta["means2d"]
    means2d = screen[0] - 0.5
    if screen.requires_grad:
        screen.register_hook(_deliver_screen_grad(means2d))
    radii = meta["radii"][0]
    if radii.dim() == 2:  # gsplat >= 1.5 returns per-axis radii (N, 2)
        radii = radii.max(dim=-1).values
    return RenderOutput(
        image=render[0, ..., :3],
        alpha=alphas[0, ..., 0],
        depth=render[0, ..., 3],
        means2d=means2d,
        radii=radii.to(torch.int32),
        # gsplat evaluates every pixel of every (tile, Gaussian) intersection.
        n_pairs=int(meta["isect_ids"].numel()) * int(meta.get("tile_size", 16)) ** 2
        if "isect_ids" in meta else 0,
    )
