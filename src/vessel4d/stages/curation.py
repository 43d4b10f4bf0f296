"""Automatic curation suggestions for the t = 0 graph (``curation_suggested.yaml``)."""

from __future__ import annotations

import os

import numpy as np

from vessel4d.graph.filtering import FilterSettings
from vessel4d.io import read_artifact
from vessel4d.stages.common import PathLike, _primitives_at_t0, log


def suggest_curation(graph_path: PathLike, trajectories: PathLike, out: PathLike, *,
                     views: PathLike | None = None,
                     min_opacity: float = FilterSettings.min_opacity,
                     **options) -> None:
    """Automatic curation suggestions for the t = 0 graph, written as a curation file.

    Parameters
    ----------
    graph_path : path-like
        The uncurated ``graph`` artifact.
    trajectories : path-like
        The reconstruction: its t = 0 primitive centres (opacity >= ``min_opacity``,
        valid at t = 0) sample the surface.
    out : path-like
        The suggestion file (``curation_suggested.yaml``), readable by
        :func:`vessel4d.io.regions.read_curation`.
    views : path-like, optional
        The trial's ``views`` artifact: its t = 0 masks and cameras give the
        silhouette test of spanning edges. Without it no edge is proposed as
        spanning (see :func:`vessel4d.graph.autocurate.suggest_curation`).
    **options
        Keyword arguments of :func:`vessel4d.graph.autocurate.suggest_curation`.
    """
    from vessel4d.graph import autocurate
    from vessel4d.io import open_artifact
    from vessel4d.io.regions import write_curation

    g = read_artifact(graph_path, "graph")
    t0 = _primitives_at_t0(trajectories)
    rest, edges = g["rest_positions"], g["edges"]
    keep = np.ones(len(t0["positions"]), dtype=bool)
    if t0["opacity"] is not None:
        keep &= t0["opacity"] >= min_opacity
    if t0["valid"] is not None:
        keep &= t0["valid"]
    outside = None
    if views:
        with open_artifact(views, "views") as v:
            # Sampled like the surface gaps (autocurate.suggest_curation's defaults).
            outside = autocurate.edge_silhouette_excess(
                rest, edges, v["masks"][:, 0], v["K"][:], v["R_cam_world"][:],
                v["t_cam_world"][:], spacing_mm=options.get("sample_spacing_mm", 0.1),
                end_margin_mm=options.get("end_margin_mm", 0.0))
    else:
        log.warning("%s: no views, so no spanning-edge suggestions (the silhouette test "
                    "needs the masks)", graph_path)
    crop = {key: (None if options.get(key) is None else np.asarray(options[key], float))
            for key in ("crop_box_mm", "crop_center_mm", "crop_axis")}
    result = autocurate.suggest_curation(
        rest, edges, t0["positions"][keep], outside_px=outside,
        **{**options, **crop})
    summary = result.summary
    log.info("curation suggestions: %s", summary)
    header = "\n".join([
        "Automatic curation suggestions (vessel4d suggest_curation), position-keyed.",
        f"graph: {os.fspath(graph_path)}",
        f"{summary['spanning_edges']} spanning edges ({summary['spanning_test']}), "
        f"{summary['extraneous_clusters']} extraneous clusters of {summary['vertices']} "
        f"vertices / {summary['edges']} edges.",
        "Review them with `vessel4d curate TRIAL`; they are applied only with",
        "auto_curation.apply: true, where a trial has no curation file of its own.",
    ])
    write_curation(out, result.curation, header=header)
