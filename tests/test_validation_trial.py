"""Trial-level validation: hand cases, and the oracle through the whole analysis."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vessel4d import stages
from vessel4d.cli import analyze
from vessel4d.io import read_artifact
from vessel4d.io.regions import Roi
from vessel4d.synthetic.generate import SynthesisConfig, synthesize
from vessel4d.validation import trial as vt


def test_roi_errors_signed_and_absolute():
    out = vt.roi_errors([1.0, 2.0, 0.0], [1.1, 1.8, 0.05], [0.01, 0.02, 0.0], [0.012, 0.017, 0.001])
    assert out["displacement_error_mm_signed"] == pytest.approx((0.1 - 0.2 + 0.05) / 3)
    assert out["displacement_error_mm_abs"] == pytest.approx((0.1 + 0.2 + 0.05) / 3)
    # the ROI that does not move has no percentage
    assert out["displacement_error_pct_signed"] == pytest.approx((10.0 - 10.0) / 2)
    assert out["displacement_error_pct_abs"] == pytest.approx(10.0)
    assert out["stress_bias_mpa_signed"] == pytest.approx((0.002 - 0.003 + 0.001) / 3)
    assert out["stress_bias_mpa_abs"] == pytest.approx((0.002 + 0.003 + 0.001) / 3)


def test_roi_errors_of_the_papers_table_s2_1mm_column():
    """The paper's Table S2 at 1 mm: the signed mean of Ours - GT is -0.028 mm, the mean
    absolute 0.045 mm, and Table 1 reports 0.047 mm: Table 1's column is the absolute one."""
    gt = [1.023, 0.956, 0.302, 0.596, 0.821]
    ours = [0.999, 0.922, 0.275, 0.639, 0.724]
    out = vt.roi_errors(gt, ours, [0.005, 0.007, 0.010, 0.010, 0.008],
                        [0.006, 0.009, 0.015, 0.016, 0.012])
    assert out["displacement_error_mm_signed"] == pytest.approx(-0.0278)
    assert out["displacement_error_mm_abs"] == pytest.approx(0.045)
    assert out["stress_bias_mpa_abs"] == pytest.approx(0.0036)


def test_geometric_metrics_of_a_known_offset():
    grid = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0), [0.0]), -1).reshape(-1, 3)
    gt = np.stack([grid, grid + [0, 0, 0.5], grid + [0, 0, 1.0]])
    pred = gt + [0, 0, 0.25]                   # same motion, offset 0.25 mm
    out = vt.geometric_metrics(pred, gt)
    assert out["cd_mm"] == pytest.approx(0.5) and out["cd_norm"] == pytest.approx(0.5)
    assert out["delta_cd_mm"] == pytest.approx(0.0, abs=1e-12)
    assert out["precision_1mm"] == out["recall_1mm"] == 1.0
    # A reconstruction at half the ground truth's density (a checkerboard of the grid):
    # its own spacing is sqrt(2) mm, the ground truth's 1 mm.
    sparse = pred[:, (np.arange(100) // 10 + np.arange(100)) % 2 == 0]
    out = vt.geometric_metrics(sparse, gt)
    assert out["gt_spacing_mm"] == pytest.approx(1.0)
    assert out["recon_spacing_mm"] == pytest.approx(np.sqrt(2.0))
    assert out["cd_norm_recon"] == pytest.approx(out["cd_mm"] / np.sqrt(2.0))
    assert out["cd_norm"] == pytest.approx(out["cd_mm"])


def test_gt_roi_max_medians_rigid_motion_has_zero_stress():
    rng = np.random.default_rng(0)
    rest = rng.uniform(-3, 3, (200, 3))
    edges = np.array([(i, j) for i in range(200) for j in range(i + 1, 200)
                      if np.linalg.norm(rest[i] - rest[j]) < 1.5])
    frames = np.stack([rest + [0.0, 0.0, 2.0 * f] for f in np.linspace(0, 1, 4)])
    disp, stress = vt.gt_roi_max_medians(frames, edges, [Roi("A", "a", (0, 0, 0), 2.0)])
    assert disp[0] == pytest.approx(2.0) and abs(stress[0]) < 1e-12


def test_gt_on_graph_takes_the_metrics_on_the_graphs_own_edges_and_members():
    """A uniform stretch of 10 % along x of five graph vertices: every edge's stretch is
    |A e| / |e| by hand, and the ROI values are medians over the graph's own members."""
    from vessel4d import metrics

    rest = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 0.3]])
    frames = np.stack([rest * [s, 1.0, 1.0] for s in np.linspace(1.0, 1.1, 5)])
    edges = np.array([[0, 1], [0, 2], [1, 3], [2, 3], [0, 3], [3, 4]])
    membership = np.array([[True, True, True, True, False], [True, True, True, True, True]])
    disp, stress = vt.gt_on_graph_roi_max_medians(frames, edges, membership)
    e = rest[edges[:, 1]] - rest[edges[:, 0]]
    stretch = np.linalg.norm(e * [1.1, 1.0, 1.0], axis=1) / np.linalg.norm(e, axis=1)
    sigma = np.abs(metrics.neo_hookean_stress(stretch))
    assert stress[0] == pytest.approx(np.median(sigma[:5]))
    assert stress[1] == pytest.approx(np.median(sigma))
    assert disp[0] == pytest.approx(np.median(0.1 * rest[:4, 0]))
    assert disp[1] == pytest.approx(np.median(0.1 * rest[:, 0]))
    # A rigid translation leaves every edge of the graph unloaded.
    shifted = np.stack([rest + [0.0, 0.5 * f, 0.0] for f in range(4)])
    disp, stress = vt.gt_on_graph_roi_max_medians(shifted, edges, membership)
    assert disp == pytest.approx([1.5, 1.5]) and np.abs(stress).max() < 1e-12


