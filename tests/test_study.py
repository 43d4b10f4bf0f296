"""Where a trial's files live (vessel4d.study) and the workflow's curation-file convention."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, copy_workflow, run_snakemake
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
    """A workflow directory with the repository's config and session sheet, and SHEET."""
    (tmp_path / "config").mkdir()
    for name in ("config.yaml", "sessions.tsv"):
        shutil.copy(REPO / "config" / name, tmp_path / "config" / name)
    config = tmp_path / "config" / "config.yaml"
    config.write_text(config.read_text().replace("trials: config/trials.tsv",
                                                 "trials: config/t.tsv"))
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


# ---------------------------------------------------------------- the study model


def _study(*configfiles, **overrides):
    from vessel4d.study import Study, load_config, merge_config

    return Study(merge_config(load_config(configfiles, workdir=REPO), overrides), workdir=REPO)


def test_default_study_classifies_its_trials():
    study = _study()
    sweep = ["synth_bulk", *(f"synth_pull_{k}mm" for k in range(1, 6))]
    bench = ["synth_bench_cervical", "synth_bench_terminus"]
    assert study.synthetic == study.front == study.reconstructed == sweep + bench
    assert study.validated == study.front_synthetic == sweep + bench
    assert study.oracle == study.imported == []
    assert study.calibrated_sessions == ["paper_rig_real", "synth_rig"]
    # The figures show our reconstructions; pulls by magnitude, the bulk control first.
    assert study.figure_trials == sweep
    assert study.compared_conditions == ["bench-cervical", "bench-terminus"]
    assert study.compared == bench
    assert study.results == "results"
    assert study.session_stills("synth_rig") == "results/synthetic/synth_pull_3mm/calibration"


def test_shipped_studies_write_disjoint_outputs():
    """No two shipped configs build the same file (the shared tube examples aside, which
    every shipped config generates with the same example section)."""
    from vessel4d.study import load_config

    configs = ["config/quick.yaml", "config/oracle.yaml",
               "config/reconstruction_validation.yaml", "config/paper.yaml", "config/seeds.yaml"]
    outputs = {"default": set(_study().all_outputs())}
    for name in configs:
        outputs[name] = set(_study(name).all_outputs())
        assert load_config([name], workdir=REPO)["example"] == load_config(
            [], workdir=REPO)["example"]
    names = sorted(outputs)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            shared = {p for p in outputs[a] & outputs[b] if not p.startswith("results/examples/")}
            assert not shared, (a, b, sorted(shared)[:5])
    quick = _study("config/quick.yaml")
    assert quick.session_stills("synth_rig") == (
        "results/quick/synthetic/synth_pull_3mm/calibration")
    assert quick.rois_file("synth_pull_3mm_oracle") == Path(
        "results/quick/synthetic/synth_pull_3mm/rois.yaml")


def test_quick_study_options_per_trial():
    study = _study("config/quick.yaml")
    assert study.imported == ["tube_pull", "tube_bulk"]
    assert study.oracle == ["synth_pull_3mm_oracle"]
    assert study.synthetic_source("synth_pull_3mm_oracle") == "synth_pull_3mm"
    assert study.validation_source("synth_pull_3mm_oracle") == "oracle"
    # The generated lead-in (6 frames at 20 Hz) is trimmed off a synthetic recording.
    assert study.ingest_options("synth_pull_3mm")["start_s"] == pytest.approx(0.3)
    assert study.segmentation_options("synth_pull_3mm")["threshold_preset"] == \
        "black-background"
    assert study.synthetic_options("synth_pull_3mm")["magnitude_mm"] == 3.0
    assert study.import_options("tube_pull") == dict(source_format="npy-xyzrgb",
                                                     mm_per_unit=1.0, fps=20.0)
    assert study.curation_input("tube_pull") == ["resources/curation/tube_pull.yaml"]
    assert study.curation_input("tube_bulk") == []
    applied = _study("config/quick.yaml", auto_curation={"apply": True})
    assert applied.curation_input("tube_bulk") == [
        "results/quick/trials/tube_bulk/curation_suggested.yaml"]
    assert study.suggestion_views("synth_pull_3mm_oracle") == [
        "results/quick/trials/synth_pull_3mm/views.h5"]
    assert study.compared_conditions == ["pull", "bulk"]


