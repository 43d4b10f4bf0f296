"""Tests of vessel4d.figures: PNGs decode, are deterministic, and report the right numbers.

Statistics are checked against independent computations (scipy.stats.linregress,
hand-written Bland-Altman formulas, numpy percentiles); the shared colour scale of
the graph maps is checked by sampling pixel colours of the rendered image.
"""

from __future__ import annotations

import imageio.v3 as iio
import matplotlib
import numpy as np
import pytest
from scipy import stats as sps

from graphs import ring_grid_edges
from vessel4d.figures import (
    fmt3,
    plot_agreement,
    plot_graph_maps,
    plot_heatmaps,
    plot_regional_bars,
    plot_stress_histogram,
)

DPI = 80  # small PNGs keep the tests fast; layout does not depend on dpi


# ----------------------------------------------------------------------- helpers


def decode(path):
    image = iio.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    assert image.dtype == np.uint8
    return image[:, :, :3]


def tube(n_rings=8, per_ring=8, length=40.0, radius=4.0):
    """A straight tube along x with a ring-grid edge set."""
    theta = 2 * np.pi * np.arange(per_ring) / per_ring
    pts = np.array([(length * r / (n_rings - 1), radius * np.cos(t), radius * np.sin(t))
                    for r in range(n_rings) for t in theta])
    return pts, ring_grid_edges(n_rings, per_ring)


def square_graph(n=8, size=30.0):
    """A planar n x n grid in x-y (square projection) with its grid edges."""
    g = np.linspace(0.0, size, n)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(n * n)])
    edges = [(i * n + j, i * n + j + 1) for i in range(n) for j in range(n - 1)]
    edges += [(i * n + j, (i + 1) * n + j) for i in range(n - 1) for j in range(n)]
    return pts, np.array(edges, dtype=np.int64)


def high_colour_mask(image, cmap="viridis", tol=40):
    """Pixels within ``tol`` (per channel) of the colormap's top colour."""
    top = np.array(matplotlib.colormaps[cmap](1.0)[:3]) * 255
    return np.all(np.abs(image.astype(float) - top) <= tol, axis=2)


def pairs(seed=0, n=12):
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0.2, 5.0, n)
    meas = 0.95 * ref + 0.05 + rng.normal(0.0, 0.1, n)
    labels = [f"R{1 + k % 5} {1 + k // 5}mm" for k in range(n)]
    return ref, meas, labels


# --------------------------------------------------------------------- fmt3


@pytest.mark.parametrize("value, text", [(1.9, "1.90"), (0.028, "0.0280"), (123.0, "123"),
                                         (0.0, "0.00"), (-0.0421, "-0.0421"),
                                         (float("nan"), "n/a")])
def test_fmt3_three_significant_digits(value, text):
    assert fmt3(value) == text


# ---------------------------------------------------------------- agreement


@pytest.mark.parametrize("ddof", [0, 1])
def test_agreement_statistics_match_independent_computations(tmp_path, ddof):
    ref, meas, labels = pairs()
    out = plot_agreement(ref, meas, labels, tmp_path / "a.png", quantity="Displacement",
                         unit="mm", ddof=ddof, title="agreement", dpi=DPI)
    fit = sps.linregress(ref, meas)
    assert out["slope"] == pytest.approx(fit.slope, rel=1e-10)
    assert out["intercept"] == pytest.approx(fit.intercept, rel=1e-9, abs=1e-12)
    assert out["r2"] == pytest.approx(fit.rvalue ** 2, rel=1e-10)
    d = [m - r for r, m in zip(ref, meas)]
    n = len(d)
    bias = sum(d) / n
    sd = (sum((x - bias) ** 2 for x in d) / (n - ddof)) ** 0.5
    assert out["bias"] == pytest.approx(bias, rel=1e-12)
    assert out["sd"] == pytest.approx(sd, rel=1e-12)
    assert out["lower"] == pytest.approx(bias - 1.96 * sd, rel=1e-12)
    assert out["upper"] == pytest.approx(bias + 1.96 * sd, rel=1e-12)
    assert out["n"] == n


def test_agreement_png_decodes_and_is_deterministic(tmp_path):
    ref, meas, labels = pairs()
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for p in (a, b):
        plot_agreement(ref, meas, labels, p, quantity="Displacement", unit="mm",
                       title="agreement", dpi=DPI)
    assert a.read_bytes() == b.read_bytes()
    image = decode(a)
    # 7.2 x 3.5 in at 80 dpi (constrained layout keeps the canvas size).
    assert image.shape[:2] == (280, 576)


def test_agreement_without_labels(tmp_path):
    ref, meas, _ = pairs()
    plot_agreement(ref, meas, None, tmp_path / "a.png", quantity="CD", unit="mm",
                   title="t", synthetic=False, dpi=DPI)
    decode(tmp_path / "a.png")


