"""SAM2 video-predictor segmentation backend.

One view at a time: the user's clicks (a :mod:`vessel4d.io.prompts` file) on one or
more frames are given to SAM 2's video predictor (``build_sam2_video_predictor``,
``init_state``, ``add_new_points_or_box``, ``propagate_in_video``), which propagates
them through the view's frames; the mask of a frame is the union over object ids of
``mask logits > mask_threshold``.

torch and sam2 are optional dependencies (``vessel4d[sam2]``) and are imported only
inside the functions, so ``import vessel4d.segment`` works without them. See
``docs/sam2.md`` for installation, weights and the choices made here.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import logging
import os
import pickle
import tempfile
import warnings
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from tqdm import tqdm

from vessel4d.errors import InputError
from vessel4d.io.prompts import Prompt

log = logging.getLogger("vessel4d")

INSTALL_LINE = ('SAM2_BUILD_CUDA=0 pip install -c constraints.txt '
                '--build-constraint constraints.txt -e ".[sam2]"')

#: JPEG settings of the frame folder handed to ``init_state``: the highest quality and
#: no chroma subsampling, so the only loss is JPEG's quantisation (about 1 grey level).
JPEG_QUALITY = 100
JPEG_SUBSAMPLING = 0  # 4:4:4

_MAX_KEYS_SHOWN = 5


def _import_sam2():
    """Import torch and sam2's builder, or say how to install them."""
    try:
        import torch
        from sam2.build_sam import build_sam2_video_predictor
    except ImportError as exc:
        raise ModuleNotFoundError(
            f"the SAM2 segmentation backend needs the optional dependencies torch and sam2 "
            f"({exc}); install them with:  {INSTALL_LINE}") from exc
    return torch, build_sam2_video_predictor


def resolve_device(device: str):
    """The torch device for ``device`` ("cpu", "cuda" or "cuda:N"), or InputError.

    Raises
    ------
    InputError
        Not a CPU/CUDA device string, or CUDA requested where torch has none.
    """
    torch, _ = _import_sam2()
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise InputError(f"device {device!r}: expected 'cpu', 'cuda' or 'cuda:N'") from None
    if dev.type == "cpu":
        return dev
    if dev.type != "cuda":
        raise InputError(f"device {device!r}: the SAM2 backend runs on 'cpu' or 'cuda[:N]'")
    if not torch.cuda.is_available():
        build = ("a CPU-only build" if torch.version.cuda is None
                 else f"built for CUDA {torch.version.cuda}, but no GPU is visible")
        raise InputError(f"device {device!r} requested but CUDA is not available "
                         f"(torch {torch.__version__}: {build}); use device='cpu' or "
                         f"install a CUDA build of torch")
    if dev.index is not None and dev.index >= torch.cuda.device_count():
        raise InputError(f"device {device!r}: only {torch.cuda.device_count()} CUDA "
                         f"device(s) visible")
    return dev


def bundled_configs() -> list[str]:
    """Names of the model configs shipped inside the sam2 package, sorted.

    Returns
    -------
    list of str
        E.g. ``"configs/sam2.1/sam2.1_hiera_t.yaml"``.
    """
    spec = importlib.util.find_spec("sam2")
    if spec is None or not spec.submodule_search_locations:
        return []
    root = Path(list(spec.submodule_search_locations)[0])
    return sorted(p.relative_to(root).as_posix() for p in (root / "configs").rglob("*.yaml"))


def _build_untrained(model_config: str | os.PathLike):
    """sam2's own builder for ``model_config``, without weights, on the CPU.

    A name is looked up in sam2's bundled configs (sam2 initialises Hydra with its
    package as the config module on import). A path to a YAML file is composed from
    that file's folder: Hydra's global state is swapped for the duration of the call
    and then restored, so sam2's own lookups keep working afterwards.
    """
    _, build_sam2_video_predictor = _import_sam2()
    from hydra.errors import HydraException, MissingConfigException
    from omegaconf.errors import OmegaConfBaseException

    path = Path(model_config)

    def build(name: str):
        # ckpt_path=None: the checkpoint is loaded by _load_checkpoint, which checks it.
        return build_sam2_video_predictor(name, ckpt_path=None, device="cpu", mode="eval")

    try:
        if path.is_file():
            from hydra import initialize_config_dir
            from hydra.core.global_hydra import GlobalHydra
            from hydra.initialize import get_gh_backup, restore_gh_from_backup

            backup = get_gh_backup()
            GlobalHydra.instance().clear()
            try:
                with initialize_config_dir(config_dir=str(path.resolve().parent),
                                           version_base="1.2"):
                    return build(path.name)
            finally:
                restore_gh_from_backup(backup)
        return build(str(model_config))
    except MissingConfigException:
        raise InputError(
            f"model_config {str(model_config)!r}: neither an existing YAML file nor a "
            f"config bundled with sam2 (bundled: {', '.join(bundled_configs())})") from None
    except (HydraException, OmegaConfBaseException, TypeError, KeyError) as exc:
        raise InputError(f"model_config {str(model_config)!r}: not a usable SAM2 model "
                         f"config ({type(exc).__name__}: {exc})") from None


