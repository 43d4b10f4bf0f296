"""Preview figures of a synthetic trial (PNG, for a person to look at).

:func:`synthetic_previews` draws them from the files the generator writes (``gt.h5``,
the recording and ``rois.yaml``), in a workflow job of their own: the generator itself
imports no plotting code, so editing a figure reruns no synthesis.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vessel4d.plotting import pyplot, save_png


def synthetic_previews(gt_path: str | os.PathLike, recording: str | os.PathLike,
                       rois_path: str | os.PathLike, views_png: str | os.PathLike | None,
                       deformation_png: str | os.PathLike | None) -> None:
    """Draw the two preview figures of a synthetic trial from its files.

    Parameters
    ----------
    gt_path : path-like
        The trial's ``synthetic-gt`` artifact (``gt.h5``).
    recording : path-like
        Its recording folder; the views shown are the ones recorded at the last
        ground-truth frame of each camera (after a lead-in and the camera's lag).
    rois_path : path-like
        Its ``rois.yaml`` (drawn as circles on the deformation figure).
    views_png : path-like or None
        ``preview_views.png``: the camera views of the last frame (None: skipped).
    deformation_png : path-like or None
        ``preview_deformation.png``: the ground-truth displacement at the last frame on
        the rest surface (None: skipped).
    """
    import yaml

    from vessel4d.io import open_artifact

    with open_artifact(gt_path, "synthetic-gt") as gt:
        names = [str(n) for n in gt.data["cameras/names"].asstr()[()]]
        vertices = gt.data["mesh/vertices"]
        n_frames = vertices.shape[0]
        # Frame 0 is the undeformed phantom, bit for bit (zero displacement added).
        rest, last = vertices[0], vertices[n_frames - 1]
        condition, variant = gt.attrs["condition"], gt.attrs["variant"]
        magnitude_mm = float(gt.attrs["magnitude_mm"])
    if views_png is not None:
        views = recorded_views(recording, names, n_frames - 1)
        plot_views(views, names, views_png,
                   title=f"SYNTHETIC {condition} {magnitude_mm:g} mm, frame {n_frames - 1} "
                         f"({variant})")
    if deformation_png is not None:
        rois = yaml.safe_load(Path(rois_path).read_text(encoding="utf-8"))["rois"]
        plot_deformation(rest, last - rest, rois, deformation_png,
                         title=f"SYNTHETIC ground truth: {condition} {magnitude_mm:g} mm, "
                               f"displacement at the last frame")


def recorded_views(recording: str | os.PathLike, names, frame: int) -> np.ndarray:
    """The views of ground-truth frame ``frame`` as a synthetic recording holds them.

    Parameters
    ----------
    recording : path-like
        Recording folder written by :func:`vessel4d.synthetic.generate.synthesize`
        (either layout; a composite is lossless, so its tiles are the rendered views).
    names : sequence of str
        Cameras, in the order wanted.
    frame : int
        Ground-truth frame; camera c recorded it at recording frame ``frame`` plus the
        lead-in and its lag (``synthetic_sync.gt_frame0_recording_frame``).

    Returns
    -------
    ndarray of uint8, shape (C, H, W, 3)
    """
    from vessel4d.errors import InputError
    from vessel4d.io.recording import read_recording_metadata
    from vessel4d.io.video import VideoStream, read_image, split_tiles

    root = Path(recording)
    meta = read_recording_metadata(root)
    recorded = list(meta["cameras"])
    missing = [n for n in names if n not in recorded]
    if missing:
        raise InputError(f"{root}: cameras {missing} are not in the recording ({recorded})")
    start = meta.get("synthetic_sync", {}).get("gt_frame0_recording_frame",
                                               [0] * len(recorded))
    wanted = {n: int(start[recorded.index(n)]) + int(frame) for n in names}
    if meta["layout"] == "cameras":
        return np.stack([read_image(root / n / f"{wanted[n]:06d}.png") for n in names])
    stream = VideoStream(root / meta["composite"]["file"], fps=meta["fps"])
    views: dict[str, np.ndarray] = {}
    for index, image in enumerate(stream.frames(max(wanted.values()) + 1)):
        tiles = None
        for n in names:
            if wanted[n] == index:
                if tiles is None:
                    tiles = split_tiles(image, meta["composite"]["grid"], meta["view_size_px"],
                                        len(recorded))
                views[n] = tiles[recorded.index(n)]
    if len(views) != len(names):
        raise InputError(f"{root}: the composite ends before frame {max(wanted.values())}")
    return np.stack([views[n] for n in names])


def plot_views(views: np.ndarray, names, path, *, title: str) -> None:
    """The camera views of one frame on a grid.

    Parameters
    ----------
    views : ndarray of uint8, shape (C, H, W, 3)
    names : sequence of str
    path : path-like
        PNG to write.
    title : str
    """
    plt = pyplot()
    n = len(views)
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows + 0.4))
    for k, ax in enumerate(np.ravel(axes)):
        ax.set_axis_off()
        if k < n:
            ax.imshow(views[k], interpolation="nearest")
            ax.set_title(names[k], fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_png(fig, path, 110)
    plt.close(fig)


def plot_deformation(rest_mm: np.ndarray, displacement_mm: np.ndarray, rois, path, *,
                     title: str) -> None:
    """Displacement magnitude on the rest surface in three orthographic views.

    Parameters
    ----------
    rest_mm : ndarray, shape (V, 3)
        Rest vertex positions.
    displacement_mm : ndarray, shape (V, 3)
        Displacement of each vertex at the frame shown.
    rois : list of dict
        ROI definitions (``name``, ``center_mm``, ``radius_mm``), drawn as circles.
    path : path-like
    title : str
    """
    plt = pyplot()
    magnitude = np.linalg.norm(displacement_mm, axis=1)
    vmax = max(float(magnitude.max()), 1e-6)
    span = np.ptp(rest_mm, axis=0) + 4.0
    fig = plt.figure(figsize=(11, 7.5))
    # Top view large; the two side views below it and beside it at the same mm scale.
    grid = fig.add_gridspec(2, 2, width_ratios=[span[0], span[2] * 2.5],
                            height_ratios=[span[1], span[2] * 2.5])
    axes = [fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[1, 0]),
            fig.add_subplot(grid[0, 1])]
    views = (("x", "y", 0, 1, 2), ("x", "z", 0, 2, 1), ("z", "y", 2, 1, 0))
    for k, (ax, (a, b, i, j, depth)) in enumerate(zip(axes, views)):
        order = np.argsort(rest_mm[:, depth])  # draw far side first
        sc = ax.scatter(rest_mm[order, i], rest_mm[order, j], c=magnitude[order], s=2,
                        cmap="viridis", vmin=0, vmax=vmax, linewidths=0)
        step = max(1, len(rest_mm) // 400)
        ax.quiver(rest_mm[::step, i], rest_mm[::step, j], displacement_mm[::step, i],
                  displacement_mm[::step, j], angles="xy", scale_units="xy", scale=1,
                  width=0.002, color="k", alpha=0.6)
        for roi in rois:
            c = roi["center_mm"]
            ax.add_patch(plt.Circle((c[i], c[j]), roi["radius_mm"], fill=False, color="r", lw=1))
            if k == 0:
                ax.annotate(roi["name"], (c[i] + roi["radius_mm"], c[j] + roi["radius_mm"]),
                            color="r", fontsize=9)
        ax.set_xlabel(f"{a} (mm)")
        ax.set_ylabel(f"{b} (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    fig.colorbar(sc, ax=fig.add_subplot(grid[1, 1]), fraction=0.5, aspect=12,
                 label="displacement |u| (mm)")
    fig.axes[3].set_axis_off()
    fig.suptitle(title, fontsize=10)
    save_png(fig, path, 110)
    plt.close(fig)