def test_agreement_identifies_points_by_colour_and_marker(tmp_path, monkeypatch):
    """Issue 19: with ``hue`` (ROI) and ``shape`` (pull) every point gets its ROI's
    colour and its pull's marker in both panels, the legend names each once, and the
    static figure carries no point text."""
    import matplotlib.colors
    import matplotlib.figure

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        panels = []
        for ax in fig.axes:
            panels.append([(tuple(np.round(c.get_offsets()[0], 9)),
                            matplotlib.colors.to_hex(c.get_facecolor()[0]),
                            c.get_paths()[0].vertices.shape[0]) for c in ax.collections])
        drawn.append((panels, [t.get_text() for t in fig.legends[0].get_texts()],
                      sum(len(ax.texts) for ax in fig.axes)))
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    ref = np.array([1.0, 2.0, 3.0, 2.0, 4.0, 6.0])
    meas = ref + [0.1, -0.1, 0.2, 0.0, 0.3, -0.2]
    roi = ["R1", "R2", "R3"] * 2
    pull = ["1 mm"] * 3 + ["2 mm"] * 3
    plot_agreement(ref, meas, None, tmp_path / "a.png", quantity="d", unit="mm", title="t",
                   hue=roi, shape=pull, dpi=DPI)
    (correlation, bland_altman), legend, n_text = drawn[0]
    assert legend == ["R1", "R2", "R3", "1 mm", "2 mm"]
    assert len(correlation) == len(bland_altman) == 6        # one per (ROI, pull) here
    by_point = {xy: (colour, corners) for xy, colour, corners in correlation}
    for k in range(6):
        colour, corners = by_point[(ref[k], meas[k])]
        assert colour == matplotlib.colors.to_hex(f"C{k % 3}")   # the ROI's colour
        same_pull = by_point[(ref[(k + 3) % 6], meas[(k + 3) % 6])]
        assert corners != same_pull[1]                           # other pull: other marker
    ba = {xy: colour for xy, colour, _ in bland_altman}
    for k in range(6):
        assert ba[(round(0.5 * (ref[k] + meas[k]), 9), round(meas[k] - ref[k], 9))] == \
            by_point[(ref[k], meas[k])][0]
    assert n_text == 4                # the statistics box and the three B-A line values
    with pytest.raises(ValueError, match=r"hue must have one entry per pair \(6\)"):
        plot_agreement(ref, meas, None, tmp_path / "b.png", quantity="d", unit="mm",
                       title="t", hue=roi[:2])
    with pytest.raises(ValueError, match="at most 8 markers"):
        plot_agreement(np.arange(9.0), np.arange(9.0) + 0.1, None, tmp_path / "b.png",
                       quantity="d", unit="mm", title="t", shape=[str(k) for k in range(9)])