def _first(keys: Sequence[str]) -> str:
    shown = ", ".join(keys[:_MAX_KEYS_SHOWN])
    return shown + (", ..." if len(keys) > _MAX_KEYS_SHOWN else "")


def _load_checkpoint(model, checkpoint: str | os.PathLike, model_config) -> None:
    """Load a ``{"model": state_dict}`` checkpoint strictly, without unpickling objects.

    Raises
    ------
    InputError
        Missing or unreadable file, a file that needs arbitrary unpickling, no
        ``"model"`` state dict, or keys/shapes that do not match ``model``.
    """
    torch, _ = _import_sam2()
    path = Path(checkpoint)
    if not path.is_file():
        raise InputError(f"{path}: SAM2 checkpoint not found")
    try:
        # weights_only: tensors and plain containers only, never user code.
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise InputError(f"{path}: not a weights-only PyTorch checkpoint; refusing to "
                         f"unpickle arbitrary objects ({exc})") from None
    except (RuntimeError, EOFError, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable PyTorch checkpoint ({exc})") from None
    state = payload.get("model") if isinstance(payload, dict) else None
    if not isinstance(state, dict):
        got = sorted(map(str, payload)) if isinstance(payload, dict) else type(payload).__name__
        raise InputError(f"{path}: expected a dict whose 'model' entry is the state dict "
                         f"(the layout of the official SAM 2.1 checkpoints), got {got}")
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    not_tensor = sorted(k for k in state if k in expected and not torch.is_tensor(state[k]))
    reshaped = [f"{k} {tuple(state[k].shape)} vs {tuple(expected[k].shape)}"
                for k in expected
                if k in state and torch.is_tensor(state[k])
                and tuple(state[k].shape) != tuple(expected[k].shape)]
    problems = []
    if missing:
        problems.append(f"{len(missing)} missing keys ({_first(missing)})")
    if unexpected:
        problems.append(f"{len(unexpected)} unexpected keys ({_first(unexpected)})")
    if not_tensor:
        problems.append(f"{len(not_tensor)} non-tensor values ({_first(not_tensor)})")
    if reshaped:
        problems.append(f"{len(reshaped)} shape mismatches, checkpoint vs model "
                        f"({_first(reshaped)})")
    if problems:
        raise InputError(f"{path}: checkpoint does not match model config "
                         f"{str(model_config)!r}: " + "; ".join(problems))
    model.load_state_dict(state, strict=True)


def load_video_predictor(*, checkpoint: str | os.PathLike, model_config: str | os.PathLike,
                         device: str = "cpu"):
    """Build SAM2's video predictor from a config and load a local checkpoint.

    Parameters
    ----------
    checkpoint : path-like
        A ``.pt`` file holding ``{"model": state_dict}`` (the official SAM 2.1
        checkpoints, e.g. ``sam2.1_hiera_tiny.pt``). Read with
        ``torch.load(weights_only=True)`` and loaded strictly.
    model_config : str or path-like
        A config bundled with sam2 (``"configs/sam2.1/sam2.1_hiera_t.yaml"``) or a path
        to a YAML file in the same format. Must describe the checkpoint's model.
    device : str
        ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.

    Returns
    -------
    sam2.sam2_video_predictor.SAM2VideoPredictor
        In eval mode, on ``device``.

    Raises
    ------
    InputError
        Unknown config, unreadable or mismatching checkpoint, unavailable device.
    """
    dev = resolve_device(device)
    if not Path(checkpoint).is_file():  # before spending seconds on building the model
        raise InputError(f"{checkpoint}: SAM2 checkpoint not found")
    model = _build_untrained(model_config)
    _load_checkpoint(model, checkpoint, model_config)
    return model.to(dev).eval()


def _check_frames(frames) -> tuple[int, int, int]:
    shape = tuple(getattr(frames, "shape", ()))
    if (len(shape) != 4 or shape[3] != 3 or shape[0] < 1
            or np.dtype(getattr(frames, "dtype", None)) != np.uint8):
        raise InputError(f"frames: expected a (T, H, W, 3) uint8 RGB array with T >= 1, "
                         f"got shape {shape} dtype {getattr(frames, 'dtype', None)}")
    return shape[0], shape[1], shape[2]


def _check_prompts(prompts: Sequence[Prompt], n_frames: int, height: int, width: int) -> None:
    if not prompts:
        raise InputError("prompts: SAM2 needs at least one prompt for this view")
    seen = set()
    for k, p in enumerate(prompts):
        if not isinstance(p, Prompt):
            raise InputError(f"prompts[{k}]: expected a vessel4d.io.prompts.Prompt, "
                             f"got {type(p).__name__}")
        # Named by frame and object, as the user wrote them in the prompt file.
        where = f"prompt for frame {p.frame}, object {p.object_id}"
        if not 0 <= p.frame < n_frames:
            raise InputError(f"{where}: frame must be in 0..{n_frames - 1} "
                             f"(the view has {n_frames} frames)")
        if (p.frame, p.object_id) in seen:
            raise InputError(f"{where}: given twice; merge the clicks into one prompt")
        seen.add((p.frame, p.object_id))
        # Pixel centres run from 0 to W-1 and half a pixel beyond is still inside the
        # image; a box may also reach the outer image border (e.g. [0, 0, W, H]).
        inside = [_inside(p.points, width - 0.5, height - 0.5)]
        if p.box is not None:
            inside.append(_inside(p.box.reshape(2, 2), float(width), float(height)))
        if not all(inside):
            raise InputError(f"{where}: points/box outside the {width}x{height} px view; "
                             f"prompts are in pixels of the uncropped view")


def _inside(xy: np.ndarray, x_max: float, y_max: float) -> bool:
    return bool(np.all((xy[:, 0] >= -0.5) & (xy[:, 0] <= x_max)
                       & (xy[:, 1] >= -0.5) & (xy[:, 1] <= y_max)))


def _write_jpeg_folder(frames, folder: Path, *, progress: bool) -> None:
    """Frames as ``000000.jpg, ...`` -- the video input ``init_state`` reads."""
    from PIL import Image

    for t in tqdm(range(len(frames)), desc="sam2: frames to JPEG", unit="frame",
                  disable=not progress, leave=False):
        image = np.ascontiguousarray(np.asarray(frames[t], dtype=np.uint8))
        Image.fromarray(image).save(folder / f"{t:06d}.jpg", format="JPEG",
                                    quality=JPEG_QUALITY, subsampling=JPEG_SUBSAMPLING)


@contextlib.contextmanager
def _quiet_sam2():
    """Silence sam2's own progress bars and its per-frame hole-filling warning.

    vessel4d shows its own bars (``progress=``). Without sam2's CUDA extension
    (``SAM2_BUILD_CUDA=0``) sam2 skips the filling of small mask holes and warns at
    every frame; that is logged once per process instead (see docs/sam2.md).
    """
    from unittest import mock

    import sam2.sam2_video_predictor
    import sam2.utils.misc

    silent = functools.partial(tqdm, disable=True)
    with contextlib.ExitStack() as stack, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"(?s).*Skipping the post-processing step")
        for module in (sam2.sam2_video_predictor, sam2.utils.misc):
            stack.enter_context(mock.patch.object(module, "tqdm", silent))
        yield


