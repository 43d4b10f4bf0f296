"""Paper figures (PNG) of the validation and analysis results.

Every function takes arrays (the caller reads the artifacts) and writes exactly one
PNG, atomically. Output is deterministic: the same inputs give a byte-identical
file (no timestamp or software tag in the PNG, fixed layout, stable draw order).
Figures are sized for a printed page (at most about 7.5 in wide, fonts >= 8 pt), so
they stay readable when placed at 100 % in a double-column layout.

Figures of synthetic data carry ``"SYNTHETIC: "`` in front of their title
(``synthetic=True``, the default), so that a preview can never be mistaken for a
result on the physical phantom.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from vessel4d.errors import InputError
from vessel4d.plotting import (AXIS_NAMES, DPI, RC_PARAMS, plane_axes, projection_axes, pyplot,
                               save_png, title as plot_title)
from vessel4d.validation.agreement import bland_altman, linear_agreement

__all__ = [
    "plot_agreement",
    "plot_condition_timeseries",
    "plot_graph_maps",
    "plot_heatmaps",
    "plot_regional_bars",
    "plot_regional_response",
    "plot_roi_timeseries",
    "plot_stress_histogram",
]

_PAGE_WIDTH_IN = 7.2  # a double-column figure
#: Markers of plot_agreement's ``shape`` categories, in order (filled, distinct at 22 pt^2).
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


# ----------------------------------------------------------------------- helpers


def fmt3(value: float, *, trailing_zeros: bool = True) -> str:
    """``value`` with 3 significant digits (``1.90``, ``0.0280``, ``123``, ``n/a``).

    ``trailing_zeros=False`` drops trailing zeros (``1.9``, ``0.028``) where space
    is short.
    """
    value = float(value)
    if not math.isfinite(value):
        return "n/a"
    if not trailing_zeros:
        return f"{value:.3g}"
    text = f"{value:#.3g}"
    # '#' keeps trailing zeros (1.90) but leaves a bare point on integers (123.).
    return text.rstrip(".") if "e" not in text else text


def _num(value: float, *, trailing_zeros: bool = True) -> str:
    # fmt3 with a typographic minus, as on the tick labels.
    return fmt3(value, trailing_zeros=trailing_zeros).replace("-", "\u2212")


def _vector(values, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1:
        raise InputError(f"{name} must be a 1-D array, got shape {arr.shape}")
    return arr


def _text_width_in(texts, fontsize: float) -> float:
    """Width in inches of the widest of ``texts`` as rendered at ``fontsize`` pt."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(dpi=100)
    renderer = FigureCanvasAgg(fig).get_renderer()
    widest = 0.0
    for text in texts:
        artist = fig.text(0, 0, text, fontsize=fontsize)
        widest = max(widest, artist.get_window_extent(renderer).width / fig.dpi)
        artist.remove()
    return widest


def _text_color(rgba) -> str:
    # Relative luminance decides black or white annotation text for contrast.
    r, g, b = rgba[:3]
    return "black" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.5 else "white"


def _overlap(a, b) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return w * h if w > 0 and h > 0 else 0.0


#: Axes corners a text box or legend may sit in: (x, y, ha, va, legend loc).
_CORNERS = ((0.03, 0.97, "left", "top", "upper left"),
            (0.97, 0.03, "right", "bottom", "lower right"),
            (0.97, 0.97, "right", "top", "upper right"),
            (0.03, 0.03, "left", "bottom", "lower left"))


def _points_under(extent, centres, r: float) -> int:
    x0, y0, x1, y1 = extent
    return int(np.sum((centres[:, 0] + r > x0) & (centres[:, 0] - r < x1)
                      & (centres[:, 1] + r > y0) & (centres[:, 1] - r < y1)))


