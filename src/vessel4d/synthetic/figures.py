"""Preview figures of a synthetic trial (PNG, for a person to look at)."""

from __future__ import annotations

import numpy as np

from vessel4d.plotting import pyplot, save_png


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