def test_geometric_metrics_largest_gap_is_the_brute_force_directed_hausdorff():
    rng = np.random.default_rng(3)
    gt = rng.uniform(0, 10, (2, 400, 3))
    pred = gt[:, :100] + rng.normal(0, 0.1, (2, 100, 3))
    out = vt.geometric_metrics(pred, gt)
    brute = np.linalg.norm(gt[-1][:, None] - pred[-1][None], axis=2).min(axis=1).max()
    assert out["gap_max_mm"] == pytest.approx(brute, rel=1e-12)


@pytest.fixture(scope="module")
def oracle_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("oracle")
    synthesize(root / "synth", SynthesisConfig(condition="pull", magnitude_mm=3.0, n_frames=5,
                                               scale=0.1, n_surface_samples=8000,
                                               calibration_scale=None),
               progress=False)
    trial = root / "trial"
    stages.oracle_source(root / "synth" / "gt.h5", trial / "trajectories.h5",
                         n_primitives=40_000, noise_mm=0.02)
    analyze(trial / "trajectories.h5", root / "synth" / "rois.yaml", trial)
    stages.validate_trial(trial / "tracks.h5", trial / "metrics.h5", root / "synth" / "gt.h5",
                          root / "synth" / "rois.yaml", root / "v.csv", root / "v_rois.csv",
                          trial="t", source="oracle")
    return root


def test_true_trajectories_are_the_conditions_field_where_it_reproduces_the_gt(oracle_run):
    from vessel4d.synthetic.deform import deform_points, make_deformation

    gt = read_artifact(oracle_run / "synth" / "gt.h5", "synthetic-gt")
    surface = gt["surface/points"]
    inside = surface[0, :50] + [0.0, 0.0, -0.5]          # points off the surface
    moved = vt.true_trajectories(inside, gt.attrs["condition"], gt.attrs["magnitude_mm"],
                                 surface)
    expected = deform_points(make_deformation("pull", 3.0), inside, len(surface))
    np.testing.assert_array_equal(moved, expected)
    assert moved.shape == (len(surface), 50, 3) and np.abs(moved[-1] - moved[0]).max() > 1
    # Another magnitude, or a condition the synthesiser does not know, reproduces nothing.
    assert vt.true_trajectories(inside, "pull", 2.0, surface) is None
    assert vt.true_trajectories(inside, "clinical", 3.0, surface) is None


