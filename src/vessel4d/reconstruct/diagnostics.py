"""Training diagnostics (PSNR per view and frame) and the trajectories export.

All functions take numpy arrays (a CPU torch tensor without grad converts with
``np.asarray``); nothing here imports torch. The preview figure is drawn by
:mod:`vessel4d.reconstruct.preview`, which the reconstruct stage does not import.
"""

from __future__ import annotations

import math

import numpy as np

from vessel4d.errors import InputError

__all__ = ["SOURCE_FORMAT", "psnr", "psnr_table", "trajectories_data"]

#: ``source_format`` attribute of trajectories written by our own 4DGS.
SOURCE_FORMAT = "vessel4d-4dgs"


def _as_unit_float(image, name):
    arr = np.asarray(image)
    if arr.dtype == np.uint8:
        return arr.astype(np.float64) / 255.0
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(f"{name}: expected a float image in [0, 1] or uint8, got dtype "
                         f"{arr.dtype}")
    return arr.astype(np.float64)


def psnr(pred, target, mask=None) -> float:
    """Peak signal-to-noise ratio of an image against its target, in dB.

    ``10 log10(1 / MSE)`` with images in [0, 1] (uint8 images are divided by 255),
    the MSE taken over every pixel and channel, or over the pixels where ``mask`` is
    True (all channels of those pixels).

    Parameters
    ----------
    pred, target : array_like, shape (H, W, 3) or (H, W)
        Rendered and reference images, float in [0, 1] or uint8.
    mask : array_like of bool, shape (H, W), optional
        Pixels to compare (the vessel mask of the view).

    Returns
    -------
    float
        PSNR in dB; ``inf`` for identical images; ``nan`` for an empty mask.
    """
    a = _as_unit_float(pred, "psnr pred")
    b = _as_unit_float(target, "psnr target")
    if a.shape != b.shape:
        raise InputError(f"psnr: pred has shape {a.shape}, target {b.shape}; expected equal shapes")
    err = (a - b) ** 2
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != a.shape[:2]:
            raise InputError(f"psnr: mask has shape {m.shape}, expected {a.shape[:2]}")
        if not m.any():
            return float("nan")
        err = err[m]
    mse = float(err.mean())
    return float("inf") if mse == 0.0 else float(10.0 * math.log10(1.0 / mse))


