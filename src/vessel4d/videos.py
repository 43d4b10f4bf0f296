"""MP4 videos of the moving edge graph coloured by a per-edge or per-vertex value.

Frames are drawn with a matplotlib :class:`~matplotlib.figure.Figure` on an Agg
canvas (no pyplot, no global backend state) and encoded to H.264 by the ffmpeg
that ships with ``imageio-ffmpeg``. The colour scale and the axis limits are fixed
over all frames, so colour and motion compare across time. Encoding is single
threaded with bit-exact flags and no metadata: the same inputs give the same bytes
(with the same ffmpeg build).
"""

from __future__ import annotations

import math

import numpy as np

from vessel4d.errors import InputError
from vessel4d.plotting import AXIS_NAMES, projection_axes

__all__ = ["views_grid", "write_graph_video", "write_views_video"]

# Inches of the figure width; the dpi then follows from the pixel width, so the
# layout (and the font size relative to the frame) is the same at every size_px.
_FIG_WIDTH_IN = 9.6
_FONT_PT = 12


def _check_size(size_px) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in size_px)
        ok = all(float(v) == int(v) for v in size_px)
    except (TypeError, ValueError):
        raise InputError(f"size_px must be (width, height) in pixels, got {size_px!r}") from None
    if not ok or w < 64 or h < 64:
        raise InputError(f"size_px must be integers >= 64, got {size_px!r}")
    if w % 2 or h % 2:
        # yuv420p subsamples chroma 2x2: H.264 needs even frame sizes.
        raise InputError(f"size_px must be even for H.264 (yuv420p), got {w} x {h}")
    return w, h


