"""Condition-level comparison of trials (paper Figs. 10-11, with several trials per condition).

The paper compares two aspiration-catheter placements with one trial each, so its bars are
single values. Users will have several trials per condition: per condition and ROI we
report the mean of the trials' max-median values with a two-sided Student-t confidence
interval (undefined for a single trial), and where trials are paired across conditions
(the sheet's ``replicate`` column: the same phantom and clot setup run under each
condition) the paired differences with their interval and a paired t-test.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from vessel4d.errors import InputError

#: study_summary.csv column -> quantity name and unit of the comparison.
QUANTITIES = {"max_median_displacement_mm": ("displacement", "mm"),
              "max_median_stress_mpa": ("stress", "MPa"),
              "max_median_max_principal_strain": ("strain", "-")}


def mean_interval(values, *, confidence: float = 0.95) -> tuple[float, float, float, float]:
    """Mean, sample SD and the Student-t interval of the mean of ``values``.

    Returns
    -------
    mean, sd, low, high : float
        ``sd`` (ddof 1) and the interval are NaN for fewer than two values.
    """
    values = np.asarray(values, dtype=float)
    mean = float(values.mean()) if len(values) else float("nan")
    if len(values) < 2:
        return mean, float("nan"), float("nan"), float("nan")
    sd = float(values.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, len(values) - 1)) * sd / np.sqrt(len(values))
    return mean, sd, mean - half, mean + half


def _check_study(study: pd.DataFrame, conditions: Sequence[str]) -> pd.DataFrame:
    missing = [c for c in ("trial", "condition", "roi", *QUANTITIES) if c not in study.columns]
    if missing:
        raise InputError(f"condition comparison: the study summary lacks column(s) {missing}")
    absent = [c for c in conditions if c not in set(study["condition"])]
    if absent:
        raise InputError(f"condition comparison: no analysed trial has condition(s) {absent}; "
                         f"conditions present: {sorted(set(study['condition']))}")
    rows = study[study["condition"].isin(conditions)]
    rois = {c: tuple(sorted(set(g["roi"]))) for c, g in rows.groupby("condition")}
    if len(set(rois.values())) > 1:
        raise InputError(f"condition comparison: the conditions have different ROIs {rois}; "
                         f"compare trials with the same ROI definition")
    return rows


def condition_summary(study: pd.DataFrame, conditions: Sequence[str], *,
                      confidence: float = 0.95) -> pd.DataFrame:
    """Per condition, ROI and quantity: n, mean, SD and confidence interval of the trials.

    Parameters
    ----------
    study : DataFrame
        ``study_summary.csv`` rows (trial, condition, roi, max-median displacement mm and
        stress MPa, ...), one row per trial and ROI.
    conditions : sequence of str
        The conditions to compare, in display order.
    confidence : float, keyword-only
        Level of the two-sided interval.

    Returns
    -------
    DataFrame
        Columns condition, roi, quantity, unit, n, mean, sd, ci_low, ci_high (long form).
    """
    rows = _check_study(study, conditions)
    out = []
    for condition in conditions:
        group = rows[rows["condition"] == condition]
        for roi in dict.fromkeys(group["roi"]):
            values = group[group["roi"] == roi]
            for column, (quantity, unit) in QUANTITIES.items():
                mean, sd, low, high = mean_interval(values[column], confidence=confidence)
                out.append({"condition": condition, "roi": roi, "quantity": quantity,
                            "unit": unit, "n": len(values), "mean": mean, "sd": sd,
                            "ci_low": low, "ci_high": high})
    return pd.DataFrame(out)


def paired_comparison(study: pd.DataFrame, conditions: Sequence[str], replicates: dict,
                      *, confidence: float = 0.95) -> pd.DataFrame:
    """Paired differences of every later condition against the first, per ROI and quantity.

    Parameters
    ----------
    study : DataFrame
        ``study_summary.csv`` rows.
    conditions : sequence of str
        Reference condition first.
    replicates : dict
        trial -> replicate label; trials with the same label under two conditions are a
        pair. Trials without one are left out.
    confidence : float, keyword-only

    Returns
    -------
    DataFrame
        Columns condition, reference, roi, quantity, unit, n_pairs, mean_difference
        (condition - reference), ci_low, ci_high, t, p_value (paired t-test; NaN below two
        pairs). Empty when no replicate occurs under two conditions.
    """
    rows = _check_study(study, conditions)
    rows = rows.assign(replicate=rows["trial"].map(replicates)).dropna(subset=["replicate"])
    reference, out = conditions[0], []
    for condition in conditions[1:]:
        for roi in dict.fromkeys(rows["roi"]):
            for column, (quantity, unit) in QUANTITIES.items():
                table = rows[rows["roi"] == roi].pivot_table(
                    index="replicate", columns="condition", values=column, aggfunc="first")
                if reference not in table or condition not in table:
                    continue
                pairs = table[[reference, condition]].dropna()
                if len(pairs) == 0:
                    continue
                diff = (pairs[condition] - pairs[reference]).to_numpy()
                mean, _, low, high = mean_interval(diff, confidence=confidence)
                if len(diff) >= 2 and np.ptp(diff) > 0:
                    test = stats.ttest_rel(pairs[condition], pairs[reference])
                    t_value, p_value = float(test.statistic), float(test.pvalue)
                else:
                    t_value = p_value = float("nan")
                out.append({"condition": condition, "reference": reference, "roi": roi,
                            "quantity": quantity, "unit": unit, "n_pairs": len(diff),
                            "mean_difference": mean, "ci_low": low, "ci_high": high,
                            "t": t_value, "p_value": p_value})
    columns = ["condition", "reference", "roi", "quantity", "unit", "n_pairs",
               "mean_difference", "ci_low", "ci_high", "t", "p_value"]
    return pd.DataFrame(out, columns=columns)


__all__ = ["QUANTITIES", "condition_summary", "mean_interval", "paired_comparison"]
