"""Report stages: the paper's validation figures, per-trial videos and the condition
comparison.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from vessel4d import metrics
from vessel4d.errors import InputError
from vessel4d.io import atomic_path, read_artifact
from vessel4d.stages.common import PathLike, WHOLE_VESSEL, write_csv


def _robust_vmax(panels, *, percentile: float = 99.0) -> float:
    """Shared colour-scale top: a high percentile over every panel's values.

    A few short mesh edges or outlier graph edges would otherwise set the scale and
    leave every map dark; values above it show the top colour.
    """
    values = np.concatenate([np.ravel(p.get("vertex_values", p.get("edge_values")))
                             for p in panels])
    return max(float(np.percentile(values, percentile)), 1e-9)


def _last_frame_maps(metrics_path, tracks_path, gt_path, variant):
    """(ours, gt) panel data at the last frame: the deformed positions, the rest
    positions, edges, |u| and |sigma|."""
    result = read_artifact(metrics_path, "metrics")
    tracks = read_artifact(tracks_path, "tracks")
    gt = read_artifact(gt_path, "synthetic-gt")
    ours = {"points": tracks[f"{variant}/vertices"][-1], "rest_points": result["rest_positions"],
            "edges": result["edges"],
            "displacement": result[f"{variant}/vertex_displacement_mm"][-1],
            "stress": np.abs(result[f"{variant}/edge_stress_mpa"][-1])}
    mesh, mesh_edges = gt["mesh/vertices"], gt["mesh/edges"]
    gt_stress = metrics.neo_hookean_stress(metrics.edge_stretch(mesh[[0, -1]], mesh_edges))
    truth = {"points": mesh[-1], "rest_points": mesh[0], "edges": mesh_edges,
             "displacement": np.linalg.norm(mesh[-1] - mesh[0], axis=1),
             "stress": np.abs(gt_stress[-1])}
    return ours, truth, gt.attrs


def _gt_regional_response(per_roi: pd.DataFrame, path: Path) -> None:
    """Our phantom's GT response to the pull sweep against the paper's Table S2 GT."""
    from vessel4d import figures
    from vessel4d.validation import paper

    magnitudes, rois, ours = paper.gt_pull_response(per_roi)
    figures.plot_regional_response(magnitudes, ours, paper.table_s2_gt(rois, magnitudes), path,
                                   rois=rois, title="ground-truth regional response of the pull sweep")


def validation_figures(metrics_paths: Sequence[PathLike], tracks_paths: Sequence[PathLike],
                       gt_paths: Sequence[PathLike], roi_tables: Sequence[PathLike],
                       heatmap_csv: PathLike, out_dir: PathLike, *, ddof: int = 0,
                       seed_roi_tables: Sequence[PathLike] = ()) -> None:
    """The synthetic-validation figures (paper Figs. 5-9, S1-S2) into ``out_dir``.

    ``metrics_paths``, ``tracks_paths``, ``gt_paths`` and ``roi_tables`` are aligned per
    validated trial; the sweep must contain one bulk trial and at least one pull trial. All
    figures are titled SYNTHETIC and name the reconstruction source.
    """
    from vessel4d import figures, tables

    out = Path(out_dir)
    per_roi = pd.concat([pd.read_csv(p) for p in roi_tables], ignore_index=True)
    source = ", ".join(sorted(set(per_roi["source"])))
    # The surface strain E1 is ours (not in the paper).
    for quantity, unit in (("displacement", "mm"), ("stress", "MPa"), ("strain", "-")):
        for variant, suffix, label in (("scf", "scf", "with SCF"), ("raw", "no_scf", "without SCF")):
            ref, meas, labels = tables.agreement_pairs(per_roi, variant=variant, quantity=quantity)
            finite = np.isfinite(ref) & np.isfinite(meas)  # an ROI without triangles
            ref, meas = ref[finite], meas[finite]
            labels = [text for text, ok in zip(labels, finite) if ok]
            # agreement_pairs' labels are "<roi> <magnitude>mm": colour by ROI, mark by pull.
            roi, pull = zip(*(text.split(" ", 1) for text in labels))
            figures.plot_agreement(
                ref, meas, None, out / f"agreement_{quantity}_{suffix}.png",
                quantity=f"max-median {quantity}", unit=unit, ddof=ddof,
                hue=roi, shape=[p.replace("mm", " mm") for p in pull],
                title=f"{quantity} agreement, {label} ({source})")

    _gt_regional_response(per_roi, out / "gt_regional_response.png")

    heat = pd.read_csv(heatmap_csv)
    order = list(dict.fromkeys(heat["ground_truth"]))
    matrices = {name: heat.pivot(index="reconstruction", columns="ground_truth",
                                 values=column).loc[order, order].to_numpy()
                for name, column in (("CD (mm)", "cd_mm"), ("ΔCD (mm)", "delta_cd_mm"),
                                     ("F-score (1 mm)", "fscore_1mm"))}
    figures.plot_heatmaps(order, matrices, out / "heatmaps.png",
                          title=f"reconstruction (rows) vs GT (columns), {source}")

    maps = [_last_frame_maps(m, tr, g, "scf") + (m, tr, g)
            for m, tr, g in zip(metrics_paths, tracks_paths, gt_paths, strict=True)]
    bulk = [x for x in maps if x[2]["condition"] == "bulk"]
    pulls = sorted((x for x in maps if x[2]["condition"] == "pull"),
                   key=lambda x: x[2]["magnitude_mm"])
    if not bulk or not pulls:
        raise InputError("validation figures need one bulk and at least one pull trial")
    ours, truth, attrs, *_ = bulk[0]
    # The bulk stress map shares the pulling maps' scale: its noise floor then looks
    # as small as it is next to real deformation.
    pull_stress_vmax = _robust_vmax([{"edge_values": d["stress"]} for x in pulls for d in x[:2]])
    for quantity, unit, key in (("displacement", "mm", "vertex"), ("stress proxy |σ|", "MPa", "edge")):
        field = "displacement" if key == "vertex" else "stress"
        panels = [{"title": f"{who}", "points": d["points"], "rest_points": d["rest_points"],
                   "edges": d["edges"], f"{key}_values": d[field]}
                  for who, d in (("GT", truth), ("Ours", ours))]
        vmax = _robust_vmax(panels) if field == "displacement" else pull_stress_vmax
        figures.plot_graph_maps(panels, out / f"bulk_control_{field}.png", quantity=quantity,
                                unit=unit, vmax=vmax, title=f"bulk translation {attrs['magnitude_mm']:g} mm, "
                                                 f"last frame, deformed (grey: rest) ({source})")
    figures.plot_stress_histogram(ours["stress"], out / "bulk_stress_histogram.png",
                                  title=f"bulk control: |σ_e| at the last frame ({source})")
    for field, quantity, unit, key in (("displacement", "displacement", "mm", "vertex"),
                                       ("stress", "stress proxy |σ|", "MPa", "edge")):
        # One row of GT maps above one row of ours, a column per pull magnitude.
        panels = [{"title": f"{who} {attrs_p['magnitude_mm']:g} mm", "points": d["points"],
                   "rest_points": d["rest_points"], "edges": d["edges"], f"{key}_values": d[field]}
                  for who, index in (("GT", 1), ("Ours", 0))
                  for d, attrs_p in ((x[index], x[2]) for x in pulls)]
        figures.plot_graph_maps(panels, out / f"pulling_maps_{field}.png", quantity=quantity,
                                unit=unit, ncols=len(pulls), vmax=_robust_vmax(panels),
                                title=f"pulling, last frame, deformed (grey: rest) ({source})")
    pull_rows = per_roi[per_roi["condition"] == "pull"].sort_values(["magnitude_mm", "roi"])
    rois = list(dict.fromkeys(pull_rows["roi"]))
    seeds = _seed_pulls(seed_roi_tables)
    for field, column, quantity, unit in (("displacement", "displacement_mm", "max-median displacement", "mm"),
                                          ("stress", "stress_mpa", "max-median stress proxy", "MPa")):
        groups, truths, intervals = {}, {}, {}
        for magnitude, group in pull_rows.groupby("magnitude_mm", sort=True):
            group = group.set_index("roi").loc[rois]
            label = f"{magnitude:g} mm"
            truths[label] = group[f"gt_{column}"].to_numpy()
            groups[label] = group[f"scf_{column}"].to_numpy()
            if seeds is not None:
                # Bars: the seed mean; whiskers: +-1 SD over the seeds (ddof 1).
                values = seeds[seeds["magnitude_mm"] == magnitude].groupby("roi")[
                    f"scf_{column}"].agg(["mean", "std"]).reindex(rois)
                groups[label] = values["mean"].to_numpy()
                intervals[label] = np.column_stack([values["mean"] - values["std"],
                                                    values["mean"] + values["std"]])
        measured = ("ours (SCF)" if seeds is None else
                    f"ours (SCF), mean ± SD of {seeds['seed_count'].iloc[0]} seeds")
        figures.plot_regional_bars(rois, groups, out / f"regional_bars_{field}.png",
                                   quantity=quantity, unit=unit, references=truths,
                                   reference_label="GT", measured_label=measured,
                                   intervals=intervals or None,
                                   title=f"regional max-median {field} per pull ({source})")
    ours_scf, truth_p, attrs_p, metrics_path, tracks_path, gt_path = pulls[-1]
    ours_raw = _last_frame_maps(metrics_path, tracks_path, gt_path, "raw")[0]
    panels = [{"title": title, "points": d["points"], "rest_points": d["rest_points"],
               "edges": d["edges"], "edge_values": d["stress"]}
              for title, d in (("GT", truth_p), ("Ours with SCF", ours_scf),
                               ("Ours without SCF", ours_raw))]
    figures.plot_graph_maps(panels, out / "scf_stress_maps.png", quantity="stress proxy |σ|",
                            unit="MPa", vmax=_robust_vmax(panels), title=f"{attrs_p['magnitude_mm']:g} mm pull, last frame (deformed; grey: rest), "
                                              f"with and without SCF ({source})")


def _seed_pulls(seed_roi_tables):
    """The pull rows of the seed runs' ROI tables with ``seed_count`` (runs per trial), or
    None without seed tables. A seed run's ``trial`` is ``<base>_seed<k>``; every base
    must have the same number of runs."""
    if not seed_roi_tables:
        return None
    rows = pd.concat([pd.read_csv(p) for p in seed_roi_tables], ignore_index=True)
    rows = rows[rows["condition"] == "pull"].copy()
    rows["base"] = rows["trial"].str.replace(r"_seed\d+$", "", regex=True)
    counts = rows.groupby("base")["trial"].nunique()
    if counts.nunique() != 1:
        raise InputError(f"seed ROI tables: trials have different seed counts {counts.to_dict()}")
    rows["seed_count"] = int(counts.iloc[0])
    return rows


def roi_timeseries(metrics_path: PathLike, out_png: PathLike, *, synthetic: bool) -> None:
    """Every ROI's median displacement, stress proxy and surface strain E1 over time (the
    paper's d_ROI(t), s_ROI(t); the strain is ours) from ``metrics.h5``'s primary variant,
    into ``out_png``."""
    from vessel4d import figures

    result = read_artifact(metrics_path, "metrics")
    variant = result.attrs["primary_variant"]
    figures.plot_roi_timeseries(
        result["time_s"], result[f"{variant}/displacement_median_mm"],
        result[f"{variant}/stress_median_mpa"], [str(n) for n in result["roi_names"]],
        out_png, strain=result[f"{variant}/strain_median"], synthetic=synthetic,
        title=f"{Path(metrics_path).parent.name}: ROI medians over time ({variant})")


def roi_locations(metrics_path: PathLike, out_png: PathLike, *, synthetic: bool) -> None:
    """Where the trial's ROIs are on its t = 0 graph (the paper's Fig. 4), from
    ``metrics.h5`` (the members its metrics use), into ``out_png``."""
    from vessel4d import figures

    result = read_artifact(metrics_path, "metrics")
    figures.plot_roi_locations(
        result["rest_positions"], result["edges"], result["roi_membership"],
        [str(n) for n in result["roi_names"]], [str(x) for x in result["roi_labels"]],
        out_png, synthetic=synthetic,
        title=f"{Path(metrics_path).parent.name}: ROI locations")


def pipeline_figure(frames_path: PathLike, masks_path: PathLike, views_path: PathLike,
                    trajectories: PathLike, clusters: PathLike, tracks: PathLike,
                    metrics_path: PathLike, out_png: PathLike, *, synthetic: bool) -> None:
    """The pipeline stages of one trial in one figure (the paper's Fig. 2): a raw view at
    t = 0 (the one whose mask covers most of it), its mask, the prepared view, the
    Gaussians, their clusters with the locked graph and the stress map at the whole-vessel
    peak frame (primary variant); :func:`vessel4d.figures.plot_pipeline`."""
    from vessel4d import figures
    from vessel4d.io import open_artifact
    from vessel4d.stages.common import _primitives_at_t0

    # One frame of each artifact is drawn: read that frame, not the whole time series.
    with open_artifact(metrics_path, "metrics") as result:
        variant, peak = result.attrs["primary_variant"], int(result.attrs["peak_frame"])
        rest, edges = result["rest_positions"][:], result["edges"][:]
        stress = np.abs(result[f"{variant}/edge_stress_mpa"][peak])
    with open_artifact(tracks, "tracks") as tr:
        deformed = tr[f"{variant}/vertices"][peak]
    with open_artifact(clusters, "clusters") as cl:
        keep, labels = cl["keep"][:].astype(bool), cl["labels"][:]
    with open_artifact(masks_path, "masks") as m:
        view = int(np.argmax(m["coverage"][:, 0]))
        name = str(m["view_names"].asstr()[view])
        mask = m["masks"][view, 0]
    with open_artifact(frames_path, "frames") as f:
        names = list(f["view_names"].asstr()[()])
        raw = f["images"][names.index(name), 0]
    with open_artifact(views_path, "views") as v:
        names = list(v["view_names"].asstr()[()])
        if name not in names:
            raise InputError(f"{views_path}: no view {name!r} (views: {names})")
        crop = v["images"][names.index(name), 0]
        crop_mask = v["masks"][names.index(name), 0]
    t0 = _primitives_at_t0(trajectories)
    positions = t0["positions"]
    figures.plot_pipeline(
        {"raw": raw, "mask": mask, "crop": crop, "crop_mask": crop_mask, "view": name,
         "gaussians": positions, "gaussian_colors": t0["colors"],
         "clustered": positions[keep], "cluster_labels": labels[keep], "rest": rest,
         "edges": edges, "deformed": deformed, "edge_stress": stress, "frame": peak},
        out_png, synthetic=synthetic, title=f"{Path(metrics_path).parent.name}: pipeline")


def views_video(frames_path: PathLike, out_mp4: PathLike, *, synthetic: bool) -> None:
    """The trial's raw multi-view recording (``frames.h5``: every view synchronised,
    trimmed and downsampled as the reconstruction sees it) as one grid MP4 at the stored
    frame rate (the paper's Videos S1, S6, S9; :func:`vessel4d.videos.write_views_video`)."""
    from vessel4d.io import open_artifact
    from vessel4d.videos import write_views_video

    with open_artifact(frames_path, "frames") as frames:
        write_views_video(frames["images"], out_mp4,
                          view_names=list(frames["view_names"].asstr()[()]),
                          time_s=frames["time_s"][:], fps=float(frames.attrs["fps"]),
                          synthetic=synthetic,
                          title=f"{Path(frames_path).parent.name}: camera views")


def trial_videos(tracks: PathLike, metrics_path: PathLike, out_displacement: PathLike,
                 out_stress: PathLike, *, synthetic: bool, fps: float = 10.0) -> None:
    """The tracked graph coloured by displacement and by |sigma_e| over time (MP4).

    Colour scales are fixed over the sequence: [0, max |u|] and [0, 99th percentile
    of |sigma_e| over all frames] (a few outlier edges would otherwise wash out the
    map; edges above it show the top colour).
    """
    from vessel4d.videos import write_graph_video

    result = read_artifact(metrics_path, "metrics")
    tr = read_artifact(tracks, "tracks")
    variant = result.attrs["primary_variant"]
    points, edges, time_s = tr[f"{variant}/vertices"], result["edges"], result["time_s"]
    displacement = result[f"{variant}/vertex_displacement_mm"]
    stress = np.abs(result[f"{variant}/edge_stress_mpa"])
    write_graph_video(points, edges, displacement, out_displacement, quantity="displacement",
                      unit="mm", vmax=max(float(displacement.max()), 1e-6), fps=fps,
                      time_s=time_s, title=f"{Path(tracks).parent.name}: displacement ({variant})",
                      synthetic=synthetic, kind="vertex")
    write_graph_video(points, edges, stress, out_stress, quantity="stress proxy |σ|", unit="MPa",
                      vmax=max(float(np.percentile(stress, 99)), 1e-9), fps=fps, time_s=time_s,
                      title=f"{Path(tracks).parent.name}: stress proxy ({variant})",
                      synthetic=synthetic, kind="edge")


def condition_comparison(study_csv: PathLike, metrics_paths: Sequence[PathLike],
                         tracks_paths: Sequence[PathLike],
                         trials: Sequence[str], tables_dir: PathLike, figures_dir: PathLike,
                         *, conditions: Sequence[str], replicates: dict | None = None,
                         synthetic: Sequence[bool] | None = None,
                         confidence: float = 0.95) -> None:
    """Compare conditions (paper Figs. 10-11): ROI statistics, bars and peak maps.

    Parameters
    ----------
    study_csv : path-like
        ``study_summary.csv`` (max-median values per trial and ROI).
    metrics_paths : sequence of path-like
        ``metrics.h5`` of ``trials`` (same order).
    tracks_paths : sequence of path-like
        ``tracks.h5`` of ``trials`` (same order): the maps' deformed positions.
    trials : sequence of str
        The trials of the compared conditions.
    tables_dir, figures_dir : path-like
        Destinations of ``condition_summary.csv``/``.tex`` and ``condition_pairs.csv``,
        and of ``condition_bars_{displacement,stress}.png`` and
        ``condition_maps_{displacement,stress}.png``.
    conditions : sequence of str, keyword-only
        Conditions in display order; the first is the reference of the paired differences.
    replicates : dict, optional, keyword-only
        trial -> replicate label (the sheet's ``replicate`` column) for the paired
        comparison; without it ``condition_pairs.csv`` has no rows.
    synthetic : sequence of bool, optional, keyword-only
        Per trial: synthetic data (marked in the tables and every figure title).
    confidence : float, keyword-only
        Level of the confidence intervals.
    """
    from vessel4d import conditions as cmp
    from vessel4d import figures, tables

    trials = list(trials)
    replicates = dict(replicates or {})
    synthetic = [False] * len(trials) if synthetic is None else list(synthetic)
    study = pd.read_csv(study_csv)
    study = study[study["trial"].isin(trials) & (study["roi"] != WHOLE_VESSEL)]
    summary = cmp.condition_summary(study, conditions, confidence=confidence)
    synthetic_of = dict(zip(trials, synthetic, strict=True))
    condition_synthetic = {c: any(synthetic_of[t] for t in study.loc[study["condition"] == c,
                                                                       "trial"])
                           for c in conditions}
    summary.insert(1, "synthetic", summary["condition"].map(condition_synthetic))
    pairs = cmp.paired_comparison(study, conditions, replicates, confidence=confidence)
    any_synthetic = any(synthetic)
    tables_dir, figures_dir = Path(tables_dir), Path(figures_dir)
    write_csv(summary, tables_dir / "condition_summary.csv")
    write_csv(pairs, tables_dir / "condition_pairs.csv")
    caption = (f"Max-median ROI values per condition: mean over trials and "
               f"{confidence:.0%} Student-t interval (n = 1: none)"
               + ("; SYNTHETIC data" if any_synthetic else ""))
    with atomic_path(tables_dir / "condition_summary.tex") as tmp:
        Path(tmp).write_text(tables.to_booktabs(summary, caption=caption,
                                                label="tab:condition_summary"),
                             encoding="utf-8")

    rois = list(dict.fromkeys(study["roi"]))
    for column, (quantity, unit) in cmp.QUANTITIES.items():
        rows = summary[summary["quantity"] == quantity].set_index(["condition", "roi"])
        groups = {c: rows.loc[c].loc[rois, "mean"].to_numpy() for c in conditions}
        intervals = {c: rows.loc[c].loc[rois, ["ci_low", "ci_high"]].to_numpy()
                     for c in conditions}
        dots = {}
        for condition in conditions:
            group = study[study["condition"] == condition]
            dots[condition] = {
                str(replicates.get(trial, trial)):
                    group[group["trial"] == trial].set_index("roi").loc[rois, column].to_numpy()
                for trial in dict.fromkeys(group["trial"])}
        figures.plot_regional_bars(
            rois, groups, figures_dir / f"condition_bars_{quantity}.png",
            quantity=f"max-median {quantity}", unit=unit, intervals=intervals, trials=dots,
            synthetic=any_synthetic,
            title=f"{quantity}: mean, {confidence:.0%} CI, trials")

    panels = {"displacement": [], "stress": []}
    timeseries = {"displacement": [], "stress": [], "strain": []}
    for path, tracks_path, trial in zip(metrics_paths, tracks_paths, trials, strict=True):
        result = read_artifact(path, "metrics")
        variant = result.attrs["primary_variant"]
        order = [list(result["roi_names"]).index(r) for r in rois]
        for field, key in (("displacement", "displacement_median_mm"),
                           ("stress", "stress_median_mpa"), ("strain", "strain_median")):
            timeseries[field].append({
                "condition": study.loc[study["trial"] == trial, "condition"].iloc[0],
                "time_s": result["time_s"], "values": result[f"{variant}/{key}"][order]})
        peak = int(np.argmax(result[f"{variant}/whole_displacement_median_mm"]))
        condition = study.loc[study["trial"] == trial, "condition"].iloc[0]
        positions = read_artifact(tracks_path, "tracks")[f"{variant}/vertices"][peak]
        common = {"title": f"{trial}\n{condition}, frame {peak}", "points": positions,
                  "rest_points": result["rest_positions"], "edges": result["edges"]}
        panels["displacement"].append(
            {**common, "vertex_values": result[f"{variant}/vertex_displacement_mm"][peak]})
        panels["stress"].append(
            {**common, "edge_values": np.abs(result[f"{variant}/edge_stress_mpa"][peak])})
    for field, quantity, unit in (("displacement", "displacement", "mm"),
                                  ("stress", "stress proxy |σ|", "MPa"),
                                  ("strain", "strain E1", "-")):
        figures.plot_condition_timeseries(
            timeseries[field], figures_dir / f"condition_timeseries_{field}.png", rois=rois,
            quantity=f"ROI median {quantity}", unit=unit, synthetic=any_synthetic,
            title=f"ROI median {field} over time, by condition")
        if field not in panels:
            continue  # the strain is per triangle: no graph map
        figures.plot_graph_maps(panels[field], figures_dir / f"condition_maps_{field}.png",
                                quantity=quantity, unit=unit, vmax=_robust_vmax(panels[field]),
                                synthetic=any_synthetic,
                                title=f"{field} at peak deformation (grey: rest), "
                                      f"by condition")
