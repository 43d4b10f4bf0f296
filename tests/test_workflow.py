"""The Snakemake workflow end to end: default run, determinism, no-op rerun, bad inputs."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pytest

from conftest import copy_workflow, run_snakemake

pytestmark = pytest.mark.workflow

HEADER = "trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration\n"


def _digests(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((root / "results").rglob("*"))
            if p.is_file() and p.suffix in (".h5", ".csv", ".npy")}


def test_default_study_runs_deterministically_and_reruns_nothing(tmp_path):
    first = copy_workflow(tmp_path / "a")
    second = copy_workflow(tmp_path / "b")
    for wd in (first, second):
        result = run_snakemake(wd)
        assert result.returncode == 0, result.stderr[-3000:]
    digests = _digests(first)
    assert "results/trials/tube_pull/metrics.h5" in digests
    assert "results/study_summary.csv" in digests
    assert digests == _digests(second)
    summary = pd.read_csv(first / "results" / "study_summary.csv")
    assert set(summary["trial"]) == {"tube_pull", "tube_bulk"}
    bulk = summary[(summary.trial == "tube_bulk") & (summary.roi != "whole_vessel")]
    np.testing.assert_allclose(bulk["max_median_displacement_mm"], 14.0, atol=0.02)
    for log in ("import", "cluster", "graph", "curate", "track", "metrics"):
        assert (first / "results" / "logs" / "tube_pull" / f"{log}.log").is_file()
    dry = run_snakemake(first, "-n")
    assert dry.returncode == 0
    assert "Nothing to be done" in dry.stdout + dry.stderr


def _sheet(wd, rows, header=HEADER):
    path = wd / "config" / "test_trials.tsv"
    path.write_text(header + "".join("\t".join(map(str, r)) + "\n" for r in rows))
    return "trials=config/test_trials.tsv"


def _fails(wd, sheet, *expected):
    result = run_snakemake(wd, "--config", sheet)
    output = result.stdout + result.stderr
    assert result.returncode != 0, output[-2000:]
    for text in expected:
        assert text in output, f"{text!r} not in output:\n{output[-3000:]}"
    return output


def _row(source, fmt="npy-xyzrgb", rois="resources/rois/tube.yaml"):
    return ["t1", "pull", source, fmt, 1.0, 20, rois, ""]


def test_missing_sheet_column(workflow_dir, tube_npy):
    header = HEADER.replace("\tfps", "")
    row = _row(tube_npy)
    del row[5]
    _fails(workflow_dir, _sheet(workflow_dir, [row], header), "test_trials.tsv",
           "missing column(s) fps")
    assert not (workflow_dir / "results").exists()


def test_unknown_source_format(workflow_dir, tube_npy):
    _fails(workflow_dir, _sheet(workflow_dir, [_row(tube_npy, fmt="npz")]),
           "test_trials.tsv: invalid trial sheet", "'npz' is not one of", "source_format")
    assert not (workflow_dir / "results").exists()


def test_missing_source_file(workflow_dir):
    _fails(workflow_dir, _sheet(workflow_dir, [_row("data/absent.npy")]),
           "Missing input files", "data/absent.npy")
    assert not (workflow_dir / "results").exists()


def test_nan_in_input_leaves_no_artifact(workflow_dir, tube_npy):
    bad = workflow_dir / "bad.npy"
    array = np.load(tube_npy)
    array[3, 17, 1] = np.nan
    np.save(bad, array)
    _fails(workflow_dir, _sheet(workflow_dir, [_row(bad)]), "bad.npy", "frame 3")
    assert not (workflow_dir / "results" / "trials" / "t1" / "trajectories.h5").exists()
    assert not list((workflow_dir / "results" / "trials").rglob("*.h5"))


def test_roi_outside_vessel_leaves_no_metrics(workflow_dir, tube_npy):
    rois = workflow_dir / "resources" / "rois" / "far.yaml"
    rois.write_text("rois:\n  - {name: R9, center_mm: [0, 40, 0], radius_mm: 2}\n")
    _fails(workflow_dir, _sheet(workflow_dir, [_row(tube_npy, rois="resources/rois/far.yaml")]),
           "ROI 'R9'", "contains no graph vertex")
    trial = workflow_dir / "results" / "trials" / "t1"
    assert (trial / "tracks.h5").is_file()
    assert not any((trial / n).exists() for n in ("metrics.h5", "metrics.csv", "summary.csv"))


def test_lint_is_clean(workflow_dir):
    result = run_snakemake(workflow_dir, "--lint")
    assert result.returncode == 0, result.stdout[-3000:]
    assert "Congratulations" in result.stdout + result.stderr