@functools.lru_cache(maxsize=1)
def _note_missing_extension() -> None:
    """Say once per process what sam2 otherwise warns about at every frame."""
    if importlib.util.find_spec("sam2._C") is None:
        log.info("sam2 has no compiled extension (SAM2_BUILD_CUDA=0): small holes in "
                 "masks are not filled, as in sam2 itself without it")


def _iter_video_logits(predictor, frames, prompts: Sequence[Prompt], *,
                       offload_to_cpu: bool = False,
                       progress: bool = True) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(t, logits)`` for every frame, in propagation order.

    ``logits`` (H, W) float32 is the maximum over objects of SAM2's mask logits at the
    video's resolution, so ``logits > threshold`` is the union of the object masks.
    Forward from the earliest prompt frame to the last frame, then backward from it
    to frame 0 when it is later than 0.
    """
    n_frames, height, width = _check_frames(frames)
    _check_prompts(prompts, n_frames, height, width)
    _note_missing_extension()
    start = min(p.frame for p in prompts)
    with tempfile.TemporaryDirectory(prefix="vessel4d-sam2-") as tmp, _quiet_sam2():
        _write_jpeg_folder(frames, Path(tmp), progress=progress)
        # init_state decodes every frame eagerly (async_loading_frames=False), so the
        # folder can go as soon as it returns.
        state = predictor.init_state(tmp, offload_video_to_cpu=offload_to_cpu,
                                     offload_state_to_cpu=offload_to_cpu)
    with _quiet_sam2():
        for p in sorted(prompts, key=lambda p: (p.frame, p.object_id)):
            predictor.add_new_points_or_box(
                state, frame_idx=int(p.frame), obj_id=int(p.object_id),
                points=np.asarray(p.points, dtype=np.float32) if len(p.points) else None,
                labels=np.asarray(p.labels, dtype=np.int32) if len(p.points) else None,
                box=None if p.box is None else np.asarray(p.box, dtype=np.float32))
        passes = [False] + ([True] if start > 0 else [])
        bar = tqdm(total=n_frames, desc="sam2: propagate", unit="frame",
                   disable=not progress, leave=False)
        done = set()
        with bar:
            for reverse in passes:
                for t, _, mask_logits in predictor.propagate_in_video(
                        state, start_frame_idx=start, reverse=reverse):
                    if t in done:  # the start frame comes again in the backward pass
                        continue
                    done.add(t)
                    bar.update(1)
                    logits = mask_logits.amax(dim=0)[0]  # (n_obj, 1, H, W) -> (H, W)
                    yield int(t), logits.float().cpu().numpy()
        predictor.reset_state(state)


def sam2_video_masks(frames, prompts: Sequence[Prompt], *, checkpoint: str | os.PathLike,
                     model_config: str | os.PathLike, device: str = "cpu",
                     mask_threshold: float = 0.0, offload_to_cpu: bool = False,
                     progress: bool = True) -> np.ndarray:
    """Segment one view with SAM2's video predictor from the user's prompts.

    Parameters
    ----------
    frames : ndarray, shape (T, H, W, 3), uint8
        RGB frames of one view (any array-like indexable per frame, e.g. an h5py
        dataset, works: frames are read one at a time).
    prompts : sequence of Prompt
        This view's prompts (:func:`vessel4d.io.prompts.read_prompts`), points and
        boxes in pixels of these frames; at most one per (frame, object id). Every
        prompted frame is a conditioning frame for the propagation.
    checkpoint : path-like
        Local SAM 2/2.1 checkpoint, ``{"model": state_dict}`` (nothing is downloaded).
    model_config : str or path-like
        sam2 config name (``"configs/sam2.1/sam2.1_hiera_t.yaml"``) or YAML path,
        matching the checkpoint.
    device : str
        ``"cpu"`` (default; slow but everywhere) or ``"cuda"``/``"cuda:N"``.
    mask_threshold : float
        A pixel is vessel where its mask logit exceeds this (0.0 = probability 0.5,
        SAM2's own threshold).
    offload_to_cpu : bool
        Keep the decoded frames (12.6 MB per frame at SAM2's 1024 px) and the
        tracking state in CPU memory rather than on the GPU (sam2's
        ``offload_video_to_cpu``/``offload_state_to_cpu``); no effect on CPU.
    progress : bool
        Show tqdm progress bars.

    Returns
    -------
    ndarray, shape (T, H, W), bool
        Union over object ids of ``logits > mask_threshold`` at every frame:
        propagated forward from the earliest prompt frame to T - 1 and, when that
        frame is not 0, backward from it to frame 0.

    Raises
    ------
    InputError
        Bad frames, prompts outside the view or its frame range, unknown config,
        unreadable or mismatching checkpoint, CUDA requested but unavailable.
    ModuleNotFoundError
        torch or sam2 is not installed (the message gives the install line).
    """
    n_frames, height, width = _check_frames(frames)
    _check_prompts(prompts, n_frames, height, width)
    predictor = load_video_predictor(checkpoint=checkpoint, model_config=model_config,
                                     device=device)
    masks = np.zeros((n_frames, height, width), dtype=bool)
    for t, logits in _iter_video_logits(predictor, frames, prompts,
                                        offload_to_cpu=offload_to_cpu, progress=progress):
        masks[t] = logits > mask_threshold
    log.info("sam2: %d frames of %dx%d px from %d prompts on frames %s; mean mask "
             "coverage %.3f", n_frames, width, height, len(prompts),
             sorted({p.frame for p in prompts}), float(masks.mean()))
    return masks
