"""Run-to-run spread of the synthetic validation over reconstruction seeds.

A 4DGS fit is a chaotic optimisation: the same commit gives other numbers with another
seed (or on another machine), so one run is one sample. :func:`seed_spread` summarises
the validation rows of several seed runs of the same sweep (config ``validation.seeds``,
:mod:`vessel4d.study`): every Table 1 column per condition and every Table S3 agreement
statistic, each as mean, sample SD, min and max over the seeds. Tables in, a table out;
nothing here reads or writes files.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

#: Table 1 columns whose spread is reported (see :data:`vessel4d.tables.COLUMN_DEFINITIONS`).
TABLE_1_STATISTICS = ("cd_mm", "cd_norm", "cd_norm_recon", "delta_cd_rel", "precision",
                      "displacement_error_mm_abs", "displacement_error_pct_abs",
                      "stress_bias_mpa_abs", "displacement_error_mm_signed",
                      "displacement_error_pct_signed", "stress_bias_mpa_signed")
#: Table S3 columns whose spread is reported.
TABLE_S3_STATISTICS = ("slope", "intercept", "r2", "ba_bias", "lower_loa", "upper_loa")

#: What every column of ``tables/seed_spread.csv`` means.
SPREAD_COLUMNS: dict[str, str] = {
    "source": "what was analysed (4dgs: our reconstruction)",
    "table": "the paper table the statistic belongs to (Table 1 or Table S3)",
    "condition": "Table 1: the deformation condition; Table S3: the agreed metric and "
                 "whether the tracks were coherence-filtered",
    "statistic": "the column of that table (tables/columns.csv defines it)",
    "n_seeds": "reconstruction seeds the statistic was measured with",
    "seeds": "those seeds",
    "mean": "mean of the statistic over the seeds",
    "sd": "sample standard deviation over the seeds (ddof = 1; empty for one seed)",
    "min": "smallest value over the seeds",
    "max": "largest value over the seeds",
}


def _summary(values: pd.Series) -> dict:
    x = values.to_numpy(dtype=float)
    return {"mean": float(np.mean(x)),
            "sd": float(np.std(x, ddof=1)) if len(x) > 1 else np.nan,
            "min": float(np.min(x)), "max": float(np.max(x))}


def seed_spread(rows: pd.DataFrame, roi_rows: pd.DataFrame, seeds: Mapping[str, int], *,
                ddof: int = 0) -> pd.DataFrame:
    """Mean and spread over the seeds of Table 1 and Table S3.

    Parameters
    ----------
    rows : DataFrame
        Validation rows (``validation/<trial>.csv``), one per trial and seed.
    roi_rows : DataFrame
        Their per-ROI tables (``validation/<trial>_rois.csv``).
    seeds : mapping
        ``{trial: reconstruction seed}`` for every trial of ``rows``.
    ddof : int, keyword-only
        Delta degrees of freedom of the Bland-Altman SD inside each seed's Table S3
        (paper: 0). The spread over seeds is always the sample SD.

    Returns
    -------
    DataFrame
        One row per (table, condition, statistic): columns of :data:`SPREAD_COLUMNS`.

    Raises
    ------
    ValueError
        A trial without a seed, two trials of one condition with one seed, or seeds
        whose runs cover different conditions (every seed must run the whole sweep, else
        the spread mixes conditions).
    """
    from vessel4d import tables

    missing = sorted(set(rows["trial"]) - set(seeds))
    if missing:
        raise ValueError(f"no seed given for trial(s) {missing}")
    rows = rows.assign(seed=rows["trial"].map(seeds))
    roi_rows = roi_rows.assign(seed=roi_rows["trial"].map(seeds))
    repeated = rows[rows.duplicated(["seed", "source", "condition", "magnitude_mm"], keep=False)]
    if not repeated.empty:
        raise ValueError(f"trials {sorted(repeated['trial'])} repeat a condition with one "
                         "seed: a seed spread needs one trial per condition and seed")
    covered = {seed: frozenset(zip(group["condition"], group["magnitude_mm"]))
               for seed, group in rows.groupby("seed")}
    if len(set(covered.values())) > 1:
        raise ValueError("the seeds ran different conditions: "
                         + "; ".join(f"seed {s}: {sorted(c)}" for s, c in covered.items()))
    table1 = tables.synthetic_validation(rows).assign(seed=lambda t: t["trial"].map(seeds))
    per_seed_s3 = []
    if (roi_rows["condition"] == "pull").any():
        for seed, group in roi_rows.groupby("seed", sort=True):
            per_seed_s3.append(tables.scf_ablation(group, ddof=ddof).assign(seed=seed))
    out = []
    for (source, condition), group in table1.groupby(["source", "condition"], sort=False):
        for statistic in TABLE_1_STATISTICS:
            out.append({"source": source, "table": "Table 1", "condition": condition,
                        "statistic": statistic, **_counted(group), **_summary(group[statistic])})
    if per_seed_s3:
        s3 = pd.concat(per_seed_s3, ignore_index=True)
        s3["condition"] = s3["metric"] + ", " + s3["condition"]
        for (source, condition), group in s3.groupby(["source", "condition"], sort=False):
            for statistic in TABLE_S3_STATISTICS:
                out.append({"source": source, "table": "Table S3", "condition": condition,
                            "statistic": statistic, **_counted(group),
                            **_summary(group[statistic])})
    return pd.DataFrame(out, columns=list(SPREAD_COLUMNS))


def _counted(group: pd.DataFrame) -> dict:
    seeds = sorted(int(s) for s in group["seed"])
    return {"n_seeds": len(seeds), "seeds": " ".join(str(s) for s in seeds)}