def test_config_merge_and_defaults():
    from vessel4d.study import merge_config, validate_config

    merged = merge_config({"a": {"x": 1, "y": 2}, "b": 1}, {"a": {"y": 3}, "c": [1]})
    assert merged == {"a": {"x": 1, "y": 3}, "b": 1, "c": [1]}
    config = _study().config
    without = {k: v for k, v in config.items() if k not in ("results", "calibrate_sessions")}
    filled = validate_config(without)
    assert filled["results"] == "results" and filled["calibrate_sessions"] == []
    with pytest.raises(InputError, match=r"config coherence\.alpha: 'x' is not of type"):
        validate_config(merge_config(config, {"coherence": {"alpha": "x"}}))
    with pytest.raises(InputError, match="config results"):
        validate_config(merge_config(config, {"results": "../elsewhere"}))


def test_study_errors_name_the_sheet_row_and_field(tmp_path):
    from vessel4d.study import Study, load_config, parse_order_overrides

    root = _checkout(tmp_path)
    (root / "config" / "t.tsv").write_text(SHEET.replace("synth\tpull\t\tsynthetic",
                                                         "synth\tstretch\t\tsynthetic"))
    with pytest.raises(InputError, match=r"t\.tsv: invalid trial sheet:\n  line 4 "
                                         r"\(trial synth\), condition: 'stretch' is not one of"):
        Study(load_config(workdir=root), workdir=root)
    (root / "config" / "t.tsv").write_text(SHEET.replace("synth_oracle\tpull\tsynth\t",
                                                         "synth_oracle\tpull\tnowhere\t"))
    with pytest.raises(InputError, match=r"oracle trials must name a synthetic trial.*nowhere"):
        Study(load_config(workdir=root), workdir=root)
    (root / "config" / "t.tsv").write_text(SHEET.replace("synth_rig", "nowhere"))
    with pytest.raises(InputError, match=r"session\(s\) \['nowhere'\].*sessions\.tsv"):
        Study(load_config(workdir=root), workdir=root)
    (root / "config" / "t.tsv").write_text(SHEET + SHEET.splitlines(True)[1])
    with pytest.raises(InputError, match=r"repeated: \['tube_pull'\]"):
        Study(load_config(workdir=root), workdir=root)
    assert parse_order_overrides("cam3=rot180, cam8=flip_lr") == {"cam3": "rot180",
                                                                  "cam8": "flip_lr"}
    with pytest.raises(InputError, match="'cam3' is not CAMERA=ORDER"):
        parse_order_overrides("cam3")


def _seeded_study(tmp_path, seeds, sheet=SHEET):
    from vessel4d.study import Study, load_config

    root = _checkout(tmp_path)
    (root / "config" / "t.tsv").write_text(sheet)
    config = load_config(workdir=root)
    config["validation"]["seeds"] = seeds
    return Study(config, workdir=root)


def test_validation_seeds_derive_seed_runs_of_the_reconstructed_sweep(tmp_path):
    study = _seeded_study(tmp_path, [3, 5, 8])
    assert study.seed_runs == {"synth_seed5": "synth", "synth_seed8": "synth"}
    # A benchtop-like synthetic trial gets its seeds too; an imported one does not.
    (tmp_path / "bench").mkdir()
    bench = _seeded_study(tmp_path / "bench", [0, 1], SHEET + (
        "synth_bench\tbench-terminus\t\tsynthetic\t1.0\t20\t\t\tsynth_rig\n"))
    assert bench.seed_runs == {"synth_seed1": "synth", "synth_bench_seed1": "synth_bench"}
    # The seed runs reconstruct the base's views: nothing rendered or cropped again.
    assert study.synthetic == ["synth"] and study.front == ["synth"]
    assert study.reconstructed == ["synth", "synth_seed5", "synth_seed8"]
    assert study.reconstruction_views("synth_seed5") == "results/trials/synth/views.h5"
    assert study.ground_truth("synth_seed8") == "results/synthetic/synth/gt.h5"
    assert [study.seed(t) for t in study.reconstructed] == [3, 5, 8]
    assert study.reconstruction_options("synth_seed5")["overrides"]["seed"] == 5
    # One sample per condition in the paper's tables; all of them in the spread.
    assert "synth_seed5" in study.validated and "synth_seed5" not in study.tabled
    assert study.seed_sweep == ["synth", "synth_seed5", "synth_seed8"]
    assert not set(study.seed_runs) & set(study.figure_trials)
    outputs = study.all_outputs()
    assert "results/tables/seed_spread.csv" in outputs
    assert "results/validation/synth_seed8.csv" in outputs
    assert not any("synth_seed5" in p and ("videos" in p or "paraview" in p) for p in outputs)


def test_without_seeds_the_study_is_unchanged(tmp_path):
    study = _seeded_study(tmp_path, None)
    assert study.seed_runs == {} and study.seed_sweep == [] and study.tabled == study.validated
    assert study.reconstruction_options("synth") == study.reconstruction_options()
    assert not any("seed_spread" in p for p in study.all_outputs())