def _clear_corners(fig, ax, x, y, box, legend, *, marker_pt: float = 3.0) -> None:
    """Move ``box`` (an axes-fraction text) and then ``legend`` to the corners of ``ax``
    that cover the fewest scatter points (ties: the order of :data:`_CORNERS`), so that
    neither hides data. Deterministic."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    centres = ax.transData.transform(np.column_stack([x, y]))
    r = marker_pt * fig.dpi / 72.0

    def covered(artist):
        return _points_under(artist.get_window_extent(renderer).extents, centres, r)

    counts = []
    for bx, by, ha, va, _ in _CORNERS:
        box.set_position((bx, by))
        box.set_ha(ha)
        box.set_va(va)
        counts.append(covered(box))
    best = int(np.argmin(counts))
    bx, by, ha, va, _ = _CORNERS[best]
    box.set_position((bx, by))
    box.set_ha(ha)
    box.set_va(va)
    counts = {}
    for k, corner in enumerate(_CORNERS):
        if k != best:
            legend.set_loc(corner[4])
            counts[k] = covered(legend)
    legend.set_loc(_CORNERS[min(counts, key=lambda k: (counts[k], k))][4])


def _place_point_labels(fig, ax, x, y, labels, *, obstacles=(), fontsize: float = 8,
                        marker_pt: float = 3.0) -> None:
    """Label scatter points, choosing per label the offset that overlaps least.

    The figure layout is computed first and then frozen, so the pixel boxes used
    here are the ones that end up in the file. Candidates are the 8 compass
    directions at growing distances (far ones get a leader line); the cost is the
    overlap with labels placed so far, other points, ``obstacles`` (pixel extents)
    and the outside of the axes, plus a small price for distance. Greedy and in
    input order, hence deterministic.
    """
    fig.canvas.draw()
    fig.set_layout_engine("none")
    renderer = fig.canvas.get_renderer()
    px = fig.dpi / 72.0
    centres = ax.transData.transform(np.column_stack([x, y]))
    r = marker_pt * px
    point_boxes = [(cx - r, cy - r, cx + r, cy + r) for cx, cy in centres]
    frame = ax.bbox.extents
    placed = [tuple(o) for o in obstacles]
    candidates = []
    for dist in (4.0, 9.0, 16.0, 25.0, 36.0):
        for ang in range(0, 360, 45):
            c, s = math.cos(math.radians(ang)), math.sin(math.radians(ang))
            ha = "left" if c > 0.3 else "right" if c < -0.3 else "center"
            va = "bottom" if s > 0.3 else "top" if s < -0.3 else "center"
            candidates.append((dist * c, dist * s, ha, va, dist))
    for k, label in enumerate(labels):
        probe = ax.text(0, 0, label, fontsize=fontsize)
        extent = probe.get_window_extent(renderer)
        probe.remove()
        w, h = extent.width, extent.height
        best = None
        for dx, dy, ha, va, dist in candidates:
            ax0 = centres[k, 0] + dx * px
            ay0 = centres[k, 1] + dy * px
            x0 = {"left": ax0, "right": ax0 - w, "center": ax0 - w / 2}[ha]
            y0 = {"bottom": ay0, "top": ay0 - h, "center": ay0 - h / 2}[va]
            box = (x0, y0, x0 + w, y0 + h)
            cost = 10.0 * sum(_overlap(box, p) for p in placed)
            cost += 10.0 * sum(_overlap(box, p) for j, p in enumerate(point_boxes) if j != k)
            cost += 40.0 * (w * h - _overlap(box, frame))  # text leaving the axes is worst
            cost += 0.02 * dist * w * h
            if best is None or cost < best[0] - 1e-9:
                best = (cost, dx, dy, ha, va, dist, box)
        _, dx, dy, ha, va, dist, box = best
        leader = ({"arrowstyle": "-", "lw": 0.4, "color": "0.55", "shrinkA": 0,
                   "shrinkB": marker_pt} if dist > 8 else None)
        ax.annotate(label, (x[k], y[k]), xytext=(dx, dy), textcoords="offset points",
                    ha=ha, va=va, fontsize=fontsize, color="0.15", arrowprops=leader,
                    zorder=4)
        placed.append(box)


# ------------------------------------------------------------------- agreement


def agreement_stats(reference, measured, *, ddof: int = 0) -> dict:
    """OLS fit and Bland-Altman statistics of ``measured`` against ``reference``.

    Parameters
    ----------
    reference, measured : array_like, shape (n,)
        Paired values (GT and reconstruction), same unit.
    ddof : int
        Delta degrees of freedom of the SD of the differences (paper: 0).

    Returns
    -------
    stats : dict
        ``slope``, ``intercept`` (unit of the data), ``r2`` of the OLS line
        ``measured = slope * reference + intercept``; ``bias`` = mean(measured -
        reference), ``sd`` of the differences, ``lower``/``upper`` = bias -/+ 1.96 sd
        (limits of agreement); ``n``.
    """
    x = _vector(reference, "reference")
    y = _vector(measured, "measured")
    if x.shape != y.shape:
        raise InputError(f"reference and measured must have the same length, "
                         f"got {x.size} and {y.size}")
    if x.size < 2:
        raise InputError(f"agreement needs at least 2 pairs, got {x.size}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise InputError("reference and measured must be finite")
    if not 0 <= int(ddof) < x.size:
        raise InputError(f"ddof must be in [0, n) = [0, {x.size}), got {ddof}")
    if np.ptp(x) == 0:
        raise InputError("reference values are all equal: no regression line")
    try:
        slope, intercept, r2 = linear_agreement(x, y)
    except ValueError:
        # measured is constant (reference was checked above): a flat line, R^2 undefined
        slope, intercept, r2 = 0.0, float(y.mean()), float("nan")
    bias, lower, upper = bland_altman(x, y, ddof=int(ddof))
    return {"slope": slope, "intercept": intercept, "r2": r2, "bias": bias,
            "sd": (upper - bias) / 1.96, "lower": lower, "upper": upper,
            "n": int(x.size)}


def plot_agreement(reference, measured, labels, path, *, quantity: str, unit: str,
                   ddof: int = 0, title: str, hue=None, shape=None, synthetic: bool = True,
                   dpi: int = DPI) -> dict:
    """Correlation and Bland-Altman panels of reconstruction against ground truth.

    Parameters
    ----------
    reference : array_like, shape (n,)
        Ground-truth values (e.g. ROI displacement per condition), in ``unit``.
    measured : array_like, shape (n,)
        Reconstructed ("Ours") values of the same pairs, in ``unit``.
    labels : sequence of str, length n, or None
        Point labels (e.g. ``"R1 3mm"``) placed with leader lines; None draws no
        labels.
    hue, shape : sequence of str, length n, optional
        Categories of each point (e.g. its ROI and its pull), drawn as a colour and a
        marker in both panels with one legend below them: every point identifiable
        without text on the plot (the clean static figure; pass ``labels=None``).
    path : path-like
        PNG to write.
    quantity : str
        Name of the quantity for the axis labels (e.g. ``"Displacement"``).
    unit : str
        Unit of the values (e.g. ``"mm"``).
    ddof : int
        Delta degrees of freedom of the SD of the differences (paper: 0).
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    dpi : int
        Resolution of the PNG.

    Returns
    -------
    stats : dict
        See :func:`agreement_stats`: ``slope``, ``intercept``, ``r2``, ``bias``,
        ``sd``, ``lower``, ``upper``, ``n``.

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on mismatched lengths, fewer than 2
        pairs, non-finite values or a bad ``ddof``.
    """
    stats = agreement_stats(reference, measured, ddof=ddof)
    x = np.asarray(reference, dtype=np.float64)
    y = np.asarray(measured, dtype=np.float64)
    if labels is not None:
        labels = [str(s) for s in labels]
        if len(labels) != x.size:
            raise InputError(f"labels must have one entry per pair ({x.size}), "
                             f"got {len(labels)}")
    categories = {}
    for name, values in (("hue", hue), ("shape", shape)):
        if values is not None:
            values = [str(v) for v in values]
            if len(values) != x.size:
                raise InputError(f"{name} must have one entry per pair ({x.size}), "
                                 f"got {len(values)}")
            categories[name] = values
    hues = list(dict.fromkeys(categories.get("hue", [""])))
    shapes = list(dict.fromkeys(categories.get("shape", [""])))
    if len(shapes) > len(_MARKERS):
        raise InputError(f"shape has {len(shapes)} categories; at most {len(_MARKERS)} "
                         "markers are distinguishable")
    point_hue = np.array(categories.get("hue", [""] * x.size))
    point_shape = np.array(categories.get("shape", [""] * x.size))

    def scatter(ax, px, py):
        """The points, one call per (hue, shape) category so each gets its own style."""
        for h, hue_name in enumerate(hues):
            for m, shape_name in enumerate(shapes):
                sel = (point_hue == hue_name) & (point_shape == shape_name)
                if sel.any():
                    ax.scatter(px[sel], py[sel], s=22, marker=_MARKERS[m],
                               color=f"C{h % 10}" if categories.get("hue") else "C0",
                               edgecolors="white", linewidths=0.4, zorder=3)

    plt = pyplot()
    with plt.rc_context(RC_PARAMS):
        fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(_PAGE_WIDTH_IN, 3.5 + 0.35 * bool(categories)),
                                         dpi=dpi, layout="constrained")
        try:
            # (A) correlation, on a square frame so the identity line is the diagonal.
            lo = min(x.min(), y.min())
            hi = max(x.max(), y.max())
            pad = 0.08 * (hi - lo) if hi > lo else 1.0
            lim = (lo - pad, hi + pad)
            ax_a.plot(lim, lim, ls="--", color="0.5", lw=1.0, label="identity", zorder=1)
            fit = np.array(lim)
            ax_a.plot(fit, stats["slope"] * fit + stats["intercept"], color="C3", lw=1.2,
                      label="OLS fit", zorder=2)
            scatter(ax_a, x, y)
            ax_a.set_xlim(lim)
            ax_a.set_ylim(lim)
            ax_a.set_aspect("equal", adjustable="box")
            # A dimensionless quantity ("-") labels its axes "(-)" but not its numbers.
            value_unit = "" if unit in ("", "-", "1") else f" {unit}"
            ax_a.set_xlabel(f"{quantity} GT ({unit})")
            ax_a.set_ylabel(f"{quantity} Ours ({unit})")
            ax_a.set_title("(A) Correlation", loc="left")
            r2 = "n/a" if not math.isfinite(stats["r2"]) else f"{stats['r2']:.3f}"
            box = ax_a.text(
                0.03, 0.97,
                f"slope = {_num(stats['slope'])}\n"
                f"intercept = {_num(stats['intercept'])}{value_unit}\n"
                f"$R^2$ = {r2}   (n = {stats['n']})",
                transform=ax_a.transAxes, ha="left", va="top", fontsize=8,
                bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.7", "alpha": 0.9},
                zorder=5)
            legend = ax_a.legend(loc="lower right", frameon=True, framealpha=0.9)
            _clear_corners(fig, ax_a, x, y, box, legend)

            # (B) Bland-Altman.
            mean_pair = 0.5 * (x + y)
            diff = y - x
            scatter(ax_b, mean_pair, diff)
            lines = (("bias", stats["bias"], "-", "C3"),
                     ("+1.96 SD", stats["upper"], "--", "0.35"),
                     ("\u22121.96 SD", stats["lower"], "--", "0.35"))
            for name, value, ls, color in lines:
                ax_b.axhline(value, ls=ls, color=color, lw=1.0, zorder=2)
            span = max(stats["upper"], diff.max()) - min(stats["lower"], diff.min())
            span = span if span > 0 else 1.0
            ax_b.set_ylim(min(stats["lower"], diff.min()) - 0.12 * span,
                          max(stats["upper"], diff.max()) + 0.18 * span)
            ax_b.margins(x=0.08)
            # Values beside the frame, never on top of a data point.
            for name, value, ls, color in lines:
                ax_b.annotate(f"{name}\n{_num(value)}{value_unit}", (1.0, value),
                              xycoords=("axes fraction", "data"), xytext=(3, 0),
                              textcoords="offset points", ha="left", va="center",
                              fontsize=8, color=color, annotation_clip=False)
            ax_b.set_xlabel(f"{quantity}, mean of GT and Ours ({unit})")
            ax_b.set_ylabel(f"{quantity}, Ours \u2212 GT ({unit})")
            ax_b.set_title(f"(B) Bland\u2013Altman (SD with ddof = {int(ddof)})", loc="left")
            fig.suptitle(plot_title(title, synthetic))
            if categories:
                from matplotlib.lines import Line2D
                handles = [Line2D([], [], ls="", marker="o", color=f"C{h % 10}", label=name)
                           for h, name in enumerate(hues) if categories.get("hue")]
                handles += [Line2D([], [], ls="", marker=_MARKERS[m], color="0.35", label=name)
                            for m, name in enumerate(shapes) if categories.get("shape")]
                fig.legend(handles=handles, loc="outside lower center",
                           ncols=min(len(handles), 10), frameon=False, handletextpad=0.2,
                           columnspacing=1.0)
            if labels is not None:
                fig.canvas.draw()
                renderer = fig.canvas.get_renderer()
                obstacles = [box.get_window_extent(renderer).extents,
                             legend.get_window_extent(renderer).extents]
                _place_point_labels(fig, ax_a, x, y, labels, obstacles=obstacles)
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)
    return stats


# -------------------------------------------------------------------- heatmaps


def plot_heatmaps(conditions, matrices, path, *, title: str, synthetic: bool = True,
                  cmap: str = "viridis", dpi: int = DPI) -> None:
    """Cross-condition matrices (reconstruction x GT), one annotated panel each.

    Parameters
    ----------
    conditions : sequence of str, length n
        Condition labels (e.g. ``["1 mm", ..., "5 mm"]``).
    matrices : mapping of str to array_like, shape (n, n)
        Panel name (units inside it, e.g. ``"CD (mm)"``) -> matrix whose entry
        ``[i, j]`` compares the reconstruction of condition i with the GT of
        condition j. Panels are drawn in mapping order. NaN cells show ``n/a``.
    path : path-like
        PNG to write.
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    cmap : str
        Matplotlib colormap of every panel.
    dpi : int
        Resolution of the PNG.

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) if there are no matrices or a matrix
        is not (n, n).
    """
    conditions = [str(c) for c in conditions]
    n = len(conditions)
    if n == 0:
        raise InputError("conditions must not be empty")
    if not isinstance(matrices, Mapping) or len(matrices) == 0:
        raise InputError("matrices must be a non-empty mapping name -> (n, n) array")
    mats = {}
    for name, m in matrices.items():
        arr = np.asarray(m, dtype=np.float64)
        if arr.shape != (n, n):
            raise InputError(f"matrix {name!r} must be ({n}, {n}) for {n} conditions, "
                             f"got {arr.shape}")
        mats[str(name)] = arr
    texts = {name: [[_num(v, trailing_zeros=False) for v in row] for row in arr]
             for name, arr in mats.items()}
    # A cell must hold its widest number at 8 pt, with a margin.
    widest = _text_width_in([t for rows_ in texts.values() for row in rows_ for t in row], 8)
    cell = max(0.3, widest + 0.07)
    panel_w = max(n * cell, 1.3)
    gap = 0.15  # between panels; only the first column carries row labels
    ylab_w = _text_width_in(conditions, 8) + 0.45
    npanel = len(mats)
    # Side by side while they fit on the page width (7.5 in), else wrapped into rows.
    ncols = npanel
    while ncols > 1 and ylab_w + ncols * panel_w + (ncols - 1) * gap + 0.1 > 7.5:
        ncols -= 1
    nrows = math.ceil(npanel / ncols)
    figsize = (ylab_w + ncols * panel_w + (ncols - 1) * gap + 0.1,
               nrows * (n * cell + 1.4) + 0.3)
    plt = pyplot()
    import matplotlib.colors as mcolors

    with plt.rc_context(RC_PARAMS):
        fig, axs = plt.subplots(nrows, ncols, figsize=figsize, dpi=dpi,
                                layout="constrained", squeeze=False)
        try:
            for k, ax in enumerate(axs.ravel()):
                if k >= npanel:
                    ax.set_axis_off()
                    continue
                name, arr = list(mats.items())[k]
                finite = arr[np.isfinite(arr)]
                vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0, 1)
                if vmax <= vmin:
                    vmax = vmin + 1.0
                norm = mcolors.Normalize(vmin=vmin, vmax=vmax)
                colormap = plt.get_cmap(cmap).with_extremes(bad="0.85")
                image = ax.imshow(np.ma.masked_invalid(arr), cmap=colormap, norm=norm,
                                  interpolation="nearest", aspect="equal")
                for i in range(n):
                    for j in range(n):
                        v = arr[i, j]
                        color = _text_color(colormap(norm(v))) if np.isfinite(v) else "black"
                        ax.text(j, i, texts[name][i][j], ha="center", va="center",
                                fontsize=8, color=color)
                # Column labels on top, like a table header; the colour bar goes below.
                ax.xaxis.tick_top()
                ax.xaxis.set_label_position("top")
                ax.set_xticks(range(n), conditions)
                ax.set_yticks(range(n), conditions)
                ax.tick_params(length=2)
                ax.set_xlabel("GT condition")
                if k % ncols == 0:
                    ax.set_ylabel("Reconstruction condition")
                else:
                    ax.tick_params(labelleft=False)
                ax.set_title(name)
                fig.colorbar(image, ax=ax, location="bottom", label=name, shrink=0.95,
                             aspect=18, pad=0.03)
            fig.suptitle(plot_title(title, synthetic))
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


# ------------------------------------------------------------------ graph maps


def _check_panel(k: int, panel) -> tuple:
    if not isinstance(panel, Mapping):
        raise InputError(f"panel {k} must be a dict, got {type(panel).__name__}")
    missing = {"points", "edges"} - set(panel)
    if missing:
        raise InputError(f"panel {k} lacks {sorted(missing)}")
    has_v = panel.get("vertex_values") is not None
    has_e = panel.get("edge_values") is not None
    if has_v == has_e:
        raise InputError(f"panel {k} needs exactly one of 'vertex_values' and "
                         f"'edge_values'")
    points = np.asarray(panel["points"], dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"panel {k}: points must be (K, 3) in mm, got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise InputError(f"panel {k}: points must be finite")
    edges = np.asarray(panel["edges"])
    if edges.size == 0:
        edges = edges.reshape(0, 2)
    if edges.ndim != 2 or edges.shape[1] != 2 or not np.issubdtype(edges.dtype, np.integer):
        raise InputError(f"panel {k}: edges must be an integer (E, 2) array, "
                         f"got {edges.dtype} {edges.shape}")
    if edges.size and (edges.min() < 0 or edges.max() >= len(points)):
        raise InputError(f"panel {k}: edge indices must be in [0, K) = [0, {len(points)})")
    rest = panel.get("rest_points")
    if rest is not None:
        rest = np.asarray(rest, dtype=np.float64)
        if rest.shape != points.shape or not np.all(np.isfinite(rest)):
            raise InputError(f"panel {k}: rest_points must be finite and shaped like "
                             f"points {points.shape}, got {rest.shape}")
    kind = "vertex" if has_v else "edge"
    values = np.asarray(panel[f"{kind}_values"], dtype=np.float64)
    expected = len(points) if kind == "vertex" else len(edges)
    letter = "K" if kind == "vertex" else "E"
    if values.shape != (expected,):
        raise InputError(f"panel {k}: {kind}_values must have shape ({letter},) = "
                         f"({expected},), got {values.shape}")
    if np.any(values < 0):
        raise InputError(f"panel {k}: {kind}_values must be >= 0 (magnitudes)")
    return str(panel.get("title", "")), points, edges.astype(np.int64), values, kind, rest


def plot_graph_maps(panels, path, *, quantity: str, unit: str, vmax: float | None = None,
                    axes="auto", title: str, synthetic: bool = True,
                    ncols: int | None = None, cmap: str = "viridis",
                    dpi: int = DPI) -> None:
    """Edge-graph maps coloured by a per-edge or per-vertex magnitude, shared scale.

    Parameters
    ----------
    panels : sequence of dict
        One dict per panel: ``"title"`` (str), ``"points"`` (K, 3) vertex positions
        in mm, ``"edges"`` (E, 2) int vertex index pairs, and exactly one of
        ``"vertex_values"`` (K,) or ``"edge_values"`` (E,), >= 0, in ``unit``
        (NaN values are not drawn). Edge values colour the edges; vertex values
        colour the vertices and, under them, each edge by the mean of its two
        vertices' values (a dense mesh then reads as a coloured surface, not as grey
        lines over coloured dots). Optional ``"rest_points"`` (K, 3) in mm: the
        same graph at rest, drawn in light grey under it (a map at a deformed frame
        then shows how far the geometry moved).
    path : path-like
        PNG to write.
    quantity : str
        Name for the colour bar (e.g. ``"|u|"`` or ``"stress proxy |σ_e|"``).
    unit : str
        Unit of the values (e.g. ``"mm"``, ``"MPa"``).
    vmax : float or None
        Top of the shared colour scale [0, vmax]; None takes the maximum over all
        panels. Larger values saturate (the colour bar then shows an arrow).
    axes : pair of int or "auto"
        World axes projected onto the page x and y. ``"auto"`` (default): the pair
        whose plane is nearest the best-fit plane of every panel's points
        (:func:`vessel4d.plotting.plane_axes`), so the vessel is seen face on whichever
        way it lies in the world frame.
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    ncols : int or None
        Panels per row; None puts up to 5 in one row and wraps more into rows of
        equal length.
    cmap : str
        Matplotlib colormap.
    dpi : int
        Resolution of the PNG.

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on a malformed panel (e.g. values
        whose length is not K or E), bad ``axes``, ``ncols`` or ``vmax``.
    """
    if len(panels) == 0:
        raise InputError("panels must not be empty")
    checked = [_check_panel(k, p) for k, p in enumerate(panels)]
    a, b = projection_axes(axes, np.concatenate([p for _, p, _, _, _, _ in checked]))
    n = len(checked)
    # One mm scale for every panel: the union box of all graphs.
    allpts = np.concatenate([q[:, [a, b]] for _, p, _, _, _, rest in checked
                             for q in (p, rest) if q is not None])
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    pad = np.maximum(0.04 * (hi - lo).max(), 0.5)
    lo, hi = lo - pad, hi + pad
    aspect = float((hi[1] - lo[1]) / (hi[0] - lo[0]))  # panel height / width
    if ncols is None:
        if aspect < 0.35:
            # A graph much wider than tall is unreadable in a narrow column: stack.
            ncols = 1
        else:
            rows = math.ceil(n / 5)
            ncols = math.ceil(n / rows)
    ncols = int(ncols)
    if ncols < 1:
        raise InputError(f"ncols must be >= 1, got {ncols}")
    ncols = min(ncols, n)
    rows = math.ceil(n / ncols)
    if vmax is None:
        maxima = [np.nanmax(v) for _, _, _, v, _, _ in checked if np.any(np.isfinite(v))]
        vmax = max(maxima) if maxima else 0.0
        # All-zero data still needs a non-degenerate scale; zero stays the low colour.
        vmax = float(vmax) if vmax > 0 else 1.0
    elif not (math.isfinite(vmax) and vmax > 0):
        raise InputError(f"vmax must be finite and > 0, got {vmax}")
    vmax = float(vmax)
    saturated = any(np.nanmax(v, initial=0.0) > vmax for _, _, _, v, _, _ in checked)

    # Panel size in inches: as wide as the page allows, no taller than 4 in.
    panel_w = min((_PAGE_WIDTH_IN - 1.1) / ncols, 3.0 if ncols > 1 else 6.1)
    if panel_w * aspect > 4.0:
        panel_w = 4.0 / aspect
    # The frame is narrower than its cell by the tick labels (~0.35 in).
    panel_h = max((panel_w - 0.35) * aspect, 0.35)
    # A short figure cannot hold an upright colour-bar label: put the bar below.
    below = rows * (panel_h + 0.55) < 1.9
    figsize = (panel_w * ncols + (0.7 if below else 1.1),
               rows * (panel_h + 0.55) + 0.6 + (0.75 if below else 0.0))

    plt = pyplot()
    import matplotlib.colors as mcolors
    from matplotlib.collections import LineCollection
    from matplotlib.ticker import MaxNLocator

    norm = mcolors.Normalize(vmin=0.0, vmax=vmax)
    colormap = plt.get_cmap(cmap)
    with plt.rc_context(RC_PARAMS):
        fig, axs = plt.subplots(rows, ncols, figsize=figsize, dpi=dpi, layout="constrained",
                                squeeze=False, sharex=True, sharey=True)
        try:
            used = []
            for k, ax in enumerate(axs.ravel()):
                if k >= n:
                    ax.set_axis_off()
                    continue
                used.append(ax)
                name, points, edges, values, kind, rest = checked[k]
                xy = points[:, [a, b]]
                if rest is not None:
                    ax.add_collection(LineCollection(rest[:, [a, b]][edges], colors="0.86",
                                                     linewidths=0.5, capstyle="round"))
                if kind == "edge":
                    # Hot edges last, so a hotspot is not hidden under cold edges.
                    order = np.argsort(values, kind="stable")
                    lc = LineCollection(xy[edges[order]], array=values[order], cmap=colormap,
                                        norm=norm, linewidths=0.6, capstyle="round")
                    ax.add_collection(lc)
                else:
                    along = values[edges].mean(axis=1)
                    drawn = np.isfinite(along)
                    order = np.argsort(along[drawn], kind="stable")
                    ax.add_collection(LineCollection(
                        xy[edges[drawn][order]], array=along[drawn][order], cmap=colormap,
                        norm=norm, linewidths=0.5, capstyle="round"))
                    order = np.argsort(values, kind="stable")
                    ax.scatter(xy[order, 0], xy[order, 1], c=values[order], cmap=colormap,
                               norm=norm, s=4, linewidths=0, plotnonfinite=False)
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(lo[1], hi[1])
                ax.set_aspect("equal", adjustable="box")
                ax.set_title(name)
                # Few ticks: panels can be short, and 8 pt labels must not collide.
                ax.xaxis.set_major_locator(MaxNLocator(5 if panel_w > 2.5 else 3))
                ax.yaxis.set_major_locator(MaxNLocator(max(2, min(5, int(panel_h / 0.3)))))
                if k // ncols == rows - 1 or k + ncols >= n:
                    ax.set_xlabel(f"{AXIS_NAMES[a]} (mm)")
                    ax.tick_params(labelbottom=True)
                if k % ncols == 0:
                    ax.set_ylabel(f"{AXIS_NAMES[b]} (mm)")
            mappable = plt.cm.ScalarMappable(norm=norm, cmap=colormap)
            fig.colorbar(mappable, ax=used, label=f"{quantity} ({unit})",
                         extend="max" if saturated else "neither",
                         location="bottom" if below else "right",
                         shrink=0.6 if below else 0.9, aspect=30 if below else 20)
            fig.suptitle(plot_title(title, synthetic))
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


# ------------------------------------------------------------ stress histogram


def plot_stress_histogram(values_mpa, path, *, title: str, synthetic: bool = True,
                          bins: int = 60, dpi: int = DPI) -> dict:
    """Histogram of stress-proxy magnitudes ``|sigma_e|`` with a log count axis.

    Parameters
    ----------
    values_mpa : array_like, any shape (e.g. (E,) or (T, E))
        ``|sigma_e|`` in MPa (>= 0, finite), flattened. A relative, surface-based
        comparative metric, not absolute wall stress.
    path : path-like
        PNG to write.
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    bins : int
        Number of equal-width bins over [0, max].
    dpi : int
        Resolution of the PNG.

    Returns
    -------
    stats : dict
        ``median``, ``p90`` (90th percentile, linear interpolation) and ``max``,
        in MPa.

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on empty, negative or non-finite
        values or ``bins < 1``.
    """
    v = np.asarray(values_mpa, dtype=np.float64).ravel()
    if v.size == 0:
        raise InputError("values_mpa must not be empty")
    if not np.all(np.isfinite(v)):
        raise InputError("values_mpa must be finite")
    if np.any(v < 0):
        raise InputError("values_mpa must be magnitudes |sigma_e| >= 0 (MPa)")
    if int(bins) < 1:
        raise InputError(f"bins must be >= 1, got {bins}")
    stats = {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
             "max": float(v.max())}
    plt = pyplot()
    with plt.rc_context(RC_PARAMS):
        fig, ax = plt.subplots(figsize=(3.5, 2.8), dpi=dpi, layout="constrained")
        try:
            top = stats["max"] if stats["max"] > 0 else 1.0
            ax.hist(v, bins=int(bins), range=(0.0, top), log=True, color="0.55",
                    edgecolor="none")
            for key, name, ls, color in (("median", "median", "--", "C0"),
                                         ("p90", "p90", "-.", "C1"),
                                         ("max", "max", ":", "C3")):
                ax.axvline(stats[key], ls=ls, color=color, lw=1.2,
                           label=f"{name} {fmt3(stats[key])} MPa")
            ax.set_xlim(0.0, top * 1.04)
            ax.set_xlabel(r"stress proxy $|\sigma_e|$ (MPa)")
            ax.set_ylabel("count (log scale)")
            ax.legend(loc="upper right", title=f"n = {v.size}", title_fontsize=8)
            ax.set_title(plot_title(title, synthetic, width=55), fontsize=9)
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)
    return stats


# --------------------------------------------------------------- regional bars


def plot_regional_bars(rois, groups, path, *, quantity: str, unit: str, title: str,
                       references=None, reference_label: str = "GT",
                       measured_label: str = "ours", value_labels: bool | None = None,
                       intervals=None, trials=None, synthetic: bool = True,
                       dpi: int = DPI) -> None:
    """Grouped bars of a regional summary: one cluster per ROI, one bar per group.

    Parameters
    ----------
    rois : sequence of str, length R
        ROI names on the x axis (e.g. ``["R1", ..., "R5"]``).
    groups : mapping of str to array_like, shape (R,)
        Legend label -> one value per ROI (e.g. ``{"3 mm": ..., "5 mm": ...}``), in
        ``unit``; drawn in mapping order, a colour each. NaN shows ``n/a``.
    path : path-like
        PNG to write.
    quantity : str
        Name for the y label.
    unit : str
    title : str
    references : mapping of str to array_like, shape (R,), optional
        Group label -> the reference values (e.g. the ground truth) of that group, drawn
        as an outlined, hatched bar of the group's colour just left of its solid bar, so
        that each pair reads as one colour; the legend then names the colours once and
        the two styles by ``reference_label`` and ``measured_label``.
    reference_label, measured_label : str
        Legend names of the hatched and the solid style (with ``references``).
    value_labels : bool, optional
        Print each bar's value above it. Default: only while the figure has at most 12
        bars (more overlap at a readable size; the tables carry the numbers).
    intervals : mapping of str to array_like, shape (R, 2), optional
        Group label -> (low, high) per ROI, drawn as error bars on the solid bar (e.g.
        the 95 % CI of a mean over trials, or the seed spread; NaN rows draw none).
    trials : mapping of str to mapping of str to array_like, shape (R,), optional
        Group label -> {replicate: values per ROI} of the single trials behind a bar,
        drawn as dots; dots of the same replicate in neighbouring groups are joined
        (a paired design).
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    dpi : int
        Resolution of the PNG.

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) if there are no ROIs or groups, a group's
        or reference's length is not R, or a reference names no group.
    """
    from matplotlib.patches import Patch

    rois = [str(r) for r in rois]
    R = len(rois)
    if R == 0:
        raise InputError("rois must not be empty")
    if not isinstance(groups, Mapping) or len(groups) == 0:
        raise InputError("groups must be a non-empty mapping label -> (R,) values")

    def per_roi(label, vals, what):
        arr = np.asarray(vals, dtype=np.float64)
        if arr.shape != (R,):
            raise InputError(f"{what} {label!r} must have one value per ROI, shape ({R},), "
                             f"got {arr.shape}")
        return arr

    data = {str(label): per_roi(label, vals, "group") for label, vals in groups.items()}
    refs = {str(label): per_roi(label, vals, "reference")
            for label, vals in (references or {}).items()}
    if set(refs) - set(data):
        raise InputError(f"references {sorted(set(refs) - set(data))} name no group; "
                         f"groups: {list(data)}")
    # One bar series per (group, reference?) in drawing order: the reference first.
    series = [(label, arr, g, is_ref) for g, label in enumerate(data)
              for is_ref, arr in ((True, refs.get(label)), (False, data[label]))
              if arr is not None]
    S = len(series)
    G = len(data)
    # Slot centres within an ROI's cluster (0.8 wide); with references a gap of a third
    # of a bar sets each pair apart.
    gap = 1.0 / 3.0 if refs else 0.0
    slots, at, previous = [], 0.0, None
    for label, _, g, _ in series:
        at += gap if previous is not None and g != previous else 0.0
        slots.append(at)
        at, previous = at + 1.0, g
    width = 0.8 / at
    slots = (np.asarray(slots) + 0.5 - at / 2) * width
    spans = {label: np.asarray(intervals.get(label, np.full((R, 2), np.nan)), np.float64)
             for label in data} if intervals else {}
    if any(v.shape != (R, 2) for v in spans.values()):
        raise InputError(f"intervals must be (R, 2) = ({R}, 2) low/high per ROI")
    dots = {label: {str(k): np.asarray(v, np.float64) for k, v in trials.get(label, {}).items()}
            for label in data} if trials else {}
    if any(v.shape != (R,) for d in dots.values() for v in d.values()):
        raise InputError(f"trial values must have one value per ROI, shape ({R},)")
    show_values = (R * S <= 12) if value_labels is None else bool(value_labels)
    # One resolution for every label, ~1 % of the largest bar: small values then print
    # as short as large ones (0.005 beside 0.309, not 0.00461) and never run together.
    largest = max([float(np.nanmax(np.abs(np.asarray(v, float)), initial=0.0))
                   for v in groups.values()] + [1e-12])
    decimals = max(0, 2 - math.floor(math.log10(largest)))

    def label_text(value: float) -> str:
        if not math.isfinite(value):
            return "n/a"
        return f"{value:.{decimals}f}".replace("-", "\u2212")

    # Labels are turned upright when a bar is too narrow for a horizontal number.
    figw = min(_PAGE_WIDTH_IN, max(3.5, 0.45 * R * S + 1.2))
    vertical = (figw - 1.0) / (R * S) < 0.42
    allv = np.concatenate([arr for _, arr, _, _ in series] + [v.ravel() for v in spans.values()]
                          + [v for d in dots.values() for v in d.values()])
    finite = allv[np.isfinite(allv)]
    hi = max(float(finite.max()), 0.0) if finite.size else 1.0
    lo = min(float(finite.min()), 0.0) if finite.size else 0.0
    span = (hi - lo) if hi > lo else 1.0
    headroom = (0.28 if vertical else 0.14) if show_values else 0.06
    plt = pyplot()
    with plt.rc_context(RC_PARAMS):
        fig, ax = plt.subplots(figsize=(figw, 3.0), dpi=dpi, layout="constrained")
        try:
            x = np.arange(R)
            offsets = {}
            for s_index, (label, arr, g, is_ref) in enumerate(series):
                where = x + slots[s_index]
                hue = f"C{g % 10}"
                style = (dict(facecolor="white", edgecolor=hue, hatch="////", linewidth=1.0)
                         if is_ref else dict(color=hue))
                ax.bar(where, np.nan_to_num(arr, nan=0.0), width * 0.9, **style)
                top = arr                  # where a value label sits: above any error bar
                if not is_ref:
                    offsets[label] = where
                if not is_ref and label in spans:
                    low, high = spans[label][:, 0], spans[label][:, 1]
                    ok = np.isfinite(low) & np.isfinite(high)
                    ax.errorbar(where[ok], arr[ok], yerr=[arr[ok] - low[ok], high[ok] - arr[ok]],
                                fmt="none", ecolor="0.15", elinewidth=0.8, capsize=2.5)
                    top = np.where(ok, np.fmax(high, arr), arr)
                if show_values:
                    for xi, yi, v in zip(where, np.nan_to_num(top, nan=0.0), arr):
                        ax.annotate(label_text(v), (xi, yi), xytext=(0, 2),
                                    textcoords="offset points",
                                    ha="center", va="bottom", fontsize=7,
                                    rotation=90 if vertical else 0)
            labels = list(data)
            for g, label in enumerate(labels):
                for replicate, values in dots.get(label, {}).items():
                    ax.plot(offsets[label], values, "o", ms=3, color="0.1", zorder=3)
                    following = dots.get(labels[g + 1], {}) if g + 1 < G else {}
                    if replicate in following:
                        for r in range(R):
                            ax.plot([offsets[label][r], offsets[labels[g + 1]][r]],
                                    [values[r], following[replicate][r]], "-", lw=0.6,
                                    color="0.35", zorder=2)
            ax.set_xticks(x, rois)
            ax.set_ylim(lo - (0.1 * span if lo < 0 else 0.0), hi + headroom * span)
            ax.axhline(0.0, color="0.3", lw=0.6)
            ax.set_ylabel(f"{quantity} ({unit})")
            ax.set_xlabel("region of interest")
            handles = [Patch(color=f"C{g % 10}", label=label) for g, label in enumerate(data)]
            if refs:
                handles += [Patch(facecolor="white", edgecolor="0.3", hatch="////",
                                  label=reference_label),
                            Patch(color="0.45", label=measured_label)]
            # Legend in a row above the frame: inside it would cover bars or labels.
            ax.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0),
                      ncols=min(len(handles), 7), frameon=False, borderaxespad=0.2)
            fig.suptitle(plot_title(title, synthetic))
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


# ------------------------------------------------------- ground-truth response


def plot_regional_response(magnitudes_mm, ours, reference, path, *, rois, title: str,
                           reference_label: str = "paper (Table S2 GT)",
                           synthetic: bool = True, dpi: int = DPI) -> None:
    """Regional response to the pull: our values against a reference, per ROI.

    Two panels (max-median displacement, mm; stress proxy, MPa) against the nominal
    pull; one colour per ROI, ours as solid lines with markers, the reference dashed.

    Parameters
    ----------
    magnitudes_mm : array_like, shape (M,)
        Nominal pulls (mm), increasing.
    ours, reference : mapping with ``"displacement"`` and ``"stress"``, each (R, M)
        Max-median ROI displacement (mm) and stress proxy (MPa); NaN draws nothing.
    path : path-like
        PNG to write.
    rois : sequence of str, length R
    title : str
    reference_label : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    dpi : int

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on shapes that do not match.
    """
    m = _vector(magnitudes_mm, "magnitudes_mm")
    rois = [str(r) for r in rois]
    data = {}
    for who, values in (("ours", ours), ("reference", reference)):
        for key in ("displacement", "stress"):
            arr = np.asarray(values[key], dtype=np.float64)
            if arr.shape != (len(rois), len(m)):
                raise InputError(f"{who} {key} must have shape ({len(rois)}, {len(m)}) "
                                 f"(ROIs x pulls), got {arr.shape}")
            data[who, key] = arr
    plt = pyplot()
    with plt.rc_context(RC_PARAMS):
        fig, axes = plt.subplots(1, 2, figsize=(_PAGE_WIDTH_IN, 3.0), dpi=dpi,
                                 layout="constrained")
        try:
            for ax, key, label in ((axes[0], "displacement", "max-median displacement (mm)"),
                                   (axes[1], "stress", r"max-median stress proxy $|\sigma|$ (MPa)")):
                for r, name in enumerate(rois):
                    color = f"C{r % 10}"
                    ax.plot(m, data["ours", key][r], "-o", color=color, ms=4, lw=1.4,
                            label=f"{name} ours")
                    ax.plot(m, data["reference", key][r], "--", color=color, lw=1.0,
                            label=f"{name} {reference_label}")
                ax.set_xlabel("nominal pull (mm)")
                ax.set_ylabel(label)
                ax.set_xticks(m)
                ax.set_ylim(bottom=0.0)
                ax.grid(alpha=0.3)
            # One legend: colours are ROIs, line style tells ours from the reference.
            handles = [plt.Line2D([], [], color=f"C{r % 10}", lw=2) for r in range(len(rois))]
            handles += [plt.Line2D([], [], color="0.3", ls="-", marker="o", ms=4),
                        plt.Line2D([], [], color="0.3", ls="--")]
            axes[1].legend(handles, rois + ["ours", reference_label], fontsize=7,
                           loc="upper left", ncols=2)
            fig.suptitle(plot_title(title, synthetic, width=90), fontsize=9)
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


# ------------------------------------------------------------ ROI time series


def _frame_times(values, where: str = "") -> np.ndarray:
    """(T,) float64 frame times in s, T >= 2, finite and strictly increasing."""
    t = np.asarray(values, dtype=np.float64)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise InputError(f"{where}time_s must be >= 2 finite, strictly increasing times in s, "
                         f"got shape {t.shape}")
    return t


def plot_roi_timeseries(time_s, displacement_mm, stress_mpa, rois, path, *, title: str,
                        strain=None, synthetic: bool = True, dpi: int = DPI) -> None:
    """Each ROI's median displacement and median stress proxy against time (the paper's
    d_ROI(t) and s_ROI(t)) and, given ``strain``, its median surface strain E1 (ours), one
    colour per ROI, its peak (the max-median) marked.

    Parameters
    ----------
    time_s : array_like, shape (T,)
        Frame times in s (strictly increasing).
    displacement_mm : array_like, shape (R, T)
        Per ROI and frame, the median vertex displacement in mm (NaN: not drawn).
    stress_mpa : array_like, shape (R, T)
        Per ROI and frame, the median edge stress proxy ``|sigma_e|`` in MPa.
    rois : sequence of str, length R
        ROI names for the legend.
    path : path-like
        PNG to write.
    title : str
    strain : array_like, shape (R, T), optional
        Per ROI and frame, the median maximum principal Green-Lagrange strain E1
        (dimensionless, signed; NaN: an ROI without triangles, not drawn): a third panel.
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    dpi : int
        Resolution of the PNG.

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on shapes that do not match ``time_s``
        and ``rois``, or times that are not finite and increasing.
    """
    t = _frame_times(time_s)
    rois = [str(r) for r in rois]
    series = {}
    panels = [("displacement_mm", displacement_mm, "median displacement (mm)"),
              ("stress_mpa", stress_mpa, "median |σ_e| (MPa)")]
    if strain is not None:
        panels.append(("strain", strain, "median strain E1 (-)"))
    for name, values, _ in panels:
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape != (len(rois), t.size):
            raise InputError(f"{name} must be (R, T) = ({len(rois)}, {t.size}), got {arr.shape}")
        series[name] = arr
    plt = pyplot()
    with plt.rc_context(RC_PARAMS):
        fig, axs = plt.subplots(len(panels), 1, figsize=(_PAGE_WIDTH_IN * 0.62,
                                                         2.2 * len(panels)),
                                dpi=dpi, sharex=True, layout="constrained")
        try:
            for ax, (name, _, label) in zip(axs, panels):
                arr = series[name]
                for r, roi in enumerate(rois):
                    ax.plot(t, arr[r], "-", lw=1.2, color=f"C{r % 10}", label=roi)
                    if np.any(np.isfinite(arr[r])):
                        peak = int(np.nanargmax(arr[r]))
                        ax.plot(t[peak], arr[r, peak], "o", ms=4, color=f"C{r % 10}")
                ax.set_ylabel(label)
                if name != "strain" or np.nanmin(arr, initial=0.0) >= 0:
                    ax.set_ylim(bottom=0.0)  # E1 may be negative (compression)
                ax.grid(True, lw=0.4, color="0.88")
            axs[-1].set_xlabel("time (s)")
            axs[0].legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncols=min(len(rois), 6),
                          frameon=False, borderaxespad=0.2)
            fig.suptitle(plot_title(title, synthetic))
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


def plot_condition_timeseries(series, path, *, rois, quantity: str, unit: str, title: str,
                              synthetic: bool = True, dpi: int = DPI) -> None:
    """One panel per ROI: every trial's ROI median against time, coloured by condition.

    Parameters
    ----------
    series : sequence of dict
        One per trial: ``"condition"`` (str), ``"time_s"`` (T,) increasing times in s
        (T may differ between trials) and ``"values"`` (R, T) the ROI medians in ``unit``,
        rows in ``rois`` order.
    path : path-like
        PNG to write.
    rois : sequence of str, length R
    quantity, unit : str
        Y-axis label parts (e.g. ``"median displacement"``, ``"mm"``).
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    dpi : int

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on an empty ``series`` or a trial whose
        shapes do not match ``rois`` and its times.
    """
    rois = [str(r) for r in rois]
    if not series or not rois:
        raise InputError("series and rois must not be empty")
    checked = []
    for k, item in enumerate(series):
        t = _frame_times(item["time_s"], f"series {k}: ")
        values = np.asarray(item["values"], dtype=np.float64)
        if values.shape != (len(rois), t.size):
            raise InputError(f"series {k}: values must be (R, T) = ({len(rois)}, {t.size}), "
                             f"got {values.shape}")
        checked.append((str(item["condition"]), t, values))
    conditions = list(dict.fromkeys(c for c, _, _ in checked))
    ncols = min(len(rois), 5)
    nrows = math.ceil(len(rois) / ncols)
    plt = pyplot()
    with plt.rc_context(RC_PARAMS):
        fig, axs = plt.subplots(nrows, ncols, figsize=(_PAGE_WIDTH_IN, 2.2 * nrows + 0.6),
                                dpi=dpi, sharex=True, sharey=True, squeeze=False,
                                layout="constrained")
        try:
            for r, ax in enumerate(axs.ravel()):
                if r >= len(rois):
                    ax.set_axis_off()
                    continue
                for condition, t, values in checked:
                    ax.plot(t, values[r], "-", lw=1.0, alpha=0.85,
                            color=f"C{conditions.index(condition) % 10}")
                ax.set_title(rois[r])
                ax.grid(True, lw=0.4, color="0.88")
                if r % ncols == 0:
                    ax.set_ylabel(f"{quantity} ({unit})")
                if r >= len(rois) - ncols:
                    ax.set_xlabel("time (s)")
            # One y range for the shared axes, set after every panel is drawn (a limit
            # set while drawing the first would clip the others).
            top = max((float(np.nanmax(v)) for _, _, v in checked if np.isfinite(v).any()),
                      default=1.0)
            axs[0, 0].set_ylim(0.0, 1.05 * top if top > 0 else 1.0)
            from matplotlib.lines import Line2D
            fig.legend(handles=[Line2D([], [], color=f"C{k % 10}", label=c)
                                for k, c in enumerate(conditions)],
                       loc="outside lower center", ncols=min(len(conditions), 6), frameon=False)
            fig.suptitle(plot_title(title, synthetic))
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


# ------------------------------------------------------------------- ROI locations


def plot_roi_locations(rest_mm, edges, membership, names, labels, path, *, title: str,
                       synthetic: bool = True, dpi: int = DPI) -> None:
    """Where the ROIs are (the paper's Fig. 4): the t = 0 graph in grey, each ROI's
    vertices in its colour, labelled ``name: label``, in two orthogonal views.

    The first view is the world plane nearest the vessel's best-fit plane
    (:func:`vessel4d.plotting.plane_axes`), the second keeps its first axis and looks
    along its second, so an ROI hidden behind another in one view shows in the other.

    Parameters
    ----------
    rest_mm : array_like, shape (K, 3)
        Vertex positions at t = 0 (mm).
    edges : array_like of int, shape (E, 2)
    membership : array_like of bool, shape (R, K)
        ROI members (as the metrics stage chose them: sphere or vertex set).
    names, labels : sequence of str, length R
        ROI short names and human labels.
    path : path-like
        PNG to write.
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    dpi : int

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on inconsistent shapes or an ROI without
        a vertex.
    """
    points = np.asarray(rest_mm, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    member = np.asarray(membership, dtype=bool)
    names, labels = [str(n) for n in names], [str(x) for x in labels]
    if points.ndim != 2 or points.shape[1] != 3 or not np.isfinite(points).all():
        raise InputError(f"rest_mm must be finite (K, 3), got {points.shape}")
    if member.shape != (len(names), len(points)) or len(labels) != len(names):
        raise InputError(f"membership must be (R, K) = ({len(names)}, {len(points)}) with R "
                         f"labels, got {member.shape} and {len(labels)}")
    if edges.size and (edges.min() < 0 or edges.max() >= len(points)):
        raise InputError(f"edges index vertices outside [0, {len(points)})")
    empty = [n for n, m in zip(names, member) if not m.any()]
    if empty:
        raise InputError(f"ROIs {empty} have no vertex")
    a, b = plane_axes(points)
    c = 3 - a - b
    views = [(a, b), (a, c)]
    spans = [np.ptp(points[:, [u, v]], axis=0) for u, v in views]
    heights = [max(float(s[1] / max(s[0], 1e-9)), 0.25) for s in spans]
    width = _PAGE_WIDTH_IN * 0.9
    plt = pyplot()
    from matplotlib.collections import LineCollection

    with plt.rc_context(RC_PARAMS):
        # Capped: a tall figure does not fit the report page (nor a paper column).
        fig, axs = plt.subplots(2, 1, figsize=(width, min(6.8, width * sum(heights) + 1.6)),
                                dpi=dpi, layout="constrained",
                                height_ratios=heights, squeeze=True)
        try:
            view_centres = []
            for ax, (u, v) in zip(axs, views):
                xy = points[:, [u, v]]
                ax.add_collection(LineCollection(xy[edges], colors="0.82", linewidths=0.4,
                                                 zorder=1))
                inside = member.any(axis=0)
                ax.scatter(*xy[~inside].T, s=3, color="0.6", lw=0, zorder=2)
                centres = []
                for r, name in enumerate(names):
                    ax.scatter(*xy[member[r]].T, s=12, color=f"C{r % 10}", lw=0, zorder=3,
                               label=f"{name}: {labels[r]}")
                    centres.append(xy[member[r]].mean(axis=0))
                ax.set_aspect("equal")
                ax.autoscale_view()
                ax.set_xlabel(f"{AXIS_NAMES[u]} (mm)")
                ax.set_ylabel(f"{AXIS_NAMES[v]} (mm)")
                ax.grid(True, lw=0.3, color="0.92")
                view_centres.append(np.array(centres))
            axs[0].legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False,
                          ncols=min(len(names), 3), fontsize=7, markerscale=1.5)
            fig.suptitle(plot_title(title, synthetic))
            # Labels last: their placement needs the final layout.
            for ax, centres in zip(axs, view_centres):
                _place_point_labels(fig, ax, centres[:, 0], centres[:, 1], names,
                                    fontsize=8, marker_pt=4.0)
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


# ------------------------------------------------------------------- pipeline (Fig. 2)


def plot_pipeline(stages, path, *, title: str, synthetic: bool = True,
                  dpi: int = DPI) -> None:
    """The pipeline stages of one trial, a panel each (the paper's Fig. 2).

    Parameters
    ----------
    stages : dict
        ``raw`` (H, W, 3) uint8: one camera view at t = 0; ``mask`` (H, W) bool: its
        vessel mask; ``crop`` (h, w, 3) uint8: the prepared (cropped, masked) view the
        reconstruction fits, and optionally ``crop_mask`` (h, w) bool, its mask; ``view``:
        its camera name (panels a-c show the part of each image around its mask);
        ``gaussians`` (N, 3) mm and ``gaussian_colors`` (N, 3) in [0, 1]: the primitives
        at t = 0; ``clustered`` (M, 3)
        mm and ``cluster_labels`` (M,) int: the kept primitives and their clusters;
        ``rest`` (K, 3) mm and ``edges`` (E, 2): the locked graph; ``deformed`` (K, 3)
        mm, ``edge_stress`` (E,) MPa (|sigma_e|) and ``frame``: the stress map's frame.
    path : path-like
        PNG to write.
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    dpi : int

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on a missing entry or mismatched shapes.
    """
    needed = ("raw", "mask", "crop", "view", "gaussians", "gaussian_colors", "clustered",
              "cluster_labels", "rest", "edges", "deformed", "edge_stress", "frame")
    missing = [k for k in needed if k not in stages]
    if missing:
        raise InputError(f"plot_pipeline: missing {missing}")
    raw, mask = np.asarray(stages["raw"]), np.asarray(stages["mask"], dtype=bool)
    if raw.ndim != 3 or mask.shape != raw.shape[:2]:
        raise InputError(f"raw must be (H, W, 3) and mask (H, W), got {raw.shape}, "
                         f"{mask.shape}")
    gaussians = np.asarray(stages["gaussians"], dtype=np.float64).reshape(-1, 3)
    colours = np.clip(np.asarray(stages["gaussian_colors"], dtype=np.float64), 0, 1)
    clustered = np.asarray(stages["clustered"], dtype=np.float64).reshape(-1, 3)
    labels = np.asarray(stages["cluster_labels"]).reshape(-1)
    rest = np.asarray(stages["rest"], dtype=np.float64).reshape(-1, 3)
    deformed = np.asarray(stages["deformed"], dtype=np.float64).reshape(-1, 3)
    edges = np.asarray(stages["edges"], dtype=np.int64).reshape(-1, 2)
    stress = np.asarray(stages["edge_stress"], dtype=np.float64).reshape(-1)
    if colours.shape != gaussians.shape or len(labels) != len(clustered) \
            or deformed.shape != rest.shape or len(stress) != len(edges):
        raise InputError("plot_pipeline: gaussians/colours, clustered/labels, rest/deformed "
                         "or edges/edge_stress differ in length")
    a, b = plane_axes(rest)
    plt = pyplot()
    import matplotlib.colors as mcolors
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import LineCollection

    with plt.rc_context(RC_PARAMS):
        fig, axs = plt.subplots(2, 3, figsize=(_PAGE_WIDTH_IN, 5.0), dpi=dpi,
                                layout="constrained")
        try:
            (ax_raw, ax_mask, ax_crop), (ax_gauss, ax_graph, ax_stress) = axs
            crop = np.asarray(stages["crop"])
            crop_mask = stages.get("crop_mask")
            box = _mask_box(mask)
            ax_raw.imshow(raw)
            ax_mask.imshow(raw)
            overlay = np.zeros((*mask.shape, 4))
            overlay[mask] = (1.0, 0.1, 0.6, 0.55)
            ax_mask.imshow(overlay)
            ax_crop.imshow(crop)
            for ax, text, (x0, x1, y0, y1) in (
                    (ax_raw, f"a  raw view ({stages['view']})", box),
                    (ax_mask, "b  vessel mask", box),
                    (ax_crop, "c  prepared view", _mask_box(
                        np.ones(crop.shape[:2], bool) if crop_mask is None
                        else np.asarray(crop_mask, bool)))):
                ax.set_xlim(x0, x1)
                ax.set_ylim(y1, y0)
                ax.set_title(text, loc="left", fontsize=8)
                ax.set_axis_off()
            ax_gauss.scatter(gaussians[:, a], gaussians[:, b], s=0.6, c=colours, lw=0)
            ax_gauss.set_title(f"d  {len(gaussians)} Gaussians, t = 0", loc="left",
                               fontsize=8)
            palette = plt.get_cmap("tab20")
            # Thin light edges under the clusters: both must stay readable.
            ax_graph.add_collection(LineCollection(rest[:, [a, b]][edges], colors="0.55",
                                                   linewidths=0.15, zorder=1))
            ax_graph.scatter(clustered[:, a], clustered[:, b], s=1.5, lw=0, zorder=2,
                             c=[palette(int(k) % 20) if k >= 0 else (0.8, 0.8, 0.8, 1)
                                for k in labels])
            ax_graph.set_title(f"e  clusters, graph ({len(rest)} v, {len(edges)} e)",
                               loc="left", fontsize=8)
            vmax = max(float(np.percentile(stress, 99)), 1e-9) if stress.size else 1.0
            norm = mcolors.Normalize(0.0, vmax)
            ax_stress.add_collection(LineCollection(rest[:, [a, b]][edges], colors="0.88",
                                                    linewidths=0.4))
            lines = LineCollection(deformed[:, [a, b]][edges], cmap="viridis", norm=norm,
                                   linewidths=0.7)
            lines.set_array(stress)
            ax_stress.add_collection(lines)
            ax_stress.set_title(f"f  stress proxy, frame {stages['frame']}", loc="left",
                                fontsize=8)
            fig.colorbar(ScalarMappable(norm=norm, cmap="viridis"), ax=ax_stress,
                         label="|σ_e| (MPa)", shrink=0.8,
                         extend="max" if stress.size and stress.max() > vmax else "neither")
            for ax in (ax_gauss, ax_graph, ax_stress):
                ax.set_aspect("equal")
                ax.autoscale_view()
                ax.set_xlabel(f"{AXIS_NAMES[a]} (mm)")
                ax.set_ylabel(f"{AXIS_NAMES[b]} (mm)")
            fig.suptitle(plot_title(title, synthetic))
            save_png(fig, path, dpi)
        finally:
            plt.close(fig)


def _mask_box(mask, *, margin: float = 0.12) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) pixel limits around a mask's pixels, ``margin`` of its size on
    each side (the whole image for an empty mask), as square as the image allows."""
    mask = np.asarray(mask, dtype=bool)
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return -0.5, w - 0.5, -0.5, h - 0.5
    cx, cy = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
    half = max(xs.max() - xs.min(), ys.max() - ys.min(), 8) * (0.5 + margin)
    return cx - half, cx + half, cy - half, cy + half
