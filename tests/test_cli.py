"""The command-line interface drives the same stages."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd

from vessel4d.io import read_artifact


def _cli(*args, check=True):
    return subprocess.run([sys.executable, "-m", "vessel4d.cli", *args], capture_output=True,
                          text=True, check=check)


def test_example_import_analyze_inspect(tmp_path):
    npy = tmp_path / "tube.npy"
    _cli("example-tube", "--condition", "bulk", "--magnitude-mm", "5", "--frames", "4",
         "--out", str(npy))
    assert np.load(npy).shape[:1] == (4,)
    traj = tmp_path / "trial" / "trajectories.h5"
    _cli("import", str(npy), "--format", "npy-xyzrgb", "--fps", "10", "--mm-per-unit", "2",
         "--out", str(traj))
    np.testing.assert_allclose(read_artifact(traj, "trajectories")["time_s"], [0, 0.1, 0.2, 0.3])
    rois = tmp_path / "rois.yaml"
    rois.write_text("rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: 6}\n")
    _cli("analyze", str(traj), "--rois", str(rois), "--out", str(tmp_path / "trial"))
    summary = pd.read_csv(tmp_path / "trial" / "summary.csv").set_index("roi")
    # 5 mm of translation in source units, 2 mm per unit
    assert abs(summary.loc["A", "max_median_displacement_mm"] - 10.0) < 0.05
    shown = _cli("inspect", str(tmp_path / "trial" / "metrics.h5")).stdout
    assert "metrics 1.0.0" in shown and "scf/edge_stress_mpa" in shown and "[MPa]" in shown


def test_bad_input_is_one_message_and_exit_1(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((1, 10, 6)))
    result = _cli("import", str(bad), "--format", "npy-xyzrgb", "--fps", "10",
                  "--out", str(tmp_path / "t.h5"), check=False)
    assert result.returncode == 1
    assert "bad.npy" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "t.h5").exists()


def test_synthesize_writes_a_trial(tmp_path):
    out = tmp_path / "synth"
    _cli("synthesize", "--condition", "bench-cervical", "--frames", "2", "--scale", "0.1",
         "--layout", "composite", "--calibration-scale", "0.1", "--out", str(out))
    gt = read_artifact(out / "gt.h5", "synthetic-gt")
    assert gt.attrs["condition"] == "bench-cervical" and gt.attrs["magnitude_mm"] == 4.0
    assert gt.attrs["variant"] == "benchtop"
    assert (out / "recording" / "composite.mkv").is_file()
