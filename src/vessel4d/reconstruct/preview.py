"""Reconstruction preview figure (``reconstruction/preview.png``): target | render | error.

The reconstruct stage writes what the figure shows as ``reconstruction/preview.h5``
(format ``reconstruction-preview``); :func:`reconstruction_preview` draws the PNG from
it in a workflow job of its own (the ``reconstruction_preview`` rule), so the stage
imports no plotting code and editing the figure reruns no reconstruction.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vessel4d.errors import InputError
from vessel4d.reconstruct.diagnostics import _as_unit_float, _view_stacks, psnr

__all__ = ["PREVIEW_TITLE", "preview_grid", "reconstruction_preview"]

#: Title of the workflow's preview figure; ``{preset}`` is the reconstruction preset.
PREVIEW_TITLE = "Reconstruction ({preset}): target | render | error, last frame"


def reconstruction_preview(preview: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Draw ``preview.png`` from a ``reconstruction-preview`` artifact.

    Parameters
    ----------
    preview : path-like
        ``reconstruction/preview.h5`` written by
        :func:`~vessel4d.reconstruct.stage.reconstruct_trial`.
    path : path-like
        Destination PNG: one row per view, target | render | absolute error, with the
        masked PSNR of each view.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from vessel4d.io import read_artifact

    art = read_artifact(preview, "reconstruction-preview")
    # The grid takes (view, frame, ...) stacks: the stored frame is the only one.
    return preview_grid(art["render"][:, None], art["target"][:, None],
                        [str(n) for n in art["view_names"]], path, frame=0,
                        masks=art["mask"][:, None],
                        title=PREVIEW_TITLE.format(preset=art.attrs["preset"]))


def preview_grid(renders, targets, names, path, *, frame: int = 0, title: str = "",
                 masks=None, dpi: int = 150):
    """PNG with one row per view: target | render | absolute error, at one frame.

    Parameters
    ----------
    renders, targets : array_like, shape (V, T, H, W, 3)
        Rendered and reference views, float in [0, 1] or uint8.
    names : sequence of str
        View names (row labels, with the row's PSNR).
    path : path-like
        Destination PNG (written atomically, deterministic bytes).
    frame : int, keyword-only
        Frame shown.
    title : str, keyword-only
        Figure title.
    masks : array_like of bool, shape (V, T, H, W), optional, keyword-only
        When given, the PSNR in the row labels is over the mask pixels.
    dpi : int, keyword-only
        Resolution of the PNG.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from pathlib import Path

    from vessel4d.plotting import pyplot, save_png

    r, g = _view_stacks(renders, targets, "preview_grid")
    n_views, n_frames = r.shape[:2]
    if len(names) != n_views:
        raise InputError(f"preview_grid: {len(names)} names for {n_views} views")
    if not 0 <= int(frame) < n_frames:
        raise InputError(f"preview_grid: frame {frame} out of range 0..{n_frames - 1}")
    plt = pyplot()
    h, w = r.shape[2:4]
    cell = 1.9
    fig, axes = plt.subplots(n_views, 3, figsize=(3 * cell, n_views * cell * h / w + 0.5),
                             squeeze=False)
    for v in range(n_views):
        target = np.clip(_as_unit_float(g[v, frame], "preview target"), 0, 1)
        render = np.clip(_as_unit_float(r[v, frame], "preview render"), 0, 1)
        error = np.abs(render - target).mean(axis=2)
        m = None if masks is None else np.asarray(masks[v][frame])
        value = psnr(render, target, m)
        panels = ((target, "target", {}), (render, "render", {}),
                  (error, "|error|", {"cmap": "magma", "vmin": 0.0, "vmax": 1.0}))
        for ax, (img, label, kw) in zip(axes[v], panels):
            ax.imshow(img, interpolation="nearest", **kw)
            ax.set_xticks([])
            ax.set_yticks([])
            if v == 0:
                ax.set_title(label)
        axes[v, 0].set_ylabel(f"{names[v]}\n{value:.2f} dB", fontsize=8)
    fig.suptitle(title or f"frame {int(frame)}")
    fig.tight_layout()
    save_png(fig, path, dpi)
    plt.close(fig)
    return Path(path)
