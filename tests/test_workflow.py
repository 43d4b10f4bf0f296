"""The Snakemake workflow end to end: default run, determinism, no-op rerun, bad inputs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import copy_workflow, result_digests, run_snakemake
from test_provenance import check_audit

pytestmark = pytest.mark.workflow

HEADER = "trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration\n"


# A reconstruction schedule of ~45 s (enough bead clusters for every ROI) for the
# determinism and wiring checks; the real
# cpu-demo preset runs once, at the end of the default-study test.
FAST_RECONSTRUCTION = """\
reconstruction:
  preset: cpu-demo
  overrides:
    coarse_iterations: 600
    fine_iterations: 40
    frames: 4
    checkpoint_every: 50
    densify: {densify_from: 20, densify_until: 600, densify_interval: 20}
    optim: {lr_max_steps: 40}
"""

QUICK = ("--configfile", "config/quick.yaml")
QUICK_RESULTS = "results/quick"  # config/quick.yaml: results
QUICK_FAST = ("--configfile", "config/quick.yaml", "config/fast_reconstruction.yaml")


def test_quick_study_runs_deterministically_and_reruns_nothing(tmp_path):
    first = copy_workflow(tmp_path / "a")
    second = copy_workflow(tmp_path / "b")
    # Both checkouts share an output cache: the second takes the synthetic renders and
    # the reconstruction from it instead of recomputing them.
    cache = {"SNAKEMAKE_OUTPUT_CACHE": str(tmp_path / "cache")}
    (tmp_path / "cache").mkdir()
    logs = {}
    # The first checkout's stages record the modules they load (vessel4d.runner).
    audit = tmp_path / "imports.jsonl"
    for wd in (first, second):
        (wd / "config" / "fast_reconstruction.yaml").write_text(FAST_RECONSTRUCTION)
        env = dict(cache, VESSEL4D_IMPORT_AUDIT=str(audit)) if wd == first else cache
        result = run_snakemake(wd, *QUICK_FAST, "--cache", env=env)
        assert result.returncode == 0, result.stderr[-3000:]
        logs[wd] = result.stdout + result.stderr
    for output in ("results/quick/trials/synth_pull_3mm/trajectories.h5",
                   "results/quick/synthetic/synth_pull_3mm/gt.h5"):
        assert f"Moving output file {output} to cache" in logs[first], output
        assert f"Moving output file {output} to cache" not in logs[second], output
        assert f"Symlinking output file {output} from cache" in logs[second], output
    # Taken from the cache, the job never ran: its log stays empty.
    job_log = "results/quick/logs/synth_pull_3mm/reconstruct.log"
    assert "reconstruct_trial finished in" in (first / job_log).read_text()
    assert (second / job_log).read_text() == ""
    # Every job loaded only modules of its rule's derived import closure.
    assert check_audit(audit) >= 40
    digests = result_digests(first)
    assert "results/quick/trials/tube_pull/metrics.h5" in digests
    assert "results/quick/study_summary.csv" in digests
    for name in ("gt.h5", "rois.yaml", "preview_views.png", "preview_deformation.png",
                 "recording/cam5/000019.png", "calibration/cam9.png"):
        assert f"results/quick/synthetic/synth_pull_3mm/{name}" in digests, name
    validation = pd.read_csv(first / QUICK_RESULTS / "validation" / "synth_pull_3mm_oracle.csv")
    assert validation.loc[0, "source"] == "oracle" and validation.loc[0, "precision_1mm"] >= 0.99
    assert digests == result_digests(second)
    summary = pd.read_csv(first / QUICK_RESULTS / "study_summary.csv")
    assert set(summary["trial"]) == {"tube_pull", "tube_bulk", "synth_pull_3mm_oracle",
                                     "synth_pull_3mm"}
    for name in ("trajectories.h5", "reconstruction/psnr.csv", "reconstruction/preview.png",
                 "reconstruction/training_log.csv"):
        assert f"results/quick/trials/synth_pull_3mm/{name}" in digests, name
    assert not (first / QUICK_RESULTS / "trials" / "synth_pull_3mm" / "reconstruction"
                / "checkpoint.pt").exists()
    bulk = summary[(summary.trial == "tube_bulk") & (summary.roi != "whole_vessel")]
    np.testing.assert_allclose(bulk["max_median_displacement_mm"], 14.0, atol=0.02)
    for log in ("import", "cluster", "graph", "curate", "track", "metrics"):
        assert (first / QUICK_RESULTS / "logs" / "tube_pull" / f"{log}.log").is_file()
    # auto comparison: the imported tube trials are the only non-validation conditions.
    comparison = pd.read_csv(first / QUICK_RESULTS / "tables" / "condition_summary.csv")
    assert list(dict.fromkeys(comparison["condition"])) == ["pull", "bulk"]
    assert (comparison["n"] == 1).all() and comparison["ci_low"].isna().all()
    dry = run_snakemake(first, "-n", *QUICK_FAST)
    assert dry.returncode == 0
    assert "Nothing to be done" in dry.stdout + dry.stderr
    _check_reruns(first, tmp_path)
    _check_front(first)
    _check_reconstruction(first)
    _check_oracle_sweep(first)


def _check_oracle_sweep(wd):
    """The paper's sweep with the oracle source, run in the quick study's checkout: the
    analysis itself adds almost no error, and neither study invalidates the other."""
    import imageio.v3 as iio

    from vessel4d.io import read_artifact

    result = run_snakemake(wd, "--configfile", "config/oracle.yaml", timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    results = wd / "results" / "oracle"
    for stem in ("synthetic_validation", "synthetic_validation_supp", "regional_summary",
                 "scf_ablation"):
        assert (results / "tables" / f"{stem}.csv").is_file()
        assert r"\toprule" in (results / "tables" / f"{stem}.tex").read_text()
    for png in sorted((results / "figures").glob("*.png")):
        assert iio.imread(png).ndim == 3
    from vessel4d.study import VALIDATION_FIGURES

    assert sorted(png.stem for png in (results / "figures").glob("*.png")) == sorted(
        VALIDATION_FIGURES)
    assert len(list((results / "videos").glob("oracle_*.mp4"))) == 12
    table1 = pd.read_csv(results / "tables" / "synthetic_validation.csv")
    assert list(table1["condition"]) == ["Bulk", "1 mm", "2 mm", "3 mm", "4 mm", "5 mm"]
    assert (table1["source"] == "oracle").all()
    assert (table1["precision"] >= 0.99).all()
    ablation = pd.read_csv(results / "tables" / "scf_ablation.csv").set_index(["metric", "condition"])
    assert abs(ablation.loc[("Displacement (mm)", "w/ SCF"), "slope"] - 1.0) <= 0.02
    assert ablation.loc[("Displacement (mm)", "w/ SCF"), "n_pairs"] == 25
    bulk = read_artifact(results / "trials" / "oracle_bulk" / "metrics.h5", "metrics")
    assert np.median(np.abs(bulk["scf/edge_stress_mpa"][-1])) < 0.002
    # Same trial names, other parameters, own results folder: nothing reruns either way.
    for study in (QUICK, ("--configfile", "config/oracle.yaml")):
        dry = run_snakemake(wd, "-n", *study)
        assert "Nothing to be done" in dry.stdout + dry.stderr, (study, dry.stdout[-3000:])
    report = run_snakemake(wd, "--configfile", "config/oracle.yaml", "--report", "report.html")
    assert report.returncode == 0, report.stderr[-2000:]
    html = (wd / "report.html").read_text(errors="replace")
    assert "heatmaps.png" in html and "synthetic_validation.csv" in html


UPSTREAM_STAGES = {"example_tube", "synthesize", "ingest", "calibrate", "segment",
                   "prepare_views", "reconstruct", "import_trajectories", "oracle_trajectories",
                   "cluster", "build_graph", "suggest_curation", "curate"}
BEFORE_RECONSTRUCTION = {"example_tube", "synthesize", "synthetic_previews", "ingest",
                         "calibrate", "calibration_report", "segment", "mask_coverage_figure",
                         "prepare_views", "validate_front", "import_trajectories",
                         "oracle_trajectories", "views_video"}
DOWNSTREAM_OF_TRACK = {"track", "metrics", "trial_videos", "roi_timeseries", "roi_locations",
                       "pipeline_figure",
                       "validate_trial", "study_summary", "condition_comparison", "validation_tables",
                       "export_paraview", "provenance", "all"}


def _check_reruns(wd, tmp_path):
    """Content-addressed reruns (dry runs on the built quick study)."""
    # Touching inputs without changing them reruns nothing (checksums, profile limit).
    for path in ("results/quick/trials/tube_pull/trajectories.h5",
                 "results/quick/trials/synth_pull_3mm/views.h5", "resources/rois/tube.yaml"):
        (wd / path).touch()
    dry = run_snakemake(wd, "-n", *QUICK_FAST)
    assert "Nothing to be done" in dry.stdout + dry.stderr, dry.stdout[-3000:]
    # A new SCF parameter reruns exactly track and what depends on it, for every trial.
    (wd / "config" / "scf.yaml").write_text("coherence:\n  alpha: 0.2\n")
    dry = run_snakemake(wd, "-n", *QUICK_FAST, "config/scf.yaml")
    assert dry.returncode == 0, dry.stderr[-3000:]
    jobs = _job_counts(dry.stdout)
    assert set(jobs) == DOWNSTREAM_OF_TRACK, jobs
    assert jobs["track"] == 4 and jobs["metrics"] == 4
    # Applying the automatic suggestions reruns curate for the trials without a curation
    # file of their own (tube_pull has one) and everything downstream of it.
    (wd / "config" / "apply.yaml").write_text("auto_curation:\n  apply: true\n")
    dry = run_snakemake(wd, "-n", *QUICK_FAST, "config/apply.yaml")
    assert dry.returncode == 0, dry.stderr[-3000:]
    jobs = _job_counts(dry.stdout)
    assert set(jobs) == DOWNSTREAM_OF_TRACK | {"curate"}, jobs
    assert jobs["curate"] == 3 and jobs["track"] == 3, jobs
    # An edited stage module (its source digest is a param) does the same: a copy of the
    # package with one comment added to graph/coherence.py shadows the installed one.
    import shutil

    src = tmp_path / "edited_src"
    shutil.copytree(Path(__file__).resolve().parents[1] / "src", src)
    module = src / "vessel4d" / "graph" / "coherence.py"
    original = module.read_text()
    module.write_text(original + "\n# an edit\n")
    dry = run_snakemake(wd, "-n", *QUICK_FAST, env={"PYTHONPATH": str(src)})
    assert dry.returncode == 0, dry.stderr[-3000:]
    assert set(_job_counts(dry.stdout)) == DOWNSTREAM_OF_TRACK, dry.stdout[-3000:]
    module.write_text(original)
    # A plotting edit reruns figures only; a rasterizer edit the reconstruction and what
    # follows it, nothing before it.
    for name, rerun, kept in (("plotting.py", set(), UPSTREAM_STAGES | {"track", "metrics"}),
                              ("reconstruct/raster_torch.py", {"reconstruct", "track"},
                               BEFORE_RECONSTRUCTION)):
        module = src / "vessel4d" / name
        original = module.read_text()
        module.write_text(original + "\n# an edit\n")
        dry = run_snakemake(wd, "-n", *QUICK_FAST, env={"PYTHONPATH": str(src)})
        module.write_text(original)
        assert dry.returncode == 0, dry.stderr[-3000:]
        counts = _job_counts(dry.stdout)
        jobs = set(counts)
        assert jobs and rerun <= jobs and not jobs & kept, (name, jobs)
        if "reconstruct" in rerun:
            # Only the reconstructed trial's analysis follows; the tube trials' does not.
            assert counts["reconstruct"] == counts["cluster"] == 1, counts


def _check_reconstruction(wd):
    """The real cpu-demo preset on the quick study's 3 mm pull: only the reconstruction
    and what depends on it rerun, and the issue's accuracy targets hold."""
    dry = run_snakemake(wd, "-n", *QUICK)
    assert dry.returncode == 0, dry.stderr[-3000:]
    jobs = _job_counts(dry.stdout)
    assert jobs.get("reconstruct") == 1, jobs
    for upstream in ("synthesize", "ingest", "calibrate", "segment", "prepare_views",
                     "validate_front", "oracle_trajectories", "import_trajectories"):
        assert upstream not in jobs, jobs
    result = run_snakemake(wd, *QUICK, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    row = pd.read_csv(wd / QUICK_RESULTS / "validation" / "synth_pull_3mm.csv").iloc[0]
    assert row["source"] == "4dgs"
    assert row["precision_1mm"] >= 0.90
    assert row["cd_mm"] <= 2.0
    rois = pd.read_csv(wd / QUICK_RESULTS / "validation" / "synth_pull_3mm_rois.csv")
    error = (rois["scf_displacement_mm"] - rois["gt_displacement_mm"]).abs()
    assert (error <= 0.3).all(), rois[["roi", "gt_displacement_mm", "scf_displacement_mm"]]
    psnr = pd.read_csv(wd / QUICK_RESULTS / "trials" / "synth_pull_3mm" / "reconstruction"
                       / "psnr.csv")
    assert psnr["psnr_db"].min() > 20.0
    # Issue 8's targets for the automatic curation, on the 4DGS graph and the oracle's.
    scores = pd.read_csv(wd / QUICK_RESULTS / "tables" / "auto_curation.csv")
    scores = scores.set_index(["trial", "label"])["fraction_removed"]
    for trial in ("synth_pull_3mm", "synth_pull_3mm_oracle"):
        assert scores[(trial, "outside")] >= 0.90, scores
        assert 1 - scores[(trial, "true")] >= 0.98, scores


def _job_counts(dry_run_stdout):
    """{rule: count} from the job-stats table of a dry run."""
    counts, in_table = {}, False
    for line in dry_run_stdout.splitlines():
        if line.startswith("job ") and "count" in line:
            in_table = True
            continue
        if in_table:
            parts = line.split()
            if len(parts) == 2 and parts[1].isdigit():
                if parts[0] == "total":
                    break
                counts[parts[0]] = int(parts[1])
    return counts


def _check_front(wd):
    """The front of the pipeline on the synthetic trial, and on the same recording as a
    `recording` trial of the session (issue acceptance values)."""
    from vessel4d.io import read_artifact

    front = pd.read_csv(wd / QUICK_RESULTS / "validation" / "synth_pull_3mm_front.csv")
    assert len(front) == 9
    assert (front["rms_px"] < 0.3).all()
    assert (front[["fx_rel_error", "fy_rel_error"]] < 0.01).all().all()
    assert (front["center_error_mm"] < 0.5).all()
    assert (front["order_source"] == "marker").all()
    assert (front["iou_min"] >= 0.95).all()
    assert (front["points_near_mask_min"] >= 0.99).all()
    frames = read_artifact(wd / QUICK_RESULTS / "trials" / "synth_pull_3mm" / "frames.h5", "frames")
    np.testing.assert_array_equal(frames["sync/offset_frames"], [0, 1, 0, 2, 0, 1, 0, 0, 1])
    assert frames["images"].shape[:2] == (9, 20)

    sheet = (wd / "config" / "quick_trials.tsv").read_text()
    header = sheet.splitlines()[0] + "\tstart_s\n"
    row = ["rec", "pull", "results/quick/synthetic/synth_pull_3mm/recording", "recording", "", "",
           "", "", "", "synth_rig", "0.3"]
    # The same frames laid out as a lab's capture leaves them: one image folder per
    # camera and nothing else (no recording.yaml), the frame rate in the sheet.
    import shutil

    plain = wd / "recordings" / "plain"
    for cam in sorted((wd / QUICK_RESULTS / "synthetic" / "synth_pull_3mm" / "recording").iterdir()):
        if cam.is_dir():
            shutil.copytree(cam, plain / cam.name)
    assert not (plain / "recording.yaml").exists()
    plain_row = ["rec_plain", "pull", "recordings/plain", "recording", "", "20",
                 "results/quick/synthetic/synth_pull_3mm/rois.yaml", "", "", "synth_rig", "0.3"]
    synthetic = next(line for line in sheet.splitlines() if line.startswith("synth_pull_3mm\t"))
    # The session's stills come from the synthetic trial, so it stays in the sheet.
    (wd / "config" / "rec_trials.tsv").write_text(
        header + synthetic + "\t\n" + "\t".join(row) + "\n" + "\t".join(plain_row) + "\n")
    result = run_snakemake(wd, "results/quick/trials/rec/views.h5",
                           "results/quick/trials/rec_plain/summary.csv", *QUICK_FAST, "--config",
                           "trials=config/rec_trials.tsv")
    assert result.returncode == 0, result.stderr[-3000:]
    rec = read_artifact(wd / QUICK_RESULTS / "trials" / "rec" / "frames.h5", "frames")
    np.testing.assert_array_equal(rec["images"], frames["images"])
    views = read_artifact(wd / QUICK_RESULTS / "trials" / "rec" / "views.h5", "views")
    ours = read_artifact(wd / QUICK_RESULTS / "trials" / "synth_pull_3mm" / "views.h5", "views")
    np.testing.assert_array_equal(views["images"], ours["images"])
    np.testing.assert_allclose(views["K"], ours["K"])
    # The plain folder: the same frames, and the trial runs through to its metrics.
    flat = read_artifact(wd / QUICK_RESULTS / "trials" / "rec_plain" / "frames.h5", "frames")
    assert flat.attrs["source_layout"] == "images" and flat.attrs["fps"] == 20.0
    np.testing.assert_array_equal(flat["images"], frames["images"])
    summary = pd.read_csv(wd / QUICK_RESULTS / "trials" / "rec_plain" / "summary.csv")
    assert "whole_vessel" in set(summary["roi"]) and len(summary) >= 2
    assert np.isfinite(summary["max_median_displacement_mm"]).all()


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


def test_synthetic_row_with_unknown_condition(workflow_dir):
    row = ["s1", "stretch", "", "synthetic", 1.0, 20, "", ""]
    _fails(workflow_dir, _sheet(workflow_dir, [row]), "test_trials.tsv: invalid trial sheet",
           "'stretch' is not one of")


@pytest.mark.parametrize("name", ["../escape", "a;rm -rf x", ".hidden"])
def test_trial_names_cannot_escape_results_or_reach_a_shell(workflow_dir, tube_npy, name):
    row = _row(tube_npy)
    row[0] = name
    _fails(workflow_dir, _sheet(workflow_dir, [row]), "invalid trial sheet", "does not match")
    assert not (workflow_dir / "results").exists()


def test_trial_with_unknown_session(workflow_dir):
    header = HEADER.rstrip("\n") + "\tsession\n"
    row = ["r1", "pull", "recording/", "recording", 1.0, 20, "", "", "nowhere"]
    _fails(workflow_dir, _sheet(workflow_dir, [row], header), "test_trials.tsv",
           "session(s) ['nowhere']", "sessions.tsv")


def test_recording_needs_a_session(workflow_dir):
    row = ["r1", "pull", "recording/", "recording", 1.0, 20, "", ""]
    _fails(workflow_dir, _sheet(workflow_dir, [row]), "test_trials.tsv: invalid trial sheet",
           "'session' is a required property")


def test_oracle_must_name_a_synthetic_trial(workflow_dir):
    row = ["o1", "pull", "nowhere", "oracle", 1.0, 20, "", ""]
    _fails(workflow_dir, _sheet(workflow_dir, [row]), "oracle trials must name a synthetic trial",
           "nowhere")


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


def test_rules_are_snakefmt_formatted():
    from conftest import REPO

    result = subprocess.run([sys.executable, "-m", "snakefmt", "--check", "Snakefile", "rules"],
                            cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


NO_SOFTWARE_ENV = "Specify a conda environment or container for each rule."


def test_lint_is_clean(workflow_dir):
    """No lint but the one the workflow accepts on purpose: rules name no conda
    environment or container (the environment is the README's virtual environment;
    docs/workflow.md, "Software environment")."""
    result = run_snakemake(workflow_dir, "--lint")
    text = result.stdout + result.stderr
    assert "Lints for snakefile" not in text, text[-3000:]
    titles = re.findall(r"^    \* (.+?):?$", text, re.M)
    assert len(titles) >= 25, text[-3000:]
    assert set(titles) == {NO_SOFTWARE_ENV.rstrip(".") + "."}, set(titles)


def test_ply_folder_and_trajectories_sources_agree_with_npy(workflow_dir, tube_npy):
    """The same primitives as 4DGS PLY frames (in metres) and as our own artifact."""
    from test_importers import write_ply

    from vessel4d.io import read_artifact, write_artifact
    from vessel4d.io.importers import import_npy_xyzrgb

    array = np.load(tube_npy)
    folder = workflow_dir / "ply_export"
    folder.mkdir()
    n = array.shape[1]
    for t, frame in enumerate(array):
        props = {"x": frame[:, 0] / 1000, "y": frame[:, 1] / 1000, "z": frame[:, 2] / 1000}
        for c in range(3):
            props[f"f_dc_{c}"] = (frame[:, 3 + c] - 0.5) / 0.28209479177387814
        props["opacity"] = np.full(n, 2.0)            # sigmoid -> 0.88
        for c in range(3):
            props[f"scale_{c}"] = np.full(n, np.log(1e-4))  # 0.1 mm after unit conversion
        write_ply(folder / f"time_{t:05d}.ply", props)
    h5 = workflow_dir / "export.h5"
    write_artifact(h5, "trajectories", import_npy_xyzrgb(tube_npy, fps=20),
                   attrs={"source_format": "npy-xyzrgb"})
    rows = [["npy", "pull", tube_npy, "npy-xyzrgb", 1.0, 20, "resources/rois/tube.yaml", ""],
            ["ply", "pull", "ply_export", "ply-4dgs", 1000.0, 20, "resources/rois/tube.yaml", ""],
            ["h5", "pull", "export.h5", "trajectories-h5", 1.0, "", "resources/rois/tube.yaml", ""]]
    result = run_snakemake(workflow_dir, "--config", _sheet(workflow_dir, rows))
    assert result.returncode == 0, result.stderr[-3000:]
    summaries = {name: pd.read_csv(workflow_dir / "results" / "trials" / name / "summary.csv")
                 for name in ("npy", "ply", "h5")}
    for name in ("ply", "h5"):
        for column in ("max_median_displacement_mm", "max_median_stress_mpa"):
            np.testing.assert_allclose(summaries[name][column], summaries["npy"][column],
                                       rtol=1e-4, atol=1e-6, err_msg=f"{name} {column}")
    # PLY carries opacity and scales; only our own reconstruction records the visibility.
    clusters = read_artifact(workflow_dir / "results" / "trials" / "ply" / "clusters.h5", "clusters")
    assert clusters.attrs["filters_applied"] == '["min_radius_mm","min_opacity","min_rgb_std"]'
    assert clusters.attrs["filters_skipped"] == '["min_visibility"]'


def test_an_implausible_rig_stops_the_workflow_unless_the_session_accepts_it(workflow_dir):
    wd = workflow_dir
    # The real photographs with the wrong first-square colour forced: every camera lands
    # on the wrong side of the board.
    (wd / "config" / "black.yaml").write_text("calibration:\n  first_square: black\n")
    target = "results/sessions/paper_rig_real/calibration.h5"
    result = run_snakemake(wd, target, "--configfile", "config/black.yaml")
    assert result.returncode != 0
    log = (wd / "results" / "logs" / "sessions" / "paper_rig_real" / "calibrate.log").read_text()
    assert "the solved rig is implausible" in log and "first_square: auto" in log
    assert not (wd / target).exists()
    sessions = (wd / "config" / "sessions.tsv").read_text().splitlines()
    header = sessions[0] + "\taccept_implausible"
    rows = [line + ("\tyes" if line.startswith("paper_rig_real\t") else "\t")
            for line in sessions[1:] if not line.startswith("#")]
    (wd / "config" / "accepting.tsv").write_text("\n".join([header, *rows]) + "\n")
    result = run_snakemake(wd, target, "--configfile", "config/black.yaml", "--config",
                           "sessions=config/accepting.tsv")
    assert result.returncode == 0, result.stderr[-3000:]
    cameras = pd.read_csv(wd / "results" / "sessions" / "paper_rig_real" / "cameras.csv")
    assert (cameras["problems"] == "side").all()
