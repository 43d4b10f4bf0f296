"""Where a trial's files live (vessel4d.study) and the workflow's curation-file convention."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from conftest import copy_workflow, run_snakemake
from vessel4d.errors import InputError
from vessel4d.graph import Curation
from vessel4d.io import read_artifact
from vessel4d.io.regions import write_curation
from vessel4d.study import trial_files

SHEET = ("trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration\tsession\n"
         "tube_pull\tpull\tresults/examples/tube_pull_2mm.npy\tnpy-xyzrgb\t1.0\t20\t"
         "resources/rois/tube.yaml\t\t\n"
         "own\tpull\tresults/examples/tube_pull_2mm.npy\tnpy-xyzrgb\t1.0\t20\t\t"
         "my/curation.yaml\t\n"
         "synth\tpull\t\tsynthetic\t1.0\t20\t\t\tsynth_rig\n"
         "synth_oracle\tpull\tsynth\toracle\t1.0\t20\t\t\t\n")


def _checkout(tmp_path):
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "config.yaml").write_text("trials: config/t.tsv\n")
    (tmp_path / "config" / "t.tsv").write_text(SHEET)
    return tmp_path


def test_trial_files_follow_the_sheet_then_the_conventions(tmp_path):
    root = _checkout(tmp_path)
    files = trial_files("tube_pull", workdir=root)
    assert files.curation == root / "resources/curation/tube_pull.yaml"
    assert files.rois == files.rois_target == root / "resources/rois/tube.yaml"
    assert files.artifact("graph.h5") == root / "results/trials/tube_pull/graph.h5"
    own = trial_files("own", workdir=root)
    assert own.curation == root / "my/curation.yaml"
    # An imported trial without a ROI cell reads (and the editor writes) its own file.
    assert own.rois == own.rois_target == root / "resources/rois/own.yaml"
    synth = trial_files("synth", workdir=root)
    assert synth.rois == root / "results/synthetic/synth/rois.yaml"
    assert synth.rois_target == root / "resources/rois/synth.yaml"
    assert trial_files("synth_oracle", workdir=root).rois == root / "results/synthetic/synth/rois.yaml"
    # Once the ROI editor has written the trial's own file, that is what is read.
    (root / "resources/rois").mkdir(parents=True)
    (root / "resources/rois/synth.yaml").write_text("rois: []\n")
    assert trial_files("synth", workdir=root).rois == root / "resources/rois/synth.yaml"


def test_trial_files_read_the_sheet_through_the_config_overlay(tmp_path):
    root = _checkout(tmp_path)
    (root / "config" / "study.yaml").write_text("coherence: {alpha: 0.2}\n")
    assert trial_files("own", workdir=root, configfile="config/study.yaml").curation == \
        root / "my/curation.yaml"
    (root / "config" / "other.tsv").write_text(SHEET.replace("own\t", "mine\t"))
    (root / "config" / "other.yaml").write_text("trials: config/other.tsv\n")
    assert trial_files("mine", workdir=root, configfile="config/other.yaml").trial == "mine"


def test_trial_files_errors_name_the_file(tmp_path):
    root = _checkout(tmp_path)
    with pytest.raises(InputError, match=r"t\.tsv: no trial 'nope'; trials: tube_pull"):
        trial_files("nope", workdir=root)
    with pytest.raises(InputError, match="other.yaml: config file not found"):
        trial_files("tube_pull", workdir=root, configfile="config/other.yaml")


@pytest.mark.workflow
def test_workflow_picks_up_a_curation_file_at_the_conventional_path(tmp_path):
    wd = copy_workflow(tmp_path / "wf")
    (wd / "config" / "tiny.tsv").write_text(SHEET.splitlines()[0] + "\n" + SHEET.splitlines()[1]
                                            + "\n")
    # The bundled example curation sits at the conventional path: start without it.
    (wd / "resources/curation/tube_pull.yaml").unlink()
    target = "results/trials/tube_pull/graph_curated.h5"
    args = (target, "--config", "trials=config/tiny.tsv")
    result = run_snakemake(wd, *args)
    assert result.returncode == 0, result.stderr[-3000:]
    g = read_artifact(wd / target, "graph")
    assert not g.attrs["curated"]
    rest = g["rest_positions"]
    write_curation(wd / "resources/curation/tube_pull.yaml",
                   Curation(remove_clusters=rest[[0]], tolerance_mm=0.01))
    result = run_snakemake(wd, *args)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "rule curate:" in result.stdout + result.stderr
    assert "rule cluster:" not in result.stdout + result.stderr
    curated = read_artifact(wd / target, "graph")
    assert curated.attrs["curated"]
    assert len(curated["rest_positions"]) == len(rest) - 1
    assert not np.isclose(curated["rest_positions"], rest[0]).all(axis=1).any()


def test_an_empty_rois_cell_reads_the_trials_own_roi_file(workflow_dir):
    sheet = SHEET.splitlines()[0] + "\n" + SHEET.splitlines()[1].replace(
        "resources/rois/tube.yaml", "") + "\n"
    (workflow_dir / "config" / "tiny.tsv").write_text(sheet)
    target = "results/trials/tube_pull/metrics.h5"
    dry = run_snakemake(workflow_dir, "-n", target, "--config", "trials=config/tiny.tsv")
    assert dry.returncode != 0
    assert "resources/rois/tube_pull.yaml" in dry.stdout + dry.stderr
    shutil.copy(workflow_dir / "resources/rois/tube.yaml",
                workflow_dir / "resources/rois/tube_pull.yaml")
    dry = run_snakemake(workflow_dir, "-n", target, "--config", "trials=config/tiny.tsv")
    assert dry.returncode == 0, dry.stderr[-3000:]