def _with_seeds(seeds):
    """SHEET with a seed column: ``{trial: seed}``, the other cells empty."""
    lines = SHEET.splitlines()
    out = [lines[0] + "\tseed"]
    for line in lines[1:]:
        out.append(f"{line}\t{seeds.get(line.split(chr(9))[0], '')}")
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("seeds, sheet, message", [
    ([1, 1], SHEET, "repeated seeds"),
    ([0, 1], SHEET.replace("synth\tpull\t\tsynthetic\t1.0\t20\t\t\tsynth_rig",
                           "synth\tpull\t\tsynthetic\t1.0\t20\t\t\t"), "no reconstructed"),
    ([0, 1], SHEET + "synth_seed1\tpull\t\tsynthetic\t1.0\t20\t\t\t\n", "also the name"),
    (None, _with_seeds({"tube_pull": 2}), "only reconstructed trials"),
    ([0, 1], _with_seeds({"synth": 4}), "differs from the first"),
])
def test_impossible_seeds_are_refused(tmp_path, seeds, sheet, message):
    with pytest.raises(InputError, match=message):
        _seeded_study(tmp_path, seeds, sheet)


def test_a_ply_4dgs_row_takes_its_times_from_an_export_record(tmp_path):
    from vessel4d.study import Study, load_config

    root = _checkout(tmp_path)
    header = ("trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration"
              "\texport_record\n")
    row = "ply\tpull\tmodel/gaussian_pertimestamp\tply-4dgs\t{mm}\t{fps}\tr.yaml\t\t{rec}\n"
    sheet = root / "config" / "t.tsv"
    (root / "dnerf").mkdir()
    sheet.write_text(header + row.format(mm="", fps="", rec="dnerf"))
    study = Study(load_config(workdir=root), workdir=root)
    assert study.import_inputs("ply") == {"source": "model/gaussian_pertimestamp",
                                          "export_record": "dnerf/vessel4d_export.yaml"}
    assert study.import_options("ply") == dict(source_format="ply-4dgs", mm_per_unit=None,
                                               fps=None)
    sheet.write_text(header + row.format(mm="50", fps="20", rec="dnerf/vessel4d_export.yaml"))
    with pytest.raises(InputError, match=r"\['ply'\] have fps and an export_record.*leave "
                                         r"fps empty"):
        Study(load_config(workdir=root), workdir=root)
    # Without a record, fps and mm_per_unit are required; a record is for ply-4dgs only.
    sheet.write_text(header + row.format(mm="", fps="", rec=""))
    with pytest.raises(InputError, match=r"line 2 \(trial ply\), row: 'fps' is a required "
                                         r"property"):
        Study(load_config(workdir=root), workdir=root)
    sheet.write_text(header + row.format(mm="1", fps="20", rec="dnerf").replace(
        "ply-4dgs", "npy-xyzrgb"))
    with pytest.raises(InputError, match=r"line 2 \(trial ply\), source_format: 'ply-4dgs' "
                                         r"was expected"):
        Study(load_config(workdir=root), workdir=root)
    sheet.write_text(SHEET)
    assert Study(load_config(workdir=root), workdir=root).import_inputs("tube_pull") == {
        "source": "results/examples/tube_pull_2mm.npy"}


def test_sheet_typos_line_breaks_and_lines_are_named(tmp_path):
    """Issue 20 (items 4, 9, 11): an unknown column names the nearest known one; a cell
    with a line break is refused; errors name the file's line (comments counted)."""
    from vessel4d.study import Study, load_config

    root = _checkout(tmp_path)
    sheet = root / "config" / "t.tsv"
    header = "trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration"
    good = "tube\tpull\tx.npy\tnpy-xyzrgb\t1\t20\t\t"
    sheet.write_text(header + "\treplicat\n" + good + "\tA\n")
    with pytest.raises(InputError, match=r"t\.tsv: trial sheet has unknown column\(s\) "
                                         r"'replicat' \(did you mean 'replicate'\?\)"):
        Study(load_config(workdir=root), workdir=root)
    sheet.write_text(header + '\n# a comment\n\n' + good + '\nbad\tpull\tx.npy\tnpy-xyzrgb'
                     '\t-1\t20\t\t\n')
    with pytest.raises(InputError, match=r"line 5 \(trial bad\), mm_per_unit"):
        Study(load_config(workdir=root), workdir=root)
    sheet.write_text(header + '\n' + good.replace("tube", '"tube\n"', 1) + "\n")
    with pytest.raises(InputError, match=r"line 2, column trial: the cell 'tube\\n' holds a "
                                         r"line break"):
        Study(load_config(workdir=root), workdir=root)