@pytest.mark.parametrize("kwargs, match", [
    ({"measured": np.ones(4)}, "same length"),
    ({"labels": ["a", "b"]}, "one entry per pair"),
    ({"reference": np.ones(12)}, "all equal"),
    ({"ddof": 12}, "ddof"),
    ({"reference": np.full(12, np.nan)}, "finite"),
])
def test_agreement_rejects_bad_input(tmp_path, kwargs, match):
    ref, meas, labels = pairs()
    args = {"reference": ref, "measured": meas, "labels": labels, "ddof": 0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        plot_agreement(args["reference"], args["measured"], args["labels"],
                       tmp_path / "a.png", quantity="q", unit="mm", ddof=args["ddof"],
                       title="t", dpi=DPI)
    assert not (tmp_path / "a.png").exists()


# ----------------------------------------------------------------- heatmaps


def test_heatmaps_png_and_determinism(tmp_path):
    rng = np.random.default_rng(1)
    cond = [f"{k} mm" for k in range(1, 6)]
    mats = {"CD (mm)": rng.uniform(0, 1, (5, 5)), "ΔCD (mm)": rng.uniform(0, 3, (5, 5)),
            "F-score": rng.uniform(0.5, 1, (5, 5))}
    mats["F-score"][0, 1] = np.nan
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for p in (a, b):
        plot_heatmaps(cond, mats, p, title="cross-condition", dpi=DPI)
    assert a.read_bytes() == b.read_bytes()
    h, w = decode(a).shape[:2]
    # At most the page width (7.5 in); wrapped into rows when the panels do not fit.
    assert 300 < w <= 600 and 150 < h < 800


def test_heatmaps_reject_non_square(tmp_path):
    with pytest.raises(ValueError, match=r"must be \(3, 3\)"):
        plot_heatmaps(["a", "b", "c"], {"CD (mm)": np.ones((3, 2))}, tmp_path / "h.png",
                      title="t", dpi=DPI)
    with pytest.raises(ValueError, match="non-empty"):
        plot_heatmaps(["a"], {}, tmp_path / "h.png", title="t", dpi=DPI)


# --------------------------------------------------------------- graph maps


def test_graph_maps_png_and_determinism(tmp_path):
    pts, edges = tube()
    u = pts[:, 0] / pts[:, 0].max()
    panels = [{"title": "vertex", "points": pts, "edges": edges, "vertex_values": u},
              {"title": "edge", "points": pts + 1.0, "edges": edges,
               "edge_values": np.linspace(0, 2, len(edges))}]
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for p in (a, b):
        plot_graph_maps(panels, p, quantity="|u|", unit="mm", title="maps", dpi=DPI)
    assert a.read_bytes() == b.read_bytes()
    h, w = decode(a).shape[:2]
    assert 300 < w < 700 and 100 < h < 800


def test_vertex_maps_colour_each_edge_by_its_vertices_mean(tmp_path, monkeypatch):
    """Issue 19: a vertex-valued map (displacement) colours the edges by the mean of
    their two vertices' values, hot edges drawn last, and leaves out an edge with a NaN
    vertex; the vertices are drawn over them in their own values."""
    import matplotlib.collections
    import matplotlib.figure

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        ax = fig.axes[0]
        lines = [c for c in ax.collections if isinstance(c, matplotlib.collections.LineCollection)]
        dots = [c for c in ax.collections if isinstance(c, matplotlib.collections.PathCollection)]
        drawn.append((np.asarray(lines[0].get_array()), len(lines[0].get_segments()),
                      np.sort(np.ma.masked_invalid(dots[0].get_array()).compressed()),
                      ax.collections.index(lines[0]) < ax.collections.index(dots[0])))
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    points = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    values = np.array([0.0, 2.0, 4.0, np.nan])
    plot_graph_maps([{"title": "a", "points": points, "edges": edges, "vertex_values": values}],
                    tmp_path / "m.png", quantity="|u|", unit="mm", title="t", dpi=DPI)
    along, n_segments, vertex_colours, under = drawn[0]
    np.testing.assert_allclose(along, [1.0, 3.0])     # (0+2)/2, (2+4)/2; NaN edges out
    assert n_segments == 2 and under
    np.testing.assert_allclose(vertex_colours, [0.0, 2.0, 4.0])


def test_graph_maps_draw_the_rest_shape_in_grey_under_the_deformed_one(tmp_path, monkeypatch):
    """Issue 19: a map at a deformed frame shows the rest geometry (panel
    ``rest_points``) as light grey edges beneath, and the axes hold both."""
    import matplotlib.collections
    import matplotlib.colors
    import matplotlib.figure

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        ax = fig.axes[0]
        lines = [c for c in ax.collections if isinstance(c, matplotlib.collections.LineCollection)]
        drawn.append(([np.asarray(c.get_segments()) for c in lines],
                      matplotlib.colors.to_hex(lines[0].get_colors()[0]), ax.get_xlim()))
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    rest = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    moved = rest + [3.0, 0.0, 0.0]
    edges = np.array([[0, 1], [1, 2]])
    plot_graph_maps([{"title": "a", "points": moved, "rest_points": rest, "edges": edges,
                      "edge_values": np.array([1.0, 2.0])}], tmp_path / "m.png",
                    quantity="|s|", unit="MPa", title="t", dpi=DPI)
    (under, over), colour, xlim = drawn[0]
    np.testing.assert_allclose(under, rest[:, :2][edges])      # the rest shape, first
    np.testing.assert_allclose(np.sort(over[:, :, 0], axis=None), np.sort(moved[:, 0][edges], axis=None))
    assert colour == "#dbdbdb" and xlim[0] < 0.0 and xlim[1] > 4.0


def test_graph_maps_shared_scale_shows_hot_colour_only_where_hot(tmp_path):
    pts, edges = square_graph()
    cold = np.zeros(len(edges))
    # Hot edges in the left part of the graph, so in the middle of the image.
    hot = np.where(pts[edges].mean(axis=1)[:, 0] < 10.0, 5.0, 0.0)
    # Colour bar on the right: the left third of the image is the first panel only.
    two = [{"title": "cold", "points": pts, "edges": edges, "edge_values": cold},
           {"title": "hot", "points": pts, "edges": edges, "edge_values": hot}]
    plot_graph_maps(two, tmp_path / "two.png", quantity="|s|", unit="MPa", ncols=2,
                    title="t", dpi=150)
    image = decode(tmp_path / "two.png")
    w = image.shape[1]
    mask = high_colour_mask(image)
    assert not mask[:, : w // 3].any(), "the all-zero panel shows the high colour"
    assert mask[:, w // 3: int(0.75 * w)].sum() > 20, "the hot edge is not drawn hot"

    # Without a hot edge anywhere, no high colour outside the colour bar.
    both_cold = [dict(p, edge_values=cold) for p in two]
    plot_graph_maps(both_cold, tmp_path / "cold.png", quantity="|s|", unit="MPa",
                    vmax=5.0, ncols=2, title="t", dpi=150)
    cold_mask = high_colour_mask(decode(tmp_path / "cold.png"))
    assert not cold_mask[:, : int(0.75 * w)].any()

    # The scale is shared: a constant 0.5 panel beside a 5.0 edge is dark, while
    # the same panel alone (its own maximum) is drawn in the high colour.
    half = np.full(len(edges), 0.5)
    shared = [{"title": "half", "points": pts, "edges": edges, "edge_values": half},
              {"title": "hot", "points": pts, "edges": edges, "edge_values": hot + half}]
    plot_graph_maps(shared, tmp_path / "shared.png", quantity="|s|", unit="MPa", ncols=2,
                    title="t", dpi=150)
    assert not high_colour_mask(decode(tmp_path / "shared.png"))[:, : w // 3].any()
    plot_graph_maps(shared[:1], tmp_path / "alone.png", quantity="|s|", unit="MPa",
                    title="t", dpi=150)
    alone = decode(tmp_path / "alone.png")
    assert high_colour_mask(alone)[:, : alone.shape[1] // 2].sum() > 20


@pytest.mark.parametrize("change, match", [
    ({"edge_values": np.zeros(3)}, r"edge_values must have shape \(E,\)"),
    ({"vertex_values": np.zeros(5), "edge_values": None}, r"vertex_values must have shape \(K,\)"),
    ({"vertex_values": np.zeros(64)}, "exactly one"),
    ({"points": np.zeros((64, 2))}, r"\(K, 3\)"),
    ({"edges": np.array([[0, 64]])}, r"\[0, K\)"),
    ({"edge_values": None}, "exactly one"),
    ({"rest_points": np.zeros((3, 3))}, "rest_points must be finite and shaped like points"),
    ({"rest_points": np.full((64, 3), np.nan)}, "rest_points must be finite"),
])
def test_graph_maps_reject_bad_panels(tmp_path, change, match):
    pts, edges = square_graph()
    panel = {"title": "p", "points": pts, "edges": edges, "edge_values": np.ones(len(edges))}
    panel.update(change)
    with pytest.raises(ValueError, match=match):
        plot_graph_maps([panel], tmp_path / "g.png", quantity="q", unit="mm", title="t",
                        dpi=DPI)
    assert not (tmp_path / "g.png").exists()


def test_maps_face_the_vessel_whichever_way_it_lies(tmp_path, monkeypatch):
    """Issue 19: the default projection drops the world axis nearest the best-fit
    plane's normal: a graph standing in the x-z plane is drawn in x and z."""
    import matplotlib.figure

    from vessel4d.plotting import plane_axes

    rng = np.random.default_rng(5)
    in_plane = rng.uniform(-20, 20, size=(200, 2))
    for normal, expected in (((0.1, 0.2, 0.97), (0, 1)), ((0.2, 0.9, 0.3), (0, 2)),
                             ((-0.8, 0.5, 0.2), (1, 2))):
        n = np.asarray(normal) / np.linalg.norm(normal)
        u = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        points = in_plane[:, :1] * u + in_plane[:, 1:] * v + rng.normal(0, 0.3, (200, 1)) * n
        assert plane_axes(points + [100.0, -50.0, 7.0]) == expected
    assert plane_axes(np.zeros((2, 3))) == (0, 1)
    labels = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        labels.append((fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()))
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    upright = np.column_stack([in_plane[:, 0], rng.normal(0, 0.3, 200), in_plane[:, 1]])
    edges = np.column_stack([np.arange(199), np.arange(1, 200)])
    panel = {"title": "a", "points": upright, "edges": edges, "vertex_values": np.ones(200)}
    plot_graph_maps([panel], tmp_path / "u.png", quantity="q", unit="mm", title="t", dpi=DPI)
    plot_graph_maps([panel], tmp_path / "v.png", quantity="q", unit="mm", title="t",
                    axes=(0, 1), dpi=DPI)
    assert labels == [("x (mm)", "z (mm)"), ("x (mm)", "y (mm)")]


def test_graph_maps_reject_bad_axes_and_vmax(tmp_path):
    pts, edges = square_graph()
    panel = {"title": "p", "points": pts, "edges": edges, "edge_values": np.ones(len(edges))}
    with pytest.raises(ValueError, match="axes"):
        plot_graph_maps([panel], tmp_path / "g.png", quantity="q", unit="mm", axes=(0, 0),
                        title="t")
    with pytest.raises(ValueError, match="vmax"):
        plot_graph_maps([panel], tmp_path / "g.png", quantity="q", unit="mm", vmax=0.0,
                        title="t")


# --------------------------------------------------------- stress histogram


def test_stress_histogram_statistics_and_png(tmp_path):
    rng = np.random.default_rng(2)
    values = rng.lognormal(-5, 1.5, 2000)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for p in (a, b):
        out = plot_stress_histogram(values, p, title="stress", dpi=DPI)
    assert a.read_bytes() == b.read_bytes()
    assert out["median"] == pytest.approx(np.median(values), rel=1e-12)
    assert out["p90"] == pytest.approx(np.percentile(values, 90), rel=1e-12)
    assert out["max"] == values.max()
    h, w = decode(a).shape[:2]
    assert (h, w) == (224, 280)  # 3.5 x 2.8 in


def test_stress_histogram_rejects_bad_values(tmp_path):
    with pytest.raises(ValueError, match=">= 0"):
        plot_stress_histogram([0.1, -0.2], tmp_path / "s.png", title="t")
    with pytest.raises(ValueError, match="empty"):
        plot_stress_histogram([], tmp_path / "s.png", title="t")
    with pytest.raises(ValueError, match="finite"):
        plot_stress_histogram([0.1, np.inf], tmp_path / "s.png", title="t")


# ------------------------------------------------------------ regional bars


def test_regional_bars_png_and_determinism(tmp_path):
    rois = ["R1", "R2", "R3", "R4", "R5"]
    groups = {"GT 3 mm": [0.5, 1.2, 0.8, 0.3, 1.1], "Ours 3 mm": [0.55, 1.1, np.nan, 0.35, 1.0]}
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for p in (a, b):
        plot_regional_bars(rois, groups, p, quantity="Displacement", unit="mm",
                           title="regional", dpi=DPI)
    assert a.read_bytes() == b.read_bytes()
    h, w = decode(a).shape[:2]
    assert 250 < w < 700 and 150 < h < 400


def test_regional_bars_pair_each_reference_with_its_group_in_one_colour(tmp_path, monkeypatch):
    """Issue 19: GT and ours of the same pull share a hue (GT hatched and outlined, just
    left of ours), pairs stand apart, the legend names each hue once and each style once,
    and per-bar numbers are dropped when they would crowd the figure."""
    import matplotlib.colors
    import matplotlib.figure

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        ax = fig.axes[0]
        drawn.append({"bars": [(p.get_x() + p.get_width() / 2, p.get_height(), p.get_hatch(),
                                matplotlib.colors.to_hex(p.get_facecolor()),
                                matplotlib.colors.to_hex(p.get_edgecolor()))
                               for p in ax.patches],
                      "legend": [t.get_text() for t in ax.get_legend().get_texts()],
                      "texts": len(ax.texts)})
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    rois = ["R1", "R2"]
    ours = {"1 mm": [1.0, 0.5], "3 mm": [3.1, 1.4]}
    truth = {"1 mm": [1.05, 0.6], "3 mm": [3.0, 1.5]}
    plot_regional_bars(rois, ours, tmp_path / "r.png", quantity="d", unit="mm", title="t",
                       references=truth, measured_label="ours", dpi=DPI)
    got = drawn[-1]
    assert got["legend"] == ["1 mm", "3 mm", "GT", "ours"]
    bars = sorted(got["bars"])                       # by x: R1's four, then R2's
    assert [round(b[1], 6) for b in bars] == [1.05, 1.0, 3.0, 3.1, 0.6, 0.5, 1.5, 1.4]
    for k in range(0, 8, 2):
        (x_ref, _, hatch, face_ref, edge_ref), (x_ours, _, solid_hatch, face, _) = bars[k:k + 2]
        assert hatch == "////" and not solid_hatch and face_ref == "#ffffff"
        assert edge_ref == face and x_ref < x_ours      # the pair's one hue; GT left
    assert bars[1][3] != bars[3][3]                     # the two pulls differ in hue
    within, between = bars[1][0] - bars[0][0], bars[2][0] - bars[1][0]
    assert between == pytest.approx(within * 4 / 3)     # a third of a bar between pairs
    assert got["texts"] == 8                            # 8 bars: each labelled
    many = {f"{m} mm": np.arange(5.0) + m for m in range(1, 6)}
    plot_regional_bars([f"R{i}" for i in range(1, 6)], many, tmp_path / "m.png", quantity="d",
                       unit="mm", title="t", references=many, dpi=DPI)
    assert drawn[-1]["texts"] == 0 and len(drawn[-1]["bars"]) == 50
    plot_regional_bars(rois, ours, tmp_path / "m.png", quantity="d", unit="mm", title="t",
                       value_labels=False, dpi=DPI)
    assert drawn[-1]["texts"] == 0 and drawn[-1]["legend"] == ["1 mm", "3 mm"]
    with pytest.raises(ValueError, match=r"references \['2 mm'\] name no group"):
        plot_regional_bars(rois, ours, tmp_path / "x.png", quantity="d", unit="mm", title="t",
                           references={"2 mm": [1.0, 2.0]})
    with pytest.raises(ValueError, match=r"reference '1 mm' must have one value per ROI"):
        plot_regional_bars(rois, ours, tmp_path / "x.png", quantity="d", unit="mm", title="t",
                           references={"1 mm": [1.0]})


def test_regional_bars_reject_length_mismatch(tmp_path):
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        plot_regional_bars(["R1", "R2", "R3"], {"cervical": [1.0, 2.0]}, tmp_path / "r.png",
                           quantity="q", unit="mm", title="t")


def test_regional_response_draws_ours_and_the_reference_per_roi(tmp_path, monkeypatch):
    import matplotlib.figure

    from vessel4d.figures import plot_regional_response

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        drawn.append([[(line.get_linestyle(), list(line.get_ydata())) for line in ax.lines]
                      for ax in fig.axes])
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    m = [1.0, 3.0]
    ours = {"displacement": [[1.0, 3.1], [0.3, 0.9]], "stress": [[0.01, 0.03], [0.02, np.nan]]}
    ref = {"displacement": [[1.02, 3.07], [0.30, 0.91]], "stress": [[0.005, 0.014], [0.01, 0.03]]}
    plot_regional_response(m, ours, ref, tmp_path / "r.png", rois=["R1", "R3"], title="t", dpi=DPI)
    assert decode(tmp_path / "r.png").shape[2] >= 3
    disp, stress = drawn[0][0], drawn[0][1]
    # Per ROI: ours solid, then the reference dashed, in ROI order.
    assert disp == [("-", [1.0, 3.1]), ("--", [1.02, 3.07]), ("-", [0.3, 0.9]), ("--", [0.30, 0.91])]
    assert stress[3] == ("--", [0.01, 0.03]) and np.isnan(stress[2][1][1])
    with pytest.raises(ValueError, match=r"reference stress must have shape \(2, 2\)"):
        plot_regional_response(m, ours, dict(ref, stress=[[1.0, 2.0]]), tmp_path / "x.png",
                               rois=["R1", "R3"], title="t")


# ------------------------------------------------------------------ titles


def test_synthetic_prefix_in_title(tmp_path, monkeypatch):
    import matplotlib.figure

    seen = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        seen.append(fig._suptitle.get_text() if fig._suptitle else
                    fig.axes[0].get_title())
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    plot_stress_histogram([0.0, 1.0], tmp_path / "s.png", title="stress", dpi=DPI)
    plot_regional_bars(["R1"], {"g": [1.0]}, tmp_path / "r.png", quantity="q", unit="mm",
                       title="bars", synthetic=False, dpi=DPI)
    plot_heatmaps(["a"], {"m": [[1.0]]}, tmp_path / "h.png", title="SYNTHETIC: h", dpi=DPI)
    assert seen == ["SYNTHETIC: stress", "bars", "SYNTHETIC: h"]


def test_agreement_box_and_legend_leave_the_points_visible():
    """A stress-like agreement (slope 3: the points crowd the upper left, where the stats
    box used to sit) moves the box and the legend to corners without points."""
    import matplotlib.pyplot as plt

    from vessel4d.figures import _clear_corners, _points_under

    rng = np.random.default_rng(3)
    x = np.concatenate([np.linspace(0.0, 0.06, 20), [0.05]])
    y = 3.0 * x + rng.normal(0, 0.003, x.size)
    y[-1] = 0.2  # the one point the old box hid (R3 at 5 mm)
    fig, ax = plt.subplots(figsize=(3.5, 3.5), dpi=DPI)
    try:
        lim = (-0.02, 0.22)
        ax.plot(lim, lim, label="identity")
        ax.scatter(x, y)
        ax.set_xlim(lim)
        ax.set_ylim(lim)
        box = ax.text(0.03, 0.97, "slope = 3.000\nintercept = 0.000 MPa\n$R^2$ = 0.99",
                      transform=ax.transAxes, ha="left", va="top", fontsize=8,
                      bbox={"boxstyle": "round,pad=0.3"})
        legend = ax.legend(loc="lower right")
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        centres = ax.transData.transform(np.column_stack([x, y]))
        r = 3.0 * DPI / 72.0
        assert _points_under(box.get_window_extent(renderer).extents, centres, r) > 0
        _clear_corners(fig, ax, x, y, box, legend)
        fig.canvas.draw()
        b = box.get_window_extent(renderer)
        g = legend.get_window_extent(renderer)
        assert _points_under(b.extents, centres, r) == 0
        assert _points_under(g.extents, centres, r) == 0
        assert not b.overlaps(g)
    finally:
        plt.close(fig)


# ------------------------------------------------------------ ROI time series


def test_roi_timeseries_draw_every_roi_and_mark_its_peak(tmp_path, monkeypatch):
    """Issue 19 (the paper's d_ROI(t), s_ROI(t)): one line per ROI and panel with the
    given values, a marker at each ROI's maximum, shared colours across the panels."""
    import matplotlib.figure

    from vessel4d.figures import plot_roi_timeseries

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        drawn.append([[(line.get_linestyle(), line.get_color(), list(line.get_xdata()),
                        list(line.get_ydata())) for line in ax.lines] for ax in fig.axes])
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    t = np.array([0.0, 0.05, 0.1, 0.15])
    disp = np.array([[0.0, 1.0, 2.0, 3.0], [0.0, 0.5, 0.4, 0.3]])
    stress = np.array([[0.0, 0.02, 0.01, 0.03], [0.0, np.nan, 0.05, 0.04]])
    plot_roi_timeseries(t, disp, stress, ["R1", "R2"], tmp_path / "ts.png", title="t", dpi=DPI)
    assert decode(tmp_path / "ts.png").shape[2] >= 3
    for panel, values in zip(drawn[0], (disp, stress)):
        lines = [x for x in panel if x[0] == "-"]
        peaks = [x for x in panel if x[0] == "None"]
        assert len(lines) == 2 and len(peaks) == 2
        for r in range(2):
            np.testing.assert_array_equal(lines[r][3], values[r])
            k = int(np.nanargmax(values[r]))
            assert peaks[r][2:] == ([t[k]], [values[r, k]]) and peaks[r][1] == lines[r][1]
        assert lines[0][1] != lines[1][1]
    assert [x[1] for x in drawn[0][0] if x[0] == "-"] == [x[1] for x in drawn[0][1] if x[0] == "-"]
    # The surface strain as a third panel; a negative E1 keeps its sign on the axis.
    strain = np.array([[0.0, 0.01, 0.02, 0.015], [0.0, -0.01, -0.02, -0.005]])
    plot_roi_timeseries(t, disp, stress, ["R1", "R2"], tmp_path / "ts3.png", title="t",
                        strain=strain, dpi=DPI)
    assert len(drawn[1]) == 3
    lines = [x for x in drawn[1][2] if x[0] == "-"]
    np.testing.assert_array_equal(lines[1][3], strain[1])
    with pytest.raises(ValueError, match=r"strain must be \(R, T\)"):
        plot_roi_timeseries(t, disp, stress, ["R1", "R2"], tmp_path / "x.png", title="t",
                            strain=strain[:1])
    with pytest.raises(ValueError, match=r"stress_mpa must be \(R, T\) = \(2, 4\)"):
        plot_roi_timeseries(t, disp, stress[:, :3], ["R1", "R2"], tmp_path / "x.png", title="t")
    with pytest.raises(ValueError, match="strictly increasing"):
        plot_roi_timeseries(t[::-1], disp, stress, ["R1", "R2"], tmp_path / "x.png", title="t")
    assert not (tmp_path / "x.png").exists()


def test_condition_timeseries_one_line_per_trial_coloured_by_condition(tmp_path, monkeypatch):
    """Issue 19: per ROI panel, each trial's values against its own times, one colour per
    condition, one y range for all panels that holds the largest value."""
    import matplotlib.figure

    from vessel4d.figures import plot_condition_timeseries

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        drawn.append([([(line.get_color(), list(line.get_xdata()), list(line.get_ydata()))
                        for line in ax.lines], ax.get_ylim()) for ax in fig.axes if ax.lines])
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    series = [{"condition": "A", "time_s": [0.0, 0.1, 0.2], "values": [[0.0, 1.0, 2.0], [0.0, 0.1, 0.2]]},
              {"condition": "B", "time_s": [0.0, 0.05], "values": [[0.0, 0.5], [0.0, 7.0]]},
              {"condition": "A", "time_s": [0.0, 0.1, 0.2], "values": [[0.0, 0.9, 1.8], [0.0, 0.2, 0.1]]}]
    plot_condition_timeseries(series, tmp_path / "c.png", rois=["R1", "R2"], quantity="d",
                              unit="mm", title="t", dpi=DPI)
    panels = drawn[0]
    assert len(panels) == 2
    for r, (lines, ylim) in enumerate(panels):
        assert [x[1:] for x in lines] == [(list(s["time_s"]), list(np.asarray(s["values"])[r]))
                                          for s in series]
        assert lines[0][0] == lines[2][0] != lines[1][0]      # A, B, A
        assert ylim[0] == 0.0 and ylim[1] >= 7.0               # shared, holds R2's 7 mm
    with pytest.raises(ValueError, match=r"series 1: values must be \(R, T\) = \(2, 2\)"):
        plot_condition_timeseries([series[0], dict(series[1], values=[[0.0, 1.0]])],
                                  tmp_path / "x.png", rois=["R1", "R2"], quantity="d",
                                  unit="mm", title="t")
    assert not (tmp_path / "x.png").exists()


def test_roi_locations_colour_the_members_in_two_views(tmp_path, monkeypatch):
    """Issue 19 (Fig. 4): each ROI's members drawn in its colour at their projected
    positions in the best-fit plane view and the orthogonal one, one label per ROI and
    view, the legend naming name and label; an ROI without a vertex is refused."""
    import matplotlib.figure

    from vessel4d.figures import plot_roi_locations

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        drawn.append([([c.get_offsets().data.copy() for c in ax.collections[1:]],
                       [t.get_text() for t in ax.texts], ax.get_xlabel(), ax.get_ylabel())
                      for ax in fig.axes])
        drawn.append([t.get_text() for t in fig.axes[0].get_legend().get_texts()])
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    rng = np.random.default_rng(0)
    # A flat-ish vessel in the (x, z) plane: the first view must be (x, z), then (x, y).
    points = np.column_stack([np.linspace(0, 30, 40), rng.normal(0, 0.2, 40),
                              np.sin(np.linspace(0, 3, 40)) * 8])
    edges = np.column_stack([np.arange(39), np.arange(1, 40)])
    member = np.zeros((2, 40), bool)
    member[0, :5], member[1, 20:26] = True, True
    plot_roi_locations(points, edges, member, ["R1", "R2"], ["root", "bend"],
                       tmp_path / "rois.png", title="t", dpi=DPI)
    views, legend = drawn
    assert [v[2:] for v in views] == [("x (mm)", "z (mm)"), ("x (mm)", "y (mm)")]
    for view, (u, v) in zip(views, ((0, 2), (0, 1))):
        offsets, texts = view[0], view[1]
        np.testing.assert_allclose(offsets[0], points[~member.any(axis=0)][:, [u, v]])
        np.testing.assert_allclose(offsets[1], points[member[0]][:, [u, v]])
        np.testing.assert_allclose(offsets[2], points[member[1]][:, [u, v]])
        assert sorted(texts) == ["R1", "R2"]
    assert legend == ["R1: root", "R2: bend"]
    assert decode(tmp_path / "rois.png").shape[2] >= 3
    member[1] = False
    with pytest.raises(ValueError, match=r"ROIs \['R2'\] have no vertex"):
        plot_roi_locations(points, edges, member, ["R1", "R2"], ["a", "b"], tmp_path / "x.png",
                           title="t")
    assert not (tmp_path / "x.png").exists()


def test_pipeline_figure_draws_each_stage(tmp_path, monkeypatch):
    """Issue 19 (Fig. 2): six panels with the given images, the Gaussians in their
    colours, the clusters and graph, and the stress map at the deformed positions."""
    import matplotlib.figure

    from vessel4d.figures import plot_pipeline

    drawn = []
    original = matplotlib.figure.Figure.savefig

    def spy(fig, *args, **kwargs):
        drawn.append([(ax.get_title(loc="left"), [im.get_array() for im in ax.images],
                       list(ax.collections)) for ax in fig.axes])
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    rng = np.random.default_rng(1)
    raw = rng.integers(0, 255, (40, 60, 3), dtype=np.uint8)
    mask = np.zeros((40, 60), bool)
    mask[10:20, 5:50] = True
    rest = np.column_stack([np.linspace(0, 10, 12), np.zeros(12), np.zeros(12)])
    rest[:, 1] = np.sin(rest[:, 0])
    edges = np.column_stack([np.arange(11), np.arange(1, 12)])
    stress = np.linspace(0.0, 0.02, 11)
    gaussians = rest[rng.integers(0, 12, 200)] + rng.normal(0, 0.1, (200, 3))
    plot_pipeline({"raw": raw, "mask": mask, "crop": raw[5:25, 0:60], "view": "cam3",
                   "gaussians": gaussians, "gaussian_colors": rng.uniform(0, 1, (200, 3)),
                   "clustered": gaussians[:150], "cluster_labels": np.arange(150) % 12 - 1,
                   "rest": rest, "edges": edges, "deformed": rest + [0.5, 0, 0],
                   "edge_stress": stress, "frame": 7}, tmp_path / "p.png", title="t", dpi=DPI)
    panels = drawn[0][:6]
    titles = [t for t, _, _ in panels]
    assert titles[0] == "a  raw view (cam3)" and titles[5] == "f  stress proxy, frame 7"
    assert titles[3] == "d  200 Gaussians, t = 0"
    assert titles[4] == "e  clusters, graph (12 v, 11 e)"
    # Panels a and b show the part of the image around the mask (rows 10-19, cols 5-49).
    from vessel4d.figures import _mask_box

    x0, x1, y0, y1 = _mask_box(mask)
    assert x0 < 5 and x1 > 49 and y0 < 10 and y1 > 19 and x1 - x0 < 60
    np.testing.assert_array_equal(panels[0][1][0], raw)
    assert np.asarray(panels[1][1][1])[15, 10, 3] > 0 and np.asarray(panels[1][1][1])[0, 0, 3] == 0
    np.testing.assert_allclose(panels[3][2][0].get_offsets(), gaussians[:, :2])
    lines = panels[5][2][-1]  # the coloured edges, at the deformed positions
    np.testing.assert_allclose(lines.get_array(), stress)
    np.testing.assert_allclose(np.asarray(lines.get_segments())[:, 0, 0], rest[:-1, 0] + 0.5)
    with pytest.raises(ValueError, match="missing"):
        plot_pipeline({"raw": raw}, tmp_path / "x.png", title="t")


def test_seed_pulls_groups_the_runs_of_each_trial(tmp_path):
    """Issue 19: the seed study's regional bars take the seed mean and SD per ROI and pull
    from every run's ROI table (a run is <trial>_seed<k>; the base trial is seed 0)."""
    import pandas as pd

    from vessel4d.stages.report import _seed_pulls

    paths = []
    for trial, value in (("p5", 1.0), ("p5_seed1", 2.0), ("p5_seed2", 4.0), ("bulk", 9.0)):
        path = tmp_path / f"{trial}.csv"
        pd.DataFrame({"trial": trial, "condition": "bulk" if trial == "bulk" else "pull",
                      "magnitude_mm": 5.0, "roi": ["R1", "R2"],
                      "scf_displacement_mm": [value, 10 * value]}).to_csv(path, index=False)
        paths.append(path)
    rows = _seed_pulls(paths)
    assert set(rows["base"]) == {"p5"} and set(rows["seed_count"]) == {3}
    stats = rows.groupby("roi")["scf_displacement_mm"].agg(["mean", "std"])
    np.testing.assert_allclose(stats.loc["R1"], [7 / 3, np.std([1, 2, 4], ddof=1)])
    assert _seed_pulls([]) is None
    with pytest.raises(ValueError, match="different seed counts"):
        extra = tmp_path / "p1.csv"
        pd.DataFrame({"trial": "p1", "condition": "pull", "magnitude_mm": 1.0, "roi": ["R1"],
                      "scf_displacement_mm": [0.1]}).to_csv(extra, index=False)
        _seed_pulls([*paths, extra])