def _view_stacks(renders, targets, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``renders`` and ``targets`` as arrays of the same (view, frame, height, width, rgb) shape."""
    r, g = np.asarray(renders), np.asarray(targets)
    if r.ndim != 5 or r.shape != g.shape:
        raise InputError(f"{where}: renders {r.shape} and targets {g.shape} must both be "
                         f"(view, frame, height, width, rgb)")
    return r, g


def psnr_table(renders, targets, masks=None, *, view_names=None):
    """PSNR of every view and frame as a tidy table.

    Parameters
    ----------
    renders, targets : array_like, shape (V, T, H, W, 3)
        Rendered and reference views, float in [0, 1] or uint8.
    masks : array_like of bool, shape (V, T, H, W), optional
        Masked PSNR over the vessel pixels of each view and frame.
    view_names : sequence of str, optional, keyword-only
        Names of the V views, stored in a ``view_name`` column.

    Returns
    -------
    pandas.DataFrame
        Columns ``view`` (int), ``frame`` (int), ``psnr_db`` (float) (and
        ``view_name``), one row per view and frame, view-major.
    """
    import pandas as pd

    r, g = _view_stacks(renders, targets, "psnr_table")
    n_views, n_frames = r.shape[:2]
    if masks is not None and np.shape(masks) != r.shape[:4]:
        raise InputError(f"psnr_table: masks have shape {np.shape(masks)}, expected {r.shape[:4]}")
    if view_names is not None and len(view_names) != n_views:
        raise InputError(f"psnr_table: {len(view_names)} view_names for {n_views} views")
    rows = []
    for v in range(n_views):
        for k in range(n_frames):
            m = None if masks is None else np.asarray(masks[v][k])
            row = {"view": v, "frame": k, "psnr_db": psnr(r[v, k], g[v, k], m)}
            if view_names is not None:
                row["view_name"] = str(view_names[v])
            rows.append(row)
    return pd.DataFrame(rows)


def trajectories_data(positions, colors, opacity, scales, time_s, *, valid=None,
                      visibility=None) -> dict:
    """Check and cast a reconstruction for ``write_artifact(path, "trajectories", ...)``.

    Parameters
    ----------
    positions : array_like, shape (T, N, 3)
        Gaussian centres at every frame time (mm, world frame).
    colors : array_like, shape (N, 3)
        RGB in [0, 1] (after the SH-DC / sigmoid activation), t = 0.
    opacity : array_like, shape (N,)
        Opacity in [0, 1] (after the sigmoid).
    scales : array_like, shape (T, N, 3) or (N, 3)
        1-sigma axis lengths (mm, after the exp), per frame or static.
    time_s : array_like, shape (T,)
        Frame times (s), strictly increasing.
    valid : array_like of bool, shape (T, N), optional, keyword-only
        False where a primitive is missing in a frame.
    visibility : array_like, shape (N,), optional, keyword-only
        Each primitive's largest compositing weight ``alpha T`` over the training
        pixels, in [0, 1] (the filter stage's ``min_visibility``).

    Returns
    -------
    dict of str to ndarray
        ``positions``/``colors``/``opacity``/``scales`` float32, ``time_s`` float64
        (and ``valid`` bool, ``visibility`` float32); pass it with ``attrs={"source_format":
        SOURCE_FORMAT}``.

    Raises
    ------
    InputError
        Wrong shapes, NaN/inf, colours or opacity outside [0, 1], non-positive
        scales, times not strictly increasing.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[0] < 1 or pos.shape[1] < 1:
        raise InputError(f"trajectories: positions must be (frame, primitive, xyz) with at least "
                         f"one of each, got shape {pos.shape}")
    n_frames, n_prim = pos.shape[:2]
    col = np.asarray(colors, dtype=np.float64)
    opa = np.asarray(opacity, dtype=np.float64)
    sca = np.asarray(scales, dtype=np.float64)
    tim = np.asarray(time_s, dtype=np.float64)
    expect = {"colors": (col, [(n_prim, 3)]), "opacity": (opa, [(n_prim,)]),
              "scales": (sca, [(n_prim, 3), (n_frames, n_prim, 3)]),
              "time_s": (tim, [(n_frames,)])}
    for name, (arr, shapes) in expect.items():
        if arr.shape not in shapes:
            raise InputError(f"trajectories: {name} has shape {arr.shape}, expected "
                             f"{' or '.join(str(s) for s in shapes)}")
    for name, arr in (("positions", pos), ("colors", col), ("opacity", opa), ("scales", sca),
                      ("time_s", tim)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"trajectories: {name} contains NaN or inf values")
    for name, arr in (("colors", col), ("opacity", opa)):
        if arr.min() < 0.0 or arr.max() > 1.0:
            raise InputError(f"trajectories: {name} must lie in [0, 1] (activated values), got "
                             f"[{arr.min():.4g}, {arr.max():.4g}]")
    if sca.min() <= 0.0:
        raise InputError(f"trajectories: scales must be > 0 mm (exp of the log-scales), got "
                         f"minimum {sca.min():.4g}")
    if n_frames > 1 and np.any(np.diff(tim) <= 0):
        raise InputError("trajectories: time_s must be strictly increasing")
    data = {"positions": pos.astype(np.float32), "colors": col.astype(np.float32),
            "opacity": opa.astype(np.float32), "scales": sca.astype(np.float32),
            "time_s": tim}
    if valid is not None:
        val = np.asarray(valid)
        if val.shape != (n_frames, n_prim) or val.dtype != bool:
            raise InputError(f"trajectories: valid must be bool of shape {(n_frames, n_prim)}, "
                             f"got {val.dtype} {val.shape}")
        data["valid"] = val
    if visibility is not None:
        vis = np.asarray(visibility, dtype=np.float64)
        if vis.shape != (n_prim,) or not np.all(np.isfinite(vis)) or vis.min() < 0 or vis.max() > 1:
            raise InputError(f"trajectories: visibility must be ({n_prim},) in [0, 1], got "
                             f"shape {vis.shape}, range [{np.nanmin(vis):.4g}, {np.nanmax(vis):.4g}]")
        data["visibility"] = vis.astype(np.float32)
    return data