def _check_inputs(points, edges, values, time_s, kind, axes):
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise InputError(f"points must be (T, K, 3) in mm, got {x.shape}")
    T, K = x.shape[:2]
    if T < 1 or K < 1:
        raise InputError(f"points must have at least one frame and vertex, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError("points must be finite")
    e = np.asarray(edges)
    if e.size == 0:
        e = e.reshape(0, 2)
    if e.ndim != 2 or e.shape[1] != 2 or not np.issubdtype(e.dtype, np.integer):
        raise InputError(f"edges must be an integer (E, 2) array, got {e.dtype} {e.shape}")
    if e.size and (e.min() < 0 or e.max() >= K):
        raise InputError(f"edge indices must be in [0, K) = [0, {K})")
    E = len(e)
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.shape[0] != T:
        raise InputError(f"values must be (T, E) = ({T}, {E}) or (T, K) = ({T}, {K}), "
                         f"got {v.shape}")
    if kind is None:
        if E == K:
            raise InputError(f"E == K == {K}: pass kind='edge' or kind='vertex' to say "
                             f"what values holds")
        if v.shape[1] == E:
            kind = "edge"
        elif v.shape[1] == K:
            kind = "vertex"
        else:
            raise InputError(f"values must be (T, E) = ({T}, {E}) or (T, K) = ({T}, {K}), "
                             f"got {v.shape}")
    elif kind not in ("edge", "vertex"):
        raise InputError(f"kind must be 'edge', 'vertex' or None, got {kind!r}")
    expected = E if kind == "edge" else K
    if v.shape[1] != expected:
        letter = "E" if kind == "edge" else "K"
        raise InputError(f"{kind} values must be (T, {letter}) = ({T}, {expected}), "
                         f"got {v.shape}")
    if np.any(v < 0):
        raise InputError("values must be >= 0 (magnitudes)")
    if time_s is not None:
        time_s = np.asarray(time_s, dtype=np.float64)
        if time_s.shape != (T,):
            raise InputError(f"time_s must be ({T},) seconds, got {time_s.shape}")
        if not np.all(np.isfinite(time_s)):
            raise InputError("time_s must be finite")
    return x, e.astype(np.int64), v, time_s, kind, projection_axes(axes)


def _fit(frame: np.ndarray, h: int, w: int) -> np.ndarray:
    # Agg truncates figsize * dpi; guard against a pixel lost to rounding.
    if frame.shape[:2] == (h, w):
        return frame
    out = np.full((h, w, 3), 255, dtype=np.uint8)
    hh, ww = min(h, frame.shape[0]), min(w, frame.shape[1])
    out[:hh, :ww] = frame[:hh, :ww]
    return out


def write_graph_video(points, edges, values, path, *, quantity: str, unit: str,
                      vmax: float, fps: float = 10.0, axes=(0, 1), time_s=None,
                      title: str, synthetic: bool = True, size_px=(960, 720),
                      kind: str | None = None, cmap: str = "viridis") -> None:
    """Write an H.264 MP4 of the tracked graph moving over time.

    Parameters
    ----------
    points : array_like, shape (T, K, 3)
        Vertex positions per frame, mm.
    edges : array_like of int, shape (E, 2)
        Vertex index pairs (fixed over time).
    values : array_like, shape (T, E) or (T, K)
        Edge values (colour the edges) or vertex values (colour the vertices over
        thin grey edges), >= 0, in ``unit``; NaN is not drawn. Which one is told by
        the second dimension, or by ``kind`` (required when E == K).
    path : path-like
        MP4 to write (atomically).
    quantity : str
        Name for the colour bar (e.g. ``"|u|"``).
    unit : str
        Unit of the values (e.g. ``"mm"``, ``"MPa"``).
    vmax : float
        Top of the colour scale [0, vmax] used for every frame (> 0).
    fps : float
        Frames per second of the video.
    axes : pair of int
        World axes projected onto the frame x and y (default x-y).
    time_s : array_like, shape (T,), or None
        Time of each frame in seconds for the frame label; None labels frame
        numbers only.
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    size_px : (int, int)
        Frame width and height in pixels; both even (H.264 with yuv420p).
    kind : {"edge", "vertex"} or None
        What ``values`` holds; None infers it from its shape.
    cmap : str
        Matplotlib colormap.

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on odd or too small ``size_px``,
        mismatched shapes, an ambiguous E == K without ``kind``, negative values,
        bad ``vmax``, ``fps`` or ``axes``.
    """
    w, h = _check_size(size_px)
    x, e, v, time_s, kind, (a, b) = _check_inputs(points, edges, values, time_s, kind, axes)
    if not (math.isfinite(float(vmax)) and float(vmax) > 0):
        raise InputError(f"vmax must be finite and > 0, got {vmax}")
    if not (math.isfinite(float(fps)) and float(fps) > 0):
        raise InputError(f"fps must be finite and > 0, got {fps}")
    vmax = float(vmax)
    T = len(x)

    import matplotlib.colors as mcolors
    from matplotlib import colormaps, rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    from vessel4d.plotting import title as plot_title

    # Union box of every frame: fixed limits make the motion visible.
    xy = x[:, :, [a, b]]
    lo, hi = xy.reshape(-1, 2).min(axis=0), xy.reshape(-1, 2).max(axis=0)
    pad = max(0.05 * float((hi - lo).max()), 1.0)
    lo, hi = lo - pad, hi + pad
    norm = mcolors.Normalize(vmin=0.0, vmax=vmax)
    colormap = colormaps[cmap]
    saturated = bool(np.nanmax(v, initial=0.0) > vmax)
    dpi = w / _FIG_WIDTH_IN

    rc = {"font.size": _FONT_PT, "axes.titlesize": _FONT_PT, "axes.labelsize": _FONT_PT,
          "xtick.labelsize": _FONT_PT - 1, "ytick.labelsize": _FONT_PT - 1,
          "figure.titlesize": _FONT_PT + 1}
    with rc_context(rc):
        fig = Figure(figsize=(_FIG_WIDTH_IN, _FIG_WIDTH_IN * h / w), dpi=dpi,
                     layout="constrained")
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        if kind == "edge":
            lines = LineCollection(xy[0][e], cmap=colormap, norm=norm, linewidths=1.0,
                                   capstyle="round")
            lines.set_array(v[0])
            ax.add_collection(lines)
            dots = None
        else:
            lines = LineCollection(xy[0][e], colors="0.8", linewidths=0.5)
            ax.add_collection(lines)
            dots = ax.scatter(xy[0, :, 0], xy[0, :, 1], c=v[0], cmap=colormap, norm=norm,
                              s=16, linewidths=0, plotnonfinite=True)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{AXIS_NAMES[a]} (mm)")
        ax.set_ylabel(f"{AXIS_NAMES[b]} (mm)")
        fig.colorbar(ScalarMappable(norm=norm, cmap=colormap), ax=ax,
                     label=f"{quantity} ({unit})", extend="max" if saturated else "neither",
                     shrink=0.85)
        fig.suptitle(plot_title(title, synthetic))
        # Above the frame (never over the graph); monospaced digits keep the label
        # from jittering as the numbers change.
        label = ax.text(0.0, 1.015, "", transform=ax.transAxes, ha="left", va="bottom",
                        family="monospace")

        def frame_label(t: int) -> str:
            counter = f"frame {t}/{T - 1}"
            return counter if time_s is None else f"t = {time_s[t]:.2f} s ({counter})"

        # Lay out once with the longest label, then freeze: the axes must not move
        # between frames.
        label.set_text(max((frame_label(t) for t in range(T)), key=len))
        canvas.draw()
        fig.set_layout_engine("none")

        def frames():
            for t in range(T):
                lines.set_segments(xy[t][e])
                if kind == "edge":
                    lines.set_array(v[t])
                else:
                    dots.set_offsets(xy[t])
                    dots.set_array(v[t])
                label.set_text(frame_label(t))
                canvas.draw()
                yield _fit(np.asarray(canvas.buffer_rgba())[:, :, :3], h, w)

        _encode_mp4(frames(), path, (w, h), fps)


def _encode_mp4(frames, path, size_px, fps: float) -> None:
    """H.264 MP4 (yuv420p, bit-exact, no metadata) of RGB uint8 frames, written atomically.

    Parameters
    ----------
    frames : iterable of ndarray, each (h, w, 3) uint8
    path : path-like
    size_px : (int, int)
        (w, h), both even.
    fps : float
    """
    import imageio_ffmpeg

    from vessel4d.io import atomic_path

    w, h = size_px
    output_params = ["-crf", "20", "-fflags", "+bitexact", "-flags:v", "+bitexact",
                     "-map_metadata", "-1", "-threads", "1", "-f", "mp4"]
    with atomic_path(path) as tmp:
        writer = imageio_ffmpeg.write_frames(
            str(tmp), (w, h), fps=float(fps), quality=None, codec="libx264",
            pix_fmt_in="rgb24", pix_fmt_out="yuv420p", output_params=output_params,
            macro_block_size=1, ffmpeg_log_level="error")
        writer.send(None)  # start ffmpeg
        try:
            for frame in frames:
                writer.send(np.ascontiguousarray(frame))
        finally:
            writer.close()


def views_grid(n_views: int) -> tuple[int, int]:
    """(rows, cols) of the most nearly square grid that holds ``n_views`` tiles."""
    if n_views < 1:
        raise InputError(f"a views video needs at least one view, got {n_views}")
    cols = math.ceil(math.sqrt(n_views))
    return math.ceil(n_views / cols), cols


def write_views_video(images, path, *, view_names, time_s, fps: float, title: str,
                      synthetic: bool = True, tile_width_px: int = 320) -> None:
    """The raw multi-view recording as one MP4: every camera view as a tile of a grid,
    each named, the frame time and the title above (the paper's Videos S1, S6, S9).

    Parameters
    ----------
    images : array_like, shape (V, T, H, W, 3), uint8
        Frames per view (an h5py dataset is read one frame at a time).
    path : path-like
        MP4 to write (atomically).
    view_names : sequence of str, length V
    time_s : array_like, shape (T,)
        Frame times (s), finite and increasing.
    fps : float
        Frames per second of the video (the stored frames' rate shows real time).
    title : str
    synthetic : bool
        Prefix the title with ``"SYNTHETIC: "``.
    tile_width_px : int
        Width of one view's tile; the height keeps the view's aspect (both rounded to
        even pixels).

    Raises
    ------
    ValueError
        (:class:`~vessel4d.errors.InputError`) on a non-uint8 or mis-shaped ``images``,
        names or times that do not match, or a bad ``fps`` / ``tile_width_px``.
    """
    import cv2

    from vessel4d.plotting import title as plot_title

    shape = tuple(getattr(images, "shape", np.shape(images)))
    if len(shape) != 5 or shape[4] != 3 or np.dtype(getattr(images, "dtype", None)) != np.uint8:
        raise InputError(f"images must be (V, T, H, W, 3) uint8, got {shape} "
                         f"{getattr(images, 'dtype', None)}")
    n_views, n_frames, height, width, _ = shape
    names = [str(n) for n in view_names]
    t = np.asarray(time_s, dtype=np.float64)
    if len(names) != n_views or t.shape != (n_frames,):
        raise InputError(f"view_names ({len(names)}) and time_s {t.shape} must match the "
                         f"{n_views} views and {n_frames} frames")
    if n_frames > 1 and not (np.isfinite(t).all() and np.all(np.diff(t) > 0)):
        raise InputError("time_s must be finite and strictly increasing")
    if not (math.isfinite(float(fps)) and float(fps) > 0):
        raise InputError(f"fps must be finite and > 0, got {fps}")
    if int(tile_width_px) < 32:
        raise InputError(f"tile_width_px must be >= 32, got {tile_width_px}")
    tile_w = int(tile_width_px) // 2 * 2
    tile_h = max(2, round(tile_w * height / width / 2) * 2)
    rows, cols = views_grid(n_views)
    banner = 2 * max(16, tile_w // 12)
    w, h = cols * tile_w, rows * tile_h + banner
    heading = plot_title(title, synthetic)
    scale = banner / 2 / 30.0  # cv2's Hershey font is ~30 px tall at scale 1

    # The names do not change between frames: measure them once.
    name_sizes = [cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, scale * 0.8, 1)[0]
                  for name in names]

    def frames():
        for k in range(n_frames):
            canvas = np.full((h, w, 3), 255, np.uint8)
            cv2.putText(canvas, heading, (6, int(banner * 0.42)), cv2.FONT_HERSHEY_SIMPLEX,
                        scale, (0, 0, 0), 1, cv2.LINE_AA)
            cv2.putText(canvas, f"t = {t[k]:.2f} s (frame {k}/{n_frames - 1})",
                        (6, int(banner * 0.9)), cv2.FONT_HERSHEY_SIMPLEX, scale * 0.85,
                        (60, 60, 60), 1, cv2.LINE_AA)
            for view in range(n_views):
                r, c = divmod(view, cols)
                tile = cv2.resize(np.asarray(images[view, k]), (tile_w, tile_h),
                                  interpolation=cv2.INTER_AREA)
                y0, x0 = banner + r * tile_h, c * tile_w
                canvas[y0:y0 + tile_h, x0:x0 + tile_w] = tile
                # The name on a dark box: readable over any image.
                tw, th = name_sizes[view]
                cv2.rectangle(canvas, (x0, y0), (x0 + tw + 8, y0 + th + 8), (0, 0, 0), -1)
                cv2.putText(canvas, names[view], (x0 + 4, y0 + th + 4),
                            cv2.FONT_HERSHEY_SIMPLEX, scale * 0.8, (255, 255, 255), 1,
                            cv2.LINE_AA)
            # White gutters: the (mostly black) views would otherwise run together.
            for c in range(1, cols):
                canvas[banner:, c * tile_w - 1:c * tile_w + 1] = 255
            for r in range(1, rows):
                canvas[banner + r * tile_h - 1:banner + r * tile_h + 1] = 255
            yield canvas

    _encode_mp4(frames(), path, (w, h), fps)
