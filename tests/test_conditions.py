"""Condition-level comparison (vessel4d.conditions and stages.condition_comparison)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from vessel4d import conditions, stages
from vessel4d.errors import InputError

REPO_ROIS = Path(__file__).resolve().parents[1] / "resources" / "rois" / "tube.yaml"


def test_mean_interval_matches_scipy_and_hand_values():
    mean, sd, low, high = conditions.mean_interval([1.0, 2.0, 3.0])
    # Hand: mean 2, sd 1, t_{0.975, 2} = 4.302653 -> half width 4.302653 / sqrt(3).
    assert (mean, sd) == (2.0, 1.0)
    assert high - mean == pytest.approx(4.302653 / np.sqrt(3), rel=1e-6)
    values = np.array([0.3, 1.7, 0.9, 1.2, 2.4])
    ref = sps.t.interval(0.9, len(values) - 1, loc=values.mean(), scale=sps.sem(values))
    np.testing.assert_allclose(conditions.mean_interval(values, confidence=0.9)[2:], ref)
    single = conditions.mean_interval([4.0])
    assert single[0] == 4.0 and all(np.isnan(single[1:]))


def _study():
    rows = []
    values = {"A": {"r1": (1.0, 0.10), "r2": (2.0, 0.20)},
              "B": {"r1": (1.5, 0.12), "r2": (2.9, 0.21)}}
    for condition, reps in values.items():
        for rep, (d, s) in reps.items():
            for roi, scale in (("R1", 1.0), ("R2", 2.0)):
                rows.append({"trial": f"{condition}_{rep}", "condition": condition, "roi": roi,
                             "max_median_displacement_mm": d * scale,
                             "max_median_stress_mpa": s * scale,
                             "max_median_max_principal_strain": s * scale / 10})
    return pd.DataFrame(rows)


def test_condition_summary_and_paired_comparison_against_scipy():
    study = _study()
    summary = conditions.condition_summary(study, ["A", "B"])
    row = summary[(summary.condition == "B") & (summary.roi == "R2")
                  & (summary.quantity == "displacement")].iloc[0]
    assert row["n"] == 2 and row["mean"] == pytest.approx((1.5 + 2.9) * 2.0 / 2)
    ref = sps.t.interval(0.95, 1, loc=row["mean"], scale=sps.sem([3.0, 5.8]))
    np.testing.assert_allclose([row["ci_low"], row["ci_high"]], ref)
    replicates = {t: t.split("_")[1] for t in study["trial"]}
    pairs = conditions.paired_comparison(study, ["A", "B"], replicates)
    assert len(pairs) == 6                      # 2 ROIs x 3 quantities, B against A
    e = pairs[(pairs.roi == "R2") & (pairs.quantity == "strain")].iloc[0]
    assert e["mean_difference"] == pytest.approx(((0.024 - 0.020) + (0.042 - 0.040)) / 2)
    p = pairs[(pairs.roi == "R1") & (pairs.quantity == "stress")].iloc[0]
    test = sps.ttest_rel([0.12, 0.21], [0.10, 0.20])
    assert p["n_pairs"] == 2 and p["reference"] == "A"
    assert p["mean_difference"] == pytest.approx(0.015)
    assert p["p_value"] == pytest.approx(test.pvalue) and p["t"] == pytest.approx(test.statistic)
    # Unpaired trials give no rows; a condition nobody has or different ROIs are errors.
    assert conditions.paired_comparison(study, ["A", "B"], {}).empty
    with pytest.raises(InputError, match=r"condition\(s\) \['C'\]"):
        conditions.condition_summary(study, ["A", "C"])
    other = study.copy()
    other.loc[other.condition == "B", "roi"] = "X"
    with pytest.raises(InputError, match="different ROIs"):
        conditions.condition_summary(other, ["A", "B"])


def test_condition_comparison_stage_writes_tables_and_figures(tmp_path, monkeypatch):
    from vessel4d import figures
    from vessel4d.io.artifact import read_artifact
    from vessel4d.cli import analyze

    trials, conds, metrics_paths = [], [], []
    for condition, magnitudes in (("small", (1.0, 1.5)), ("large", (2.5, 3.0))):
        for k, magnitude in enumerate(magnitudes):
            trial = f"{condition}_{k}"
            out = tmp_path / trial
            stages.make_example(out / "tube.npy", condition="pull", magnitude_mm=magnitude,
                                n_frames=6, seed=k)
            stages.import_trajectories(out / "tube.npy", out / "trajectories.h5",
                                       source_format="npy-xyzrgb", mm_per_unit=1.0, fps=20.0)
            analyze(out / "trajectories.h5", REPO_ROIS, out)
            trials.append(trial)
            conds.append(condition)
            metrics_paths.append(out / "metrics.h5")
    stages.study_summary([tmp_path / t / "summary.csv" for t in trials], trials, conds,
                         tmp_path / "study.csv")
    replicates = {t: t.split("_")[1] for t in trials}
    drawn = {}
    original = figures.plot_graph_maps

    def spy(panels, path, **kwargs):
        drawn[Path(path).name] = panels
        return original(panels, path, **kwargs)

    monkeypatch.setattr(figures, "plot_graph_maps", spy)
    stages.condition_comparison(tmp_path / "study.csv", metrics_paths,
                                [tmp_path / t / "tracks.h5" for t in trials], trials,
                                tmp_path / "tables", tmp_path / "figures",
                                conditions=["small", "large"], replicates=replicates,
                                synthetic=[True] * 4)
    # Issue 19: each map at its peak frame's tracked positions, over the rest shape.
    for panel, trial in zip(drawn["condition_maps_displacement.png"], trials, strict=True):
        metrics = read_artifact(tmp_path / trial / "metrics.h5", "metrics")
        tracks = read_artifact(tmp_path / trial / "tracks.h5", "tracks")
        variant = metrics.attrs["primary_variant"]
        peak = int(np.argmax(metrics[f"{variant}/whole_displacement_median_mm"]))
        assert peak > 0 and f"frame {peak}" in panel["title"]
        np.testing.assert_array_equal(panel["points"], tracks[f"{variant}/vertices"][peak])
        np.testing.assert_array_equal(panel["rest_points"], metrics["rest_positions"])
        moved = np.linalg.norm(panel["points"] - panel["rest_points"], axis=1)
        np.testing.assert_allclose(moved, panel["vertex_values"], atol=1e-9)
    for name in ("condition_summary.csv", "condition_summary.tex", "condition_pairs.csv"):
        assert (tmp_path / "tables" / name).is_file(), name
    for name in ("condition_bars_displacement.png", "condition_bars_stress.png",
                 "condition_bars_strain.png", "condition_maps_displacement.png",
                 "condition_maps_stress.png", "condition_timeseries_displacement.png",
                 "condition_timeseries_stress.png", "condition_timeseries_strain.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 5000, name
    study = pd.read_csv(tmp_path / "study.csv")
    summary = pd.read_csv(tmp_path / "tables" / "condition_summary.csv")
    row = summary[(summary.condition == "large") & (summary.quantity == "displacement")].iloc[0]
    expected = study[(study.condition == "large") & (study.roi == row["roi"])]
    assert row["mean"] == pytest.approx(expected["max_median_displacement_mm"].mean(), rel=1e-7)
    assert bool(row["synthetic"]) and "whole_vessel" not in set(summary["roi"])
    pairs = pd.read_csv(tmp_path / "tables" / "condition_pairs.csv")
    displacement = pairs[pairs.quantity == "displacement"]
    # The larger pulls move the pulled ROI further in both replicates.
    assert (displacement["mean_difference"].max() > 0.5) and (displacement["n_pairs"] == 2).all()