def test_oracle_source_follows_the_ground_truth(oracle_run):
    traj = read_artifact(oracle_run / "trial" / "trajectories.h5", "trajectories")
    gt = read_artifact(oracle_run / "synth" / "gt.h5", "synthetic-gt")
    assert traj.attrs["source_format"] == "oracle"
    moved = traj["positions"][-1] - traj["positions"][0]
    # The 3 mm pull's largest displacement on the surface, plus the oracle's 0.01 mm noise.
    from vessel4d.synthetic.deform import regional_pull
    from vessel4d.synthetic.phantom import build_phantom

    peak = 3.0 * np.linalg.norm(regional_pull().field(build_phantom().vertices), axis=1).max()
    assert 0.9 * peak < np.linalg.norm(moved, axis=1).max() < peak + 0.1
    assert np.allclose(traj["time_s"], gt["time_s"])


def test_oracle_validation_shows_the_analysis_adds_little_error(oracle_run):
    row = pd.read_csv(oracle_run / "v.csv").iloc[0]
    rois = pd.read_csv(oracle_run / "v_rois.csv")
    assert row["source"] == "oracle" and row["condition"] == "pull"
    assert row["precision_1mm"] >= 0.99
    assert row["displacement_error_mm_abs"] < 0.05
    np.testing.assert_allclose(rois["scf_displacement_mm"], rois["gt_displacement_mm"], atol=0.1)
    assert list(rois["roi"]) == ["R1", "R2", "R3", "R4", "R5"]
    # Against the true motion of its own graph the oracle's tracks are the truth up to the
    # noise (0.02 mm per primitive, ~0.005 mm per cluster of ~17).
    np.testing.assert_allclose(rois["raw_displacement_mm"], rois["graph_gt_displacement_mm"],
                               atol=0.02)
    np.testing.assert_allclose(rois["raw_stress_mpa"], rois["graph_gt_stress_mpa"], atol=0.005)


def test_validation_row_reports_the_last_frame_edge_stress(oracle_run):
    row = pd.read_csv(oracle_run / "v.csv").iloc[0]
    result = read_artifact(oracle_run / "trial" / "metrics.h5", "metrics")
    stress = np.abs(result["scf/edge_stress_mpa"][-1])
    assert row["edge_stress_median_mpa"] == pytest.approx(np.median(stress), rel=1e-7)
    assert row["edge_stress_p90_mpa"] == pytest.approx(np.quantile(stress, 0.9), rel=1e-7)
    # (The CSV keeps 9 significant digits.) A 3 mm pull loads some edges above the median.
    assert row["edge_stress_p90_mpa"] > row["edge_stress_median_mpa"] > 0


def test_stretch_noise_stage_on_the_oracle_compares_every_edge_with_its_true_stretch(
        oracle_run, tmp_path):
    import shutil

    import h5py

    from vessel4d.errors import InputError
    from vessel4d.stages.noise import stretch_noise_table

    tracks, gt = oracle_run / "trial" / "tracks.h5", oracle_run / "synth" / "gt.h5"
    out = tmp_path / "noise.csv"
    stretch_noise_table([tracks], [gt], ["t"], {"t": 0}, out, iterations=(0, 1))
    table = pd.read_csv(out)
    edges = read_artifact(tracks, "tracks")["edges"]
    assert table["scf_iterations"].tolist() == [0, 1] and (table["n_edges"] == len(edges)).all()
    assert table["condition"].tolist() == ["3 mm"] * 2 and table["seed"].tolist() == [0, 0]
    # The oracle follows the true motion up to its noise: the stretch error is a fraction
    # of the true strain, and zero-mean.
    raw = table.iloc[0]
    assert raw["stretch_error_median"] < 0.3 * raw["gt_strain_median"]
    assert abs(raw["stretch_error_mean"]) < 0.2 * raw["stretch_error_median"] + 1e-4
    # A ground truth whose recorded magnitude its samples do not follow is refused.
    wrong = tmp_path / "gt.h5"
    shutil.copy(gt, wrong)
    with h5py.File(wrong, "r+") as f:
        f.attrs["magnitude_mm"] = 2.0
    with pytest.raises(InputError, match="does not reproduce its surface samples"):
        stretch_noise_table([tracks], [wrong], ["t"], {"t": 0}, tmp_path / "n2.csv")
    assert not (tmp_path / "n2.csv").exists()
