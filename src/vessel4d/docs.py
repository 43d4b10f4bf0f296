"""Documented results, generated from ``results/`` (``vessel4d docs``).

Every number in README.md and docs/ that describes a result of ours is written by this
module between markers in the Markdown::

    <!-- generated: NAME -->
    ... (a table or list, then a provenance line) ...
    <!-- /generated: NAME -->

and never by hand. Each block ends with the commit and machine its results were measured
on (``results/provenance.json``, :mod:`vessel4d.stages.provenance`) and, in an HTML
comment, the code digests of the workflow scripts that made them. :func:`stale_blocks`
compares those digests with today's code; ``tests/test_docs.py`` fails on a block older
than its code, so a documented number cannot silently go stale. Regenerate with::

    snakemake --cores 2                                   # the default study -> results/
    snakemake --cores 2 --configfile config/oracle.yaml   # the oracle sweep -> results/oracle/
    snakemake --cores 2 --configfile config/seeds.yaml    # the sweep with 3 seeds -> results/seeds/
    vessel4d docs                                         # rewrite the blocks

A block whose results folder is missing is left as it is (and said so).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vessel4d import tables
from vessel4d.errors import InputError
from vessel4d.validation import paper

_BEGIN = "<!-- generated: {name} -->"
_END = "<!-- /generated: {name} -->"
_BLOCK = re.compile(r"<!-- generated: (?P<name>[\w-]+) -->\n(?P<body>.*?)<!-- /generated: (?P=name) -->",
                    re.S)
_DIGESTS = re.compile(r"<!-- code digests: (?P<json>\{.*?\}) -->")
_FINISHED = re.compile(r"(\w+) finished in ([0-9.]+) s")
_PSNR = re.compile(r"PSNR \(masked\) median ([0-9.]+) dB")

# The workflow scripts whose code makes a reconstructed and validated synthetic trial.
PIPELINE_SCRIPTS = ("synthesize", "calibrate", "ingest", "segment", "prepare_views", "reconstruct",
                    "cluster", "build_graph", "curate", "track", "metrics", "validate_trial")
ORACLE_SCRIPTS = ("synthesize", "oracle_trajectories", "cluster", "build_graph", "curate", "track",
                  "metrics", "validate_trial")


@dataclass(frozen=True)
class Block:
    """One generated Markdown block.

    Attributes
    ----------
    name : str
        Marker name (``[\\w-]+``).
    results : str
        Results folder it is made from, relative to the repository root.
    scripts : tuple of str
        Workflow scripts whose code digests the block records.
    render : callable
        ``render(results_dir) -> markdown`` (without the provenance line).
    """

    name: str
    results: str
    scripts: tuple[str, ...]
    render: Callable[[Path], str]


# ----------------------------------------------------------------------------- reading


def read_provenance(results: Path) -> dict:
    """``results/provenance.json`` (written by the workflow's last job)."""
    path = results / "provenance.json"
    try:
        record = json.loads(path.read_text())
        record["code"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: no provenance record of a finished study ({exc}); run the "
                         f"study to the end first") from exc
    return record


def _validation_rows(results: Path, variant: str = "scf") -> pd.DataFrame:
    paths = sorted((results / "validation").glob("*.csv"))
    rows = [pd.read_csv(p) for p in paths
            if not p.stem.endswith(("_rois", "_front", "_curation"))]
    if not rows:
        raise InputError(f"{results / 'validation'}: no validation rows")
    table = pd.concat(rows, ignore_index=True)
    return table[table["variant"] == variant].set_index("trial")


def _roi_rows(results: Path) -> pd.DataFrame:
    paths = sorted((results / "validation").glob("*_rois.csv"))
    if not paths:
        raise InputError(f"{results / 'validation'}: no per-ROI validation tables")
    return pd.concat([pd.read_csv(p) for p in paths], ignore_index=True)


def stage_log(results: Path, trial: str, stage: str) -> dict:
    """Wall time (s) and masked PSNR (dB) a stage's log reports (NaN when absent)."""
    path = results / "logs" / trial / f"{stage}.log"
    text = path.read_text() if path.is_file() else ""
    finished = [float(m.group(2)) for m in _FINISHED.finditer(text)]
    psnr = _PSNR.findall(text)
    return {"seconds": finished[-1] if finished else np.nan,
            "psnr_db": float(psnr[-1]) if psnr else np.nan}


def _order(trials) -> list[str]:
    """Bulk first, then pulls by magnitude, then the rest in name order."""
    def key(t):
        m = re.fullmatch(r"synth_pull_(\d+(?:\.\d+)?)mm", t)
        return (0 if t == "synth_bulk" else 1 if m else 2, float(m.group(1)) if m else 0.0, t)
    return sorted(trials, key=key)


# ----------------------------------------------------------------------------- renderers


def _f(value, digits: int, *, sign: bool = False) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    return f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"


def trial_table(results: Path, trials: Sequence[str] | None = None) -> str:
    """Per-trial accuracy of a reconstructed (or oracle) validation sweep."""
    rows = _validation_rows(results)
    rois = _roi_rows(results)
    trials = _order(rows.index if trials is None else trials)
    lines = ["| trial | precision at 1 mm | CD (mm) | worst ROI displacement error (mm) | "
             "median \\|sigma_e\\| last frame (MPa) | masked PSNR (dB) | reconstruct (s) |",
             "|---|---|---|---|---|---|---|"]
    for trial in trials:
        row = rows.loc[trial]
        mine = rois[rois["trial"] == trial]
        error = mine["scf_displacement_mm"] - mine["gt_displacement_mm"]
        worst = int(np.argmax(np.abs(error.to_numpy())))
        log = stage_log(results, trial, "reconstruct")
        lines.append(
            f"| `{trial}` | {_f(row['precision_1mm'], 3)} | {_f(row['cd_mm'], 2)} | "
            f"{_f(error.iloc[worst], 2, sign=True)} ({mine['roi'].iloc[worst]}) | "
            f"{_f(row['edge_stress_median_mpa'], 4)} | {_f(log['psnr_db'], 1)} | "
            f"{_f(log['seconds'], 0)} |")
    return "\n".join(lines) + "\n"


def agreement_list(results: Path) -> str:
    """Table S3 (agreement over the pull ROI pairs) beside the paper's."""
    table = pd.read_csv(results / "tables" / "scf_ablation.csv")
    lines = []
    for _, row in table.iterrows():
        unit = "mm" if row["metric"].startswith("Displacement") else "MPa"
        ref = paper.TABLE_S3.get((row["metric"], row["condition"]))
        ours = (f"slope {row['slope']:.3f}, intercept {row['intercept']:+.3f} {unit}, "
                f"R^2 {row['r2']:.3f}, Bland-Altman bias {row['ba_bias']:+.3f} {unit}, limits "
                f"{row['lower_loa']:+.3f} to {row['upper_loa']:+.3f} {unit}")
        theirs = ("" if ref is None else
                  f" (paper: {ref[0]:.3f}, {ref[1]:+.3f}, {ref[2]:.3f}, {ref[3]:+.3f}, "
                  f"{ref[4]:+.3f} to {ref[5]:+.3f})")
        lines.append(f"- {row['metric']}, {row['condition']}, {int(row['n_pairs'])} pairs: "
                     f"{ours}{theirs}.")
    return "\n".join(lines) + "\n"


def bulk_line(results: Path) -> str:
    """The bulk control's edge stress at the last frame (the paper's Fig. 5 numbers)."""
    rows = _validation_rows(results)
    bulk = rows[rows["condition"] == "bulk"]
    if bulk.empty:
        return ""
    row = bulk.iloc[0]
    return (f"- Bulk control ({bulk.index[0]}): median edge \\|sigma_e\\| "
            f"{row['edge_stress_median_mpa']:.4f} MPa, 90th percentile "
            f"{row['edge_stress_p90_mpa']:.4f} MPa at the last frame (paper: median ~0, "
            f"90th percentile 0.028 MPa).\n")


def regional_response_table(results: Path) -> str:
    """Our phantom's GT regional response against Table S2's GT: displacement per mm and
    the stress proxy at the smallest and the largest pull of the sweep."""
    names = list(paper.ROI_NAMES)
    magnitudes, _, ours = paper.gt_pull_response(_roi_rows(results), names)
    if not magnitudes:
        raise InputError(f"{results}: no pull trials in the validation tables")
    ref = paper.table_s2_gt(names, magnitudes)
    per_mm = (ours["displacement"] / np.asarray(magnitudes)[None, :]).mean(axis=1)
    ref_per_mm = paper.gt_displacement_per_mm()
    shown = sorted({0, len(magnitudes) - 1})
    header = "| ROI | GT displacement per mm of pull (mm/mm) | paper | ratio |"
    for j in shown:
        header += f" GT stress at {magnitudes[j]:g} mm (MPa) | paper | ratio |"
    lines = [header, "|---" * (4 + 3 * len(shown)) + "|"]
    for i, name in enumerate(names):
        line = f"| {name} | {per_mm[i]:.3f} | {ref_per_mm[i]:.3f} | {per_mm[i] / ref_per_mm[i]:.2f} |"
        for j in shown:
            s, r = ours["stress"][i, j], ref["stress"][i, j]
            line += f" {s:.4f} | {_f(r, 3)} | {_f(s / r, 2)} |"
        lines.append(line)
    return "\n".join(lines) + "\n"


def _pair(ours, theirs, digits: int) -> str:
    return f"{_f(ours, digits)} ({_f(theirs, digits)})"


def table1_comparison(results: Path) -> str:
    """Table 1 of our reconstruction beside the paper's, column by column: ours (paper)."""
    table = pd.read_csv(results / "tables" / "synthetic_validation.csv")
    table = table[table["source"] == "4dgs"].set_index("condition")
    names = dict(zip(paper.TABLE_1_COLUMNS, range(len(paper.TABLE_1_COLUMNS))))
    lines = ["| condition | frames | CD (mm) | CD_norm (GT spacing) | CD_norm (recon spacing) | "
             "Delta CD_rel | precision at 1 mm | displacement error (mm) | displacement error (%) | "
             "stress bias (MPa) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for condition, ref in paper.TABLE_1.items():
        if condition not in table.index:
            continue
        row = table.loc[condition]
        cell = lambda col, digits: _pair(row[col], ref[names[col]], digits)  # noqa: E731
        lines.append(
            f"| {condition} | {int(row['n_frames'])} (~111) | {cell('cd_mm', 3)} | {cell('cd_norm', 2)} | "
            f"{_pair(row['cd_norm_recon'], ref[names['cd_norm']], 2)} | {cell('delta_cd_rel', 3)} | "
            f"{cell('precision', 3)} | {cell('displacement_error_mm_abs', 3)} | "
            f"{cell('displacement_error_pct_abs', 2)} | {cell('stress_bias_mpa_abs', 4)} |")
    return "\n".join(lines) + "\n"


def table_s2_comparison(results: Path, *, magnitude_mm: float = 5.0) -> str:
    """Table S2 at one pull: GT and reconstruction, ours (paper), per ROI."""
    table = pd.read_csv(results / "tables" / "regional_summary.csv")
    table = table[table["source"] == "4dgs"].set_index(["region", "method"])
    k = paper.PULL_MAGNITUDES_MM.index(float(magnitude_mm))
    d, s = f"displacement_mm_{magnitude_mm:g}mm", f"stress_mpa_{magnitude_mm:g}mm"
    lines = ["| ROI | GT displacement (mm) | reconstructed displacement (mm) | GT stress (MPa) | "
             "reconstructed stress (MPa) |", "|---|---|---|---|---|"]
    for r, name in enumerate(paper.ROI_NAMES):
        if (name, "GT") not in table.index:
            continue
        gt, ours = table.loc[(name, "GT")], table.loc[(name, "Ours")]
        lines.append(
            f"| {name} | {_pair(gt[d], paper.TABLE_S2_GT_DISPLACEMENT_MM[r, k], 3)} | "
            f"{_pair(ours[d], paper.TABLE_S2_OURS_DISPLACEMENT_MM[r, k], 3)} | "
            f"{_pair(gt[s], paper.TABLE_S2_GT_STRESS_MPA[r, k], 3)} | "
            f"{_pair(ours[s], paper.TABLE_S2_OURS_STRESS_MPA[r, k], 3)} |")
    return "\n".join(lines) + "\n"


def table_s3_comparison(results: Path) -> str:
    """Table S3 (agreement over the pull ROI pairs) beside the paper's: ours (paper)."""
    table = pd.read_csv(results / "tables" / "scf_ablation.csv")
    table = table[table["source"] == "4dgs"]
    lines = ["| metric | SCF | pairs | slope | intercept | R^2 | BA bias | lower LoA | upper LoA |",
             "|---|---|---|---|---|---|---|---|---|"]
    for _, row in table.iterrows():
        ref = paper.TABLE_S3.get((row["metric"], row["condition"]), (np.nan,) * 6)
        cells = " | ".join(_pair(row[c], ref[i], 3) for i, c in enumerate(paper.TABLE_S3_COLUMNS))
        lines.append(f"| {row['metric']} | {row['condition']} | {int(row['n_pairs'])} (25) | {cells} |")
    return "\n".join(lines) + "\n"


def strain_table(results: Path, *, magnitudes_mm=(1.0, 3.0, 5.0)) -> str:
    """Max-median ROI surface strain E1 per pull and ROI: the ground truth on the mesh's
    triangles, the ground truth carried by the graph's own triangles, and ours."""
    rois = _roi_rows(results)
    rois = rois[rois["condition"] == "pull"]
    lines = ["| pull | ROI | GT, mesh triangles | GT on the graph's triangles | ours (SCF) | "
             "ours (no SCF) |", "|---|---|---|---|---|---|"]
    for magnitude in magnitudes_mm:
        for _, row in rois[rois["magnitude_mm"] == magnitude].sort_values("roi").iterrows():
            lines.append(f"| {magnitude:g} mm | {row['roi']} | {_f(row['gt_strain'], 3)} | "
                         f"{_f(row['graph_gt_strain'], 3)} | {_f(row['scf_strain'], 3)} | "
                         f"{_f(row['raw_strain'], 3)} |")
    return "\n".join(lines) + "\n"


def front_line(results: Path, trial: str = "synth_pull_3mm") -> str:
    """Calibration and mask accuracy of one synthetic trial's front end (per-camera CSV)."""
    table = pd.read_csv(results / "validation" / f"{trial}_front.csv")
    focal = 100 * table[["fx_rel_error", "fy_rel_error"]].abs().to_numpy().max()
    return (f"For `{trial}` ({len(table)} cameras): RMS reprojection error "
            f"{table['rms_px'].min():.3f}-{table['rms_px'].max():.3f} px, focal length within "
            f"{focal:.3f} %, camera centres within {table['center_error_mm'].max():.3f} mm, "
            f"rotations within {table['rotation_error_deg'].max():.3f} degrees, mask IoU "
            f"{table['iou_min'].min():.3f} or more in every view and frame.\n")


def _busy_seconds(logs) -> float:
    """Wall time during which at least one job ran: the union of the intervals
    ``[end - duration, end]`` of the logs that report ``<stage> finished in X s``
    (``end`` the log's modification time), so that idle time between runs (a study
    resumed, or extended by one rule a day later) does not count."""
    intervals = []
    for path in logs:
        found = [float(m.group(2)) for m in _FINISHED.finditer(path.read_text())]
        if found:
            end = path.stat().st_mtime
            intervals.append((end - found[-1], end))
    busy, reach = 0.0, -np.inf
    for start, end in sorted(intervals):
        if end > reach:
            busy += end - max(start, reach)
            reach = end
    return busy


def run_time_line(results: Path) -> str:
    """Wall time the jobs that made ``results`` ran and their reconstruction times."""
    logs = [p for p in (results / "logs").rglob("*.log")]
    seconds = [stage_log(results, p.parent.name, "reconstruct")["seconds"]
               for p in logs if p.name == "reconstruct.log"]
    seconds = [s for s in seconds if np.isfinite(s)]
    text = ""
    if logs:
        minutes, secs = divmod(int(round(_busy_seconds(logs))), 60)
        text = (f"{minutes} min {secs} s of wall time with at least one job running (the "
                f"union of the jobs' logged run times; scheduling between jobs and other "
                f"work on the machine beside them are not recorded)")
    if seconds:
        text += (f"; {len(seconds)} reconstructions of {min(seconds) / 60:.1f}-"
                 f"{max(seconds) / 60:.1f} min")
    return text + "\n"


def _spread_cell(row, digits: int, reference=None) -> str:
    """``mean ± sd [min, max]``, or with ``reference`` ``mean ± sd (paper)``."""
    text = f"{_f(row['mean'], digits)} ± {_f(row['sd'], digits)}"
    if reference is None:
        return text + f" [{_f(row['min'], digits)}, {_f(row['max'], digits)}]"
    return text + f" ({_f(reference, digits)})"


#: Table 1 columns the seed-spread block shows: (statistic, heading, decimals).
_SPREAD_TABLE_1 = (("precision", "precision at 1 mm", 3), ("cd_mm", "CD (mm)", 3),
                   ("cd_norm_recon", "CD_norm (recon spacing)", 2),
                   ("displacement_error_mm_abs", "displacement error (mm)", 3),
                   ("displacement_error_pct_abs", "displacement error (%)", 2),
                   ("stress_bias_mpa_abs", "stress bias (MPa)", 4))
_SPREAD_TABLE_S3 = (("slope", 3), ("r2", 3), ("ba_bias", 3))


def seed_spread_table(results: Path, *, with_paper: bool = False) -> str:
    """Table 1 and Table S3 over the seeds of ``tables/seed_spread.csv``: mean ± sample
    SD and [min, max], or (``with_paper``) mean ± SD beside the paper's single run."""
    table = pd.read_csv(results / "tables" / "seed_spread.csv")
    table = table[table["source"] == "4dgs"]
    t1 = table[table["table"] == "Table 1"].set_index(["condition", "statistic"])
    columns = {c: i for i, c in enumerate(paper.TABLE_1_COLUMNS)}
    lines = ["| condition | seeds | " + " | ".join(h for _, h, _ in _SPREAD_TABLE_1) + " |",
             "|---|---|" + "---|" * len(_SPREAD_TABLE_1)]
    for condition in dict.fromkeys(t1.index.get_level_values("condition")):
        seeds = t1.loc[(condition, "precision"), "seeds"]
        cells = []
        for statistic, _, digits in _SPREAD_TABLE_1:
            ref = None
            if with_paper:
                key = "cd_norm" if statistic == "cd_norm_recon" else statistic
                ref = paper.TABLE_1.get(condition, (np.nan,) * 7)[columns[key]]
            cells.append(_spread_cell(t1.loc[(condition, statistic)], digits, ref))
        lines.append(f"| {condition} | {seeds} | " + " | ".join(cells) + " |")
    lines.append("")
    s3 = table[table["table"] == "Table S3"].set_index(["condition", "statistic"])
    for condition in dict.fromkeys(s3.index.get_level_values("condition")):
        metric, _, scf = condition.partition(", ")
        ref = paper.TABLE_S3.get((metric, scf), (np.nan,) * 6)
        parts = []
        for statistic, digits in _SPREAD_TABLE_S3:
            r = ref[paper.TABLE_S3_COLUMNS.index(statistic)] if with_paper else None
            name = {"r2": "R^2", "ba_bias": "Bland-Altman bias"}.get(statistic, statistic)
            parts.append(f"{name} {_spread_cell(s3.loc[(condition, statistic)], digits, r)}")
        lines.append(f"- Table S3, {condition}: " + ", ".join(parts) + ".")
    return "\n".join(lines) + "\n"


def stretch_noise_table(results: Path) -> str:
    """``tables/stretch_noise.csv`` per condition, mean over the seeds: the true strain,
    the stretch error of the raw tracks and after the SCF iterations, its signed mean, the
    SCF's median vertex shift and the |sigma| medians of ours (raw, paper SCF) and the truth."""
    table = pd.read_csv(results / "tables" / "stretch_noise.csv")
    mean = table.groupby(["condition", "scf_iterations"], sort=False).mean(numeric_only=True)
    counts = sorted(set(table["scf_iterations"]) - {0})
    n_seeds = table.groupby("condition", sort=False)["seed"].nunique()
    head = (["condition", "seeds", "true strain", "stretch error, raw"]
            + [f"SCF {k} it.{' (paper)' if k == 1 else ''}" for k in counts]
            + ["signed error, raw", "SCF shift (mm), 1 it.", "\\|sigma\\| raw (MPa)",
               "\\|sigma\\| 1 it.", "\\|sigma\\| true"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for condition in dict.fromkeys(table["condition"]):
        raw, one = mean.loc[(condition, 0)], mean.loc[(condition, 1)]
        cells = [condition, str(n_seeds[condition]), f"{raw['gt_strain_median']:.4f}",
                 f"{raw['stretch_error_median']:.4f}"]
        cells += [f"{mean.loc[(condition, k), 'stretch_error_median']:.4f}" for k in counts]
        cells += [f"{raw['stretch_error_mean']:+.4f}", f"{one['scf_shift_median_mm']:.4f}",
                  f"{raw['stress_median_mpa']:.4f}", f"{one['stress_median_mpa']:.4f}",
                  f"{raw['gt_stress_median_mpa']:.4f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _target_row(measure, paper_text, target_text, ours_text, met) -> str:
    return f"| {measure} | {paper_text} | {target_text} | {ours_text} | {'yes' if met else '**no**'} |"


def _worst(t1, conditions, statistic, *, largest: bool):
    """(condition, mean, sd) of the condition whose seed mean is worst."""
    means = {c: t1.loc[(c, statistic), "mean"] for c in conditions if (c, statistic) in t1.index}
    worst = (max if largest else min)(means, key=means.get)
    return worst, means[worst], t1.loc[(worst, statistic), "sd"]


def targets_table(results: Path) -> str:
    """Issue 18's reconstruction targets against the seed sweep: the paper, the target,
    ours (seed mean ± sample SD; for a range of conditions the worst one) and whether the
    mean meets it."""
    table = pd.read_csv(results / "tables" / "seed_spread.csv")
    table = table[table["source"] == "4dgs"].set_index(["condition", "statistic"])
    t1, s3 = table[table["table"] == "Table 1"], table[table["table"] == "Table S3"]
    # Bulk and pulls ("n mm"); the benchtop-like trials have their own target
    # (bench_precision_line).
    conditions = [c for c in dict.fromkeys(t1.index.get_level_values("condition"))
                  if c == "Bulk" or re.fullmatch(r"[0-9.]+ mm", c)]
    pulls = [c for c in conditions if c != "Bulk"]
    head = ["| measure | paper | target | ours: seed mean ± SD | met |", "|---|---|---|---|---|"]
    lines = []
    paper_pulls = [row for condition, row in paper.TABLE_1.items() if condition != "Bulk"]
    # (statistic, measure, conditions, larger is worse, bound)
    for statistic, measure, among, largest, bound in (
            ("precision", "precision at 1 mm, bulk and every pull (worst condition)",
             conditions, False, 0.98),
            ("cd_mm", "symmetric CD (mm), pulls (worst)", pulls, True, 1.5),
            ("displacement_error_mm_abs",
             "mean absolute ROI displacement error (mm), pulls (worst)", pulls, True, 0.05)):
        # The paper's range over its pulls (its bulk precision, 0.919, is not a target's).
        column = [row[paper.TABLE_1_COLUMNS.index(statistic)] for row in paper_pulls]
        name, mean, sd = _worst(t1, among, statistic, largest=largest)
        lines.append(_target_row(measure, f"{min(column):.3f}-{max(column):.3f}",
                                 f"{'<=' if largest else '>='} {bound}",
                                 f"{mean:.3f} ± {sd:.3f} ({name})",
                                 mean <= bound if largest else mean >= bound))
    for metric, slope_tol, r2_min, label in (("Displacement (mm)", 0.02, 0.995, "displacement"),
                                              ("Stress (MPa)", 0.05, 0.98, "stress")):
        key = f"{metric}, w/ SCF"
        ref = paper.TABLE_S3[(metric, "w/ SCF")]
        slope, r2 = s3.loc[(key, "slope")], s3.loc[(key, "r2")]
        lines.append(_target_row(
            f"{label} agreement slope / R^2 (w/ SCF)", f"{ref[0]:.3f} / {ref[2]:.3f}",
            f"1 ± {slope_tol} / >= {r2_min}",
            f"{slope['mean']:.3f} ± {slope['sd']:.3f} / {r2['mean']:.3f} ± {r2['sd']:.3f}",
            abs(slope["mean"] - 1) <= slope_tol and r2["mean"] >= r2_min))
    rows = _validation_rows(results)
    bulk = rows[(rows["condition"] == "bulk") & (rows["source"] == "4dgs")]
    if not bulk.empty:
        median, p90 = bulk["edge_stress_median_mpa"], bulk["edge_stress_p90_mpa"]
        lines.append(_target_row(
            "bulk control edge \\|sigma_e\\| median / p90 (MPa), last frame", "~0 / 0.028",
            "<= 0.002 / <= 0.01",
            f"{median.mean():.4f} ± {median.std(ddof=1):.4f} / {p90.mean():.4f} ± "
            f"{p90.std(ddof=1):.4f} ({len(bulk)} seeds)",
            median.mean() <= 0.002 and p90.mean() <= 0.01))
    seconds = [stage_log(results, trial, "reconstruct")["seconds"] for trial in rows.index]
    seconds = [x for x in seconds if np.isfinite(x)]
    if seconds:
        lines.append(_target_row("reconstruct time per trial (s, slowest of the run, one core "
                                 "each; parallel jobs share the machine)",
                                 "~1200 (RTX 4070 Ti, paper preset)", "<= 240",
                                 f"{max(seconds):.0f} (median {np.median(seconds):.0f}, "
                                 f"{len(seconds)} trials)", max(seconds) <= 240))
    text = "\n".join(head + lines) + "\n"
    diagnostic = []
    for metric in ("Displacement (mm)", "Stress (MPa)"):
        key = f"{metric}, w/ SCF{tables.AGREEMENT_REFERENCES['graph_gt']}"
        if (key, "slope") in s3.index:
            slope, r2 = s3.loc[(key, "slope")], s3.loc[(key, "r2")]
            diagnostic.append(f"{metric.split(' ')[0].lower()} slope {slope['mean']:.3f} ± "
                              f"{slope['sd']:.3f}, R^2 {r2['mean']:.3f} ± {r2['sd']:.3f}")
    if diagnostic:
        text += ("\nAgainst the ground truth on the reconstruction's own graph (its vertices "
                 "moved by the phantom's known deformation, the proxy on its own edges; not "
                 "the paper's definition, a diagnostic of the reconstruction alone), w/ SCF: "
                 + "; ".join(diagnostic) + ".\n")
    return text


#: A ground-truth point this far (mm) from every tracked vertex marks a lost vessel
#: segment: about the diameter of the phantom's vessels, so a patch without vertices
#: across the whole cross-section (Table S1's ``gap_max_mm``).
LOST_SEGMENT_MM = 3.0


def bench_precision_line(results: Path) -> str:
    """Precision at 1 mm of the benchtop-like trials of a study, their seed mean (issue 18:
    >= 0.95) and their largest gap over the seeds (no lost segment in any seed).

    A trial and its seed runs (``<trial>_seed<s>``, config ``validation.seeds``) are one
    trial with several seeds; the values are listed in trial-name order.
    """
    rows = _validation_rows(results)
    bench = rows[rows["condition"].astype(str).str.startswith("bench")
                 & (rows["source"] == "4dgs")].sort_index()
    if bench.empty:
        return ""
    base = bench.index.str.replace(r"_seed\d+$", "", regex=True)
    groups = {name: bench[base == name] for name in dict.fromkeys(base)}
    n_seeds = sorted({len(g) for g in groups.values()})
    seeds = (f"{n_seeds[0]} seed{'s' if n_seeds[0] > 1 else ''}" if len(n_seeds) == 1
             else f"{n_seeds[0]}-{n_seeds[-1]} seeds")

    def listed(values, fmt):
        return "" if len(values) == 1 else " (" + ", ".join(fmt.format(v) for v in values) + ")"

    parts = [f"`{name}` {g['precision_1mm'].mean():.3f}"
             + listed(g["precision_1mm"], "{:.3f}") for name, g in groups.items()]
    met = ("met" if all(g["precision_1mm"].mean() >= 0.95 for g in groups.values())
           else "**not met**")
    gaps = [f"`{name}` {g['gap_max_mm'].max():.2f} mm" + listed(g["gap_max_mm"], "{:.2f}")
            for name, g in groups.items()]
    whole = "met" if (bench["gap_max_mm"] < LOST_SEGMENT_MM).all() else "**not met**"
    mean = "mean of " if n_seeds[-1] > 1 else ""
    return (f"- Precision at 1 mm of the benchtop-like trials ({mean}{seeds}; target >= 0.95, "
            f"{met}): " + ", ".join(parts) + ".\n"
            f"- No lost segment in any seed (the largest distance from the ground-truth surface "
            f"to a tracked vertex at the last frame, below {LOST_SEGMENT_MM:g} mm, the paper's "
            f"largest tolerance: {whole}): " + ", ".join(gaps) + ".\n")


# ----------------------------------------------------------------------------- blocks

BLOCKS: tuple[Block, ...] = (
    Block("default-study-trials", "results", PIPELINE_SCRIPTS, trial_table),
    Block("default-study-agreement", "results", PIPELINE_SCRIPTS + ("validation_tables",),
          lambda r: agreement_list(r) + bulk_line(r)),
    Block("default-study-time", "results", PIPELINE_SCRIPTS, run_time_line),
    Block("default-study-front", "results",
          ("synthesize", "calibrate", "ingest", "segment", "prepare_views", "validate_front"),
          front_line),
    Block("oracle-time", "results/oracle", ORACLE_SCRIPTS, run_time_line),
    Block("reconstruction-accuracy", "results", PIPELINE_SCRIPTS,
          lambda r: trial_table(r, ["synth_pull_3mm", "synth_pull_5mm", "synth_bulk"])),
    Block("oracle-trials", "results/oracle", ORACLE_SCRIPTS, trial_table),
    Block("oracle-agreement", "results/oracle", ORACLE_SCRIPTS + ("validation_tables",),
          lambda r: agreement_list(r) + bulk_line(r)),
    Block("gt-regional-response", "results", ("synthesize", "validate_trial"),
          regional_response_table),
    Block("benchmark-table-1", "results", PIPELINE_SCRIPTS + ("validation_tables",),
          table1_comparison),
    Block("benchmark-table-s2", "results", PIPELINE_SCRIPTS + ("validation_tables",),
          table_s2_comparison),
    Block("benchmark-table-s3", "results", PIPELINE_SCRIPTS + ("validation_tables",),
          table_s3_comparison),
    Block("seed-spread", "results/seeds", PIPELINE_SCRIPTS + ("seed_spread",),
          seed_spread_table),
    Block("seed-time", "results/seeds", PIPELINE_SCRIPTS + ("seed_spread",), run_time_line),
    Block("benchmark-seed-spread", "results/seeds", PIPELINE_SCRIPTS + ("seed_spread",),
          lambda r: seed_spread_table(r, with_paper=True)),
    Block("stretch-noise", "results/seeds", PIPELINE_SCRIPTS + ("stretch_noise",),
          stretch_noise_table),
    Block("reconstruction-targets", "results/seeds", PIPELINE_SCRIPTS + ("seed_spread",),
          targets_table),
    Block("bench-precision", "results/seeds", PIPELINE_SCRIPTS, bench_precision_line),
    Block("surface-strain", "results", PIPELINE_SCRIPTS, strain_table),
    Block("oracle-surface-strain", "results/oracle", ORACLE_SCRIPTS, strain_table),
)
BLOCKS_BY_NAME = {block.name: block for block in BLOCKS}
# Generated figures copied into docs/images (results-relative source, docs target).
FIGURES = (("results", "figures/gt_regional_response.png", "gt_regional_response.png"),)


def provenance_lines(block: Block, record: Mapping) -> str:
    """The visible provenance line and the hidden digests of one block."""
    m = record.get("machine", {})
    commit = (record.get("commit") or "unknown")[:10]
    if record.get("modified_files"):
        commit += " with uncommitted changes"
    machine = ", ".join(str(x) for x in (m.get("cpu"), f"{m.get('cpus')} CPUs",
                                         f"{m.get('memory_gib')} GiB", m.get("system")) if x)
    code = record["code"]
    missing = [s for s in block.scripts if s not in code]
    if missing:
        raise InputError(f"provenance.json of {block.results} has no digest for {missing}")
    digests = json.dumps({s: code[s] for s in block.scripts}, sort_keys=True,
                         separators=(",", ":"))
    return (f"\n_Generated by `vessel4d docs` from `{block.results}/`: commit {commit}, "
            f"{machine}, finished {record['finished_utc']}._\n"
            f"<!-- code digests: {digests} -->\n")


def blocks_in(text: str) -> dict[str, str]:
    """Name -> body of every generated block in a Markdown text."""
    return {m.group("name"): m.group("body") for m in _BLOCK.finditer(text)}


def replace_blocks(text: str, bodies: Mapping[str, str], *, where: str = "text") -> str:
    """``text`` with the bodies of the named blocks replaced (each must exist once)."""
    for name, body in bodies.items():
        begin, end = _BEGIN.format(name=name), _END.format(name=name)
        if text.count(begin) != 1 or text.count(end) != 1:
            raise InputError(f"{where}: expected one '{begin}' ... '{end}' pair")
        text = _BLOCK.sub(lambda m: (f"{begin}\n{body}{end}" if m.group("name") == name
                                     else m.group(0)), text)
    return text


def markdown_files(root: Path) -> list[Path]:
    """README.md and docs/*.md of the repository at ``root``."""
    return [p for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))] if p.is_file()]


def generate(root: str | os.PathLike = ".", *, log: Callable[[str], None] = print) -> list[Path]:
    """Rewrite every generated block of README.md and docs/*.md from the results.

    Returns the Markdown files that changed. Blocks whose results folder has no
    provenance record are left untouched (``log`` says which).
    """
    root = Path(root)
    texts = {path: path.read_text() for path in markdown_files(root)}
    wanted = {name for text in texts.values() for name in blocks_in(text)}
    records, bodies = {}, {}
    for block in BLOCKS:
        if block.name not in wanted:
            continue
        results = root / block.results
        if block.results not in records:
            try:
                records[block.results] = read_provenance(results)
            except InputError as exc:
                records[block.results] = None
                log(f"skipped the blocks from {block.results}/: {exc}")
        if records[block.results] is not None:
            bodies[block.name] = block.render(results) + provenance_lines(block, records[block.results])
    for results, source, target in FIGURES:
        if records.get(results) is not None and (root / results / source).is_file():
            shutil.copyfile(root / results / source, root / "docs" / "images" / target)
    changed = []
    for path, text in texts.items():
        present = {n: b for n, b in bodies.items() if n in blocks_in(text)}
        if present:
            new = replace_blocks(text, present, where=str(path))
            if new != text:
                path.write_text(new)
                changed.append(path)
    return changed


def stale_blocks(root: str | os.PathLike = ".") -> list[str]:
    """Every generated block whose recorded code digests differ from today's code.

    Returns ``"<file>: <block>: <script>"`` per stale script (empty when all are
    current); a block without recorded digests (never generated) is stale too.
    """
    from vessel4d.provenance import code_digest

    root = Path(root)
    scripts = root / "workflow" / "scripts"
    today: dict[str, str] = {}
    stale = []
    for path in markdown_files(root):
        for name, body in blocks_in(path.read_text()).items():
            block = BLOCKS_BY_NAME.get(name)
            found = _DIGESTS.search(body)
            if block is None or found is None:
                stale.append(f"{path.relative_to(root)}: {name}: never generated")
                continue
            recorded = json.loads(found.group("json"))
            for script in block.scripts:
                if script not in today:
                    today[script] = code_digest(scripts / f"{script}.py")
                if recorded.get(script) != today[script]:
                    stale.append(f"{path.relative_to(root)}: {name}: {script}")
    return stale
