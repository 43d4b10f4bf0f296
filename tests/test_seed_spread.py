"""The seed spread (vessel4d.validation.spread, stages.spread) against numpy and scipy
on hand-made validation rows, and the study's seed runs (config validation.seeds)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from vessel4d.errors import InputError
from vessel4d.tables import ROI_ERROR_COLUMNS
from vessel4d.validation.spread import TABLE_1_STATISTICS, TABLE_S3_STATISTICS, seed_spread

ROIS = ("R1", "R2", "R3")
PULLS = (1.0, 2.0, 3.0)


def _rows(seeds=(0, 1, 2), *, rng=None):
    """Validation rows and per-ROI rows of a bulk trial and three pulls per seed."""
    rng = rng or np.random.default_rng(7)
    rows, rois, mapping = [], [], {}
    for seed in seeds:
        for condition, magnitude in (("bulk", 14.0), *(("pull", m) for m in PULLS)):
            base = "synth_bulk" if condition == "bulk" else f"synth_pull_{magnitude:g}mm"
            trial = base if seed == seeds[0] else f"{base}_seed{seed}"
            mapping[trial] = seed
            row = {"trial": trial, "condition": condition, "magnitude_mm": magnitude,
                   "source": "4dgs", "variant": "scf", "n_frames": 12,
                   "cd_mm": 1.5 + rng.normal(0, 0.05), "cd_norm": 15 + rng.normal(),
                   "cd_norm_recon": 3 + rng.normal(0, 0.1), "delta_cd_rel": rng.uniform(),
                   "precision_1mm": 0.95 + rng.normal(0, 0.01)}
            row.update({c: rng.normal() for c in ROI_ERROR_COLUMNS})
            rows.append(row)
            for r, roi in enumerate(ROIS):
                gt_d, gt_s = magnitude * (0.3 + 0.3 * r), 0.01 * magnitude * (1 + r)
                rois.append({"trial": trial, "condition": condition,
                             "magnitude_mm": magnitude, "source": "4dgs", "roi": roi,
                             "gt_displacement_mm": gt_d,
                             "scf_displacement_mm": gt_d + rng.normal(0, 0.1),
                             "raw_displacement_mm": gt_d + rng.normal(0, 0.1),
                             "gt_stress_mpa": gt_s,
                             "scf_stress_mpa": gt_s * (1 + rng.normal(0, 0.2)),
                             "raw_stress_mpa": gt_s * (1 + rng.normal(0, 0.2))})
    return pd.DataFrame(rows), pd.DataFrame(rois), mapping


def test_table_1_spread_is_mean_and_sample_sd_over_the_seeds():
    rows, rois, seeds = _rows()
    table = seed_spread(rows, rois, seeds)
    t1 = table[table["table"] == "Table 1"].set_index(["condition", "statistic"])
    assert set(t1.index.get_level_values("condition")) == {"Bulk", "1 mm", "2 mm", "3 mm"}
    assert set(t1.index.get_level_values("statistic")) == set(TABLE_1_STATISTICS)
    pull2 = rows[rows["magnitude_mm"] == 2.0]
    for statistic, column in (("cd_mm", "cd_mm"), ("precision", "precision_1mm"),
                              ("displacement_error_mm_abs", "displacement_error_mm_abs")):
        got = t1.loc[("2 mm", statistic)]
        values = pull2[column].to_numpy()
        assert got["mean"] == pytest.approx(values.mean(), rel=1e-12)
        assert got["sd"] == pytest.approx(values.std(ddof=1), rel=1e-12)
        assert (got["min"], got["max"]) == (values.min(), values.max())
        assert got["n_seeds"] == 3 and got["seeds"] == "0 1 2"


def test_table_s3_spread_is_over_each_seeds_own_agreement():
    rows, rois, seeds = _rows()
    table = seed_spread(rows, rois, seeds)
    s3 = table[table["table"] == "Table S3"].set_index(["condition", "statistic"])
    assert len(s3) == 4 * len(TABLE_S3_STATISTICS)
    pulls = rois[rois["condition"] == "pull"].assign(seed=rois["trial"].map(seeds))
    slopes, r2s = [], []
    for _, group in pulls.groupby("seed"):
        fit = stats.linregress(group["gt_stress_mpa"], group["scf_stress_mpa"])
        slopes.append(fit.slope)
        r2s.append(fit.rvalue ** 2)
        assert len(group) == len(ROIS) * len(PULLS)  # one seed's pairs, never pooled
    got = s3.loc[("Stress (MPa), w/ SCF", "slope")]
    assert got["mean"] == pytest.approx(np.mean(slopes), rel=1e-9)
    assert got["sd"] == pytest.approx(np.std(slopes, ddof=1), rel=1e-9)
    assert s3.loc[("Stress (MPa), w/ SCF", "r2"), "mean"] == pytest.approx(np.mean(r2s), rel=1e-9)


def test_one_seed_has_no_sd():
    rows, rois, seeds = _rows(seeds=(4,))
    table = seed_spread(rows, rois, seeds)
    assert (table["n_seeds"] == 1).all() and table["sd"].isna().all()
    assert (table["mean"] == table["min"]).all()


def test_incomplete_or_ambiguous_seeds_are_refused():
    rows, rois, seeds = _rows()
    with pytest.raises(ValueError, match="different conditions"):
        seed_spread(rows[rows["trial"] != "synth_pull_3mm_seed2"], rois, seeds)
    with pytest.raises(ValueError, match="no seed given"):
        seed_spread(rows, rois, {k: v for k, v in seeds.items() if k != "synth_bulk"})
    twice = dict(seeds, synth_bulk_seed1=0)
    with pytest.raises(ValueError, match="repeat a condition"):
        seed_spread(rows, rois, twice)


def test_stage_writes_csv_and_latex(tmp_path):
    from vessel4d.stages.spread import seed_spread_table

    rows, rois, seeds = _rows()
    paths, roi_paths = [], []
    for trial in seeds:
        paths.append(tmp_path / f"{trial}.csv")
        roi_paths.append(tmp_path / f"{trial}_rois.csv")
        rows[rows["trial"] == trial].to_csv(paths[-1], index=False)
        rois[rois["trial"] == trial].to_csv(roi_paths[-1], index=False)
    seed_spread_table(paths, roi_paths, seeds, tmp_path / "s.csv", tmp_path / "s.tex")
    written = pd.read_csv(tmp_path / "s.csv")
    expected = seed_spread(rows, rois, seeds)
    pd.testing.assert_frame_equal(written, expected, check_dtype=False)
    tex = (tmp_path / "s.tex").read_text()
    assert r"\toprule" in tex and "sample standard deviation" in tex
    with pytest.raises(InputError, match="different conditions"):
        seed_spread_table(paths[:-1], roi_paths, seeds, tmp_path / "t.csv", tmp_path / "t.tex")
    assert not (tmp_path / "t.csv").exists()


# ------------------------------------------------------------- edge-stretch noise


def _grid_case():
    """A 6 x 6 grid of vertices 1.2 mm apart whose true motion stretches it 2 % along x
    over three frames; the tracks follow it with 0.01 mm noise at the last frame."""
    rng = np.random.default_rng(4)
    xy = np.stack(np.meshgrid(np.arange(6), np.arange(6), indexing="ij"), -1).reshape(-1, 2)
    rest = np.column_stack([xy * 1.2, np.zeros(36)])
    truth = np.stack([rest, rest * [1.01, 1, 1], rest * [1.02, 1, 1]])
    edges = [(i * 6 + j, i * 6 + j + 1) for i in range(6) for j in range(5)]
    edges += [(i * 6 + j, (i + 1) * 6 + j) for i in range(5) for j in range(6)]
    vertices = truth.copy()
    vertices[-1] += rng.normal(scale=0.01, size=(36, 3))
    return vertices, np.array(edges), truth


def test_stretch_noise_matches_a_direct_computation():
    from vessel4d.graph.coherence import spatial_coherence_filter
    from vessel4d.validation.stretch_noise import STRETCH_NOISE_COLUMNS, stretch_noise

    vertices, edges, truth = _grid_case()
    table = stretch_noise(vertices, edges, truth, iterations=(0, 1, 5))
    assert list(table.columns) == list(STRETCH_NOISE_COLUMNS)
    assert table["scf_iterations"].tolist() == [0, 1, 5]
    assert (table["n_edges"] == 60).all()

    def lengths(x):
        return np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)

    true = lengths(truth[-1]) / lengths(truth[0])
    # 30 edges along x stretched by 2 %, 30 across unchanged: median |lambda - 1| = 0.01.
    np.testing.assert_allclose(table["gt_strain_median"], 0.01, rtol=1e-9)
    mu = 1.15 / 3
    np.testing.assert_allclose(table["gt_stress_median_mpa"],
                               np.median(np.abs(mu * (true**2 - 1 / true))), rtol=1e-12)
    for row in table.itertuples():
        x = vertices if row.scf_iterations == 0 else spatial_coherence_filter(
            vertices, edges, iterations=row.scf_iterations)
        ours = lengths(x[-1]) / lengths(x[0])
        assert row.stretch_error_median == pytest.approx(np.median(np.abs(ours - true)),
                                                         rel=1e-12)
        assert row.stretch_error_mean == pytest.approx(np.mean(ours - true), rel=1e-9,
                                                       abs=1e-15)
        assert row.stress_median_mpa == pytest.approx(
            np.median(np.abs(mu * (ours**2 - 1 / ours))), rel=1e-12)
        assert row.scf_shift_median_mm == pytest.approx(
            np.median(np.linalg.norm(x[-1] - vertices[-1], axis=1)), abs=1e-15)
    # 0.01 mm of noise on 1.2 mm edges: a stretch error of the order 0.01 / 1.2 * sqrt(2).
    assert 0.002 < table["stretch_error_median"][0] < 0.02
    assert table["scf_shift_median_mm"][0] == 0.0
    # Smoothing removes part of the neighbour-to-neighbour noise.
    assert table["stretch_error_median"][2] < table["stretch_error_median"][0]


def test_stretch_noise_refuses_what_it_cannot_compare():
    from vessel4d.validation.stretch_noise import stretch_noise

    vertices, edges, truth = _grid_case()
    with pytest.raises(ValueError, match="same frames and vertices"):
        stretch_noise(vertices[:2], edges, truth)
    with pytest.raises(ValueError, match="start at the tracks' rest positions"):
        stretch_noise(vertices, edges, truth + [0, 0, 1.0])
    with pytest.raises(ValueError, match="no edge"):
        stretch_noise(vertices, edges[:0], truth)
