"""Documented results are generated from results/ and never older than their code."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vessel4d import docs
from vessel4d.errors import InputError
from vessel4d.provenance import code_digest
from vessel4d.stages.provenance import write_provenance
from vessel4d.validation import paper

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "workflow" / "scripts"


def test_documented_results_are_not_older_than_the_code_that_makes_them():
    """Issue 17: a table in README.md or docs/ whose recorded code digests differ from
    today's code is stale; rerun the studies and `vessel4d docs` (vessel4d/docs.py)."""
    stale = docs.stale_blocks(REPO)
    assert stale == [], ("documented results older than their code (rerun `snakemake --cores 2`, "
                         "`snakemake --cores 2 --configfile config/oracle.yaml`, then "
                         "`vessel4d docs`):\n" + "\n".join(stale))


def test_every_block_in_the_docs_is_known_and_every_known_block_is_documented():
    found = {}
    for path in docs.markdown_files(REPO):
        for name in docs.blocks_in(path.read_text()):
            assert name not in found, f"block {name} in {path} and {found.get(name)}"
            found[name] = path
    assert set(found) == set(docs.BLOCKS_BY_NAME)
    for block in docs.BLOCKS:
        assert all((SCRIPTS / f"{s}.py").is_file() for s in block.scripts), block.name


def _fake_study(root: Path) -> Path:
    """A results folder with two validated trials, written by hand with known numbers."""
    results = root / "results"
    (results / "validation").mkdir(parents=True)
    (results / "tables").mkdir()
    common = dict(source="4dgs", cd_norm=15.0, delta_cd_mm=0.1, delta_cd_rel=0.3)
    rows = {
        "synth_bulk": dict(condition="bulk", magnitude_mm=14.0, precision_1mm=0.9655,
                           cd_mm=1.5851, edge_stress_median_mpa=0.00251,
                           edge_stress_p90_mpa=0.0123),
        "synth_pull_1mm": dict(condition="pull", magnitude_mm=1.0, precision_1mm=0.9506,
                               cd_mm=1.5818, edge_stress_median_mpa=0.00449,
                               edge_stress_p90_mpa=0.02),
    }
    rois = {"synth_bulk": [(14.0, 14.02, 0.0, 0.001), (14.0, 13.99, 0.0, 0.002)],
            "synth_pull_1mm": [(1.0, 0.9, 0.005, 0.006), (2.0, 2.25, 0.01, 0.012)]}
    for trial, row in rows.items():
        pd.DataFrame([dict(trial=trial, variant=v, **common, **row) for v in ("scf", "raw")]
                     ).to_csv(results / "validation" / f"{trial}.csv", index=False)
        pd.DataFrame([dict(trial=trial, condition=row["condition"], magnitude_mm=row["magnitude_mm"],
                           source="4dgs", roi=f"R{k + 1}", gt_displacement_mm=g,
                           scf_displacement_mm=s, raw_displacement_mm=s, gt_stress_mpa=gs,
                           scf_stress_mpa=ss, raw_stress_mpa=ss)
                      for k, (g, s, gs, ss) in enumerate(rois[trial])]
                     ).to_csv(results / "validation" / f"{trial}_rois.csv", index=False)
    pd.DataFrame([dict(source="4dgs", metric="Displacement (mm)", condition="w/ SCF", n_pairs=25,
                       slope=1.00268, intercept=0.00391, r2=0.98735, ba_bias=0.00746,
                       lower_loa=-0.28093, upper_loa=0.29585)]
                 ).to_csv(results / "tables" / "scf_ablation.csv", index=False)
    log = results / "logs" / "synth_pull_1mm" / "reconstruct.log"
    log.parent.mkdir(parents=True)
    log.write_text("... INFO vessel4d: reconstruct: PSNR (masked) median 26.07 dB, min 24.5 dB\n"
                   "... INFO vessel4d: reconstruct_trial finished in 123.4 s\n")
    (root / "workflow").symlink_to(REPO / "workflow")
    code = {p.stem: code_digest(p) for p in SCRIPTS.glob("*.py")}
    write_provenance(results / "provenance.json", code=code, repository=REPO, study="results")
    return results


def test_generate_writes_the_numbers_of_results_and_detects_staleness(tmp_path):
    _fake_study(tmp_path)
    (tmp_path / "docs" / "images").mkdir(parents=True)
    page = tmp_path / "docs" / "validation.md"
    page.write_text("# Page\n\nbefore\n\n<!-- generated: default-study-trials -->\nold numbers\n"
                    "<!-- /generated: default-study-trials -->\n\nbetween\n\n"
                    "<!-- generated: default-study-agreement -->\n"
                    "<!-- /generated: default-study-agreement -->\nafter\n"
                    "<!-- generated: oracle-trials -->\nold oracle\n<!-- /generated: oracle-trials -->\n")
    messages = []
    assert docs.generate(tmp_path, log=messages.append) == [page]
    # No oracle study: its block is left as it was, and the log says so.
    assert any("skipped the blocks from results/oracle/" in m for m in messages)
    text = page.read_text()
    assert "\nold oracle\n" in text
    text = text[:text.index("<!-- generated: oracle-trials")]
    assert text.startswith("# Page\n\nbefore\n\n<!-- generated: default-study-trials -->\n| trial |")
    assert "old numbers" not in text and text.endswith("after\n") and "\nbetween\n" in text
    page.write_text(text)
    # Hand-checked values: worst ROI error of the 1 mm pull is R2's 2.25 - 2.0 = +0.25 mm.
    assert "| `synth_bulk` | 0.966 | 1.59 | +0.02 (R1) | 0.0025 | n/a | n/a |" in text
    assert "| `synth_pull_1mm` | 0.951 | 1.58 | +0.25 (R2) | 0.0045 | 26.1 | 123 |" in text
    assert ("- Displacement (mm), w/ SCF, 25 pairs: slope 1.003, intercept +0.004 mm, R^2 0.987, "
            "Bland-Altman bias +0.007 mm, limits -0.281 to +0.296 mm (paper: 0.987, -0.112, "
            "0.992, -0.142, -0.385 to +0.100).") in text
    assert "median edge \\|sigma_e\\| 0.0025 MPa, 90th percentile 0.0123 MPa" in text
    record = json.loads((tmp_path / "results" / "provenance.json").read_text())
    assert f"commit {record['commit'][:10]}" in text and record["finished_utc"] in text
    # Idempotent; current against today's code.
    assert docs.generate(tmp_path, log=messages.append) == []
    assert docs.stale_blocks(tmp_path) == []
    # A recorded digest that is not today's code is stale, named by file, block and script.
    page.write_text(text.replace(record["code"]["reconstruct"], "0" * 64, 1))
    assert docs.stale_blocks(tmp_path) == ["docs/validation.md: default-study-trials: reconstruct"]
    # A block never generated is stale too.
    page.write_text(text + "<!-- generated: oracle-trials -->\n<!-- /generated: oracle-trials -->\n")
    assert docs.stale_blocks(tmp_path) == ["docs/validation.md: oracle-trials: never generated"]


def test_regional_response_table_against_the_paper(tmp_path):
    results = tmp_path / "results"
    (results / "validation").mkdir(parents=True)
    rows = []
    for m in (1.0, 5.0):
        for k, name in enumerate(("R1", "R2", "R3", "R4", "R5")):
            rows.append(dict(trial=f"p{m:g}", condition="pull", magnitude_mm=m, source="oracle",
                             roi=name, gt_displacement_mm=m * (1.0 + 0.1 * k),
                             gt_stress_mpa=0.01 * m * (k + 1)))
    pd.DataFrame(rows).to_csv(results / "validation" / "p_rois.csv", index=False)
    table = docs.regional_response_table(results)
    # R3: 1.2 mm/mm against the paper's 0.302 (ratio 3.97); stress 0.03 vs 0.010 at 1 mm
    # (3.00), 0.15 vs 0.052 at 5 mm (2.88).
    assert "| R3 | 1.200 | 0.302 | 3.97 | 0.0300 | 0.010 | 3.00 | 0.1500 | 0.052 | 2.88 |" in table
    assert "GT stress at 1 mm" in table and "GT stress at 5 mm" in table


def test_replace_blocks_needs_exactly_one_marker_pair():
    with pytest.raises(InputError, match="page.md: expected one"):
        docs.replace_blocks("no markers", {"x": "body\n"}, where="page.md")
    twice = "<!-- generated: x -->\n<!-- /generated: x -->\n" * 2
    with pytest.raises(InputError, match="expected one"):
        docs.replace_blocks(twice, {"x": "body\n"})


def test_provenance_record_names_commit_machine_and_code(tmp_path):
    record = write_provenance(tmp_path / "p.json", code={"b": "2", "a": "1"}, repository=REPO,
                              study="results")
    assert json.loads((tmp_path / "p.json").read_text()) == record
    assert list(record["code"]) == ["a", "b"]
    assert record["machine"]["cpus"] >= 1 and record["finished_utc"].endswith("Z")
    assert record["commit"] is None or len(record["commit"]) == 40
    outside = write_provenance(tmp_path / "q.json", code={}, repository=tmp_path, study="x")
    assert outside["commit"] is None and outside["modified_files"] is None
    with pytest.raises(InputError, match="provenance.json: no provenance record"):
        docs.read_provenance(tmp_path)
    assert np.isnan(docs.stage_log(tmp_path, "t", "reconstruct")["seconds"])


def test_benchmark_tables_set_ours_beside_the_papers(tmp_path):
    tables = tmp_path / "tables"
    tables.mkdir()
    pd.DataFrame([dict(source="4dgs", trial="synth_pull_1mm", condition="1 mm", n_frames=20,
                       cd_mm=1.5818, cd_norm=15.34, cd_norm_recon=2.1, delta_cd_rel=0.335,
                       precision=0.9506, displacement_error_mm_abs=0.0427,
                       displacement_error_pct_abs=7.144, stress_bias_mpa_abs=0.01289),
                  dict(source="oracle", trial="o1", condition="Bulk", n_frames=20, cd_mm=0.7,
                       cd_norm=7.0, cd_norm_recon=1.0, delta_cd_rel=0.1, precision=1.0,
                       displacement_error_mm_abs=0.01, displacement_error_pct_abs=0.1,
                       stress_bias_mpa_abs=0.001)]
                 ).to_csv(tables / "synthetic_validation.csv", index=False)
    t1 = docs.table1_comparison(tmp_path)
    # Only the reconstruction's rows, each cell ours (paper Table 1).
    assert t1.count("\n") == 3 and "| Bulk |" not in t1
    assert ("| 1 mm | 20 (~111) | 1.582 (1.815) | 15.34 (3.04) | 2.10 (3.04) | 0.335 (0.139) | "
            "0.951 (0.970) | 0.043 (0.047) | 7.14 (7.17) | 0.0129 (0.0040) |") in t1
    rows = []
    for name in paper.ROI_NAMES:
        for method, scale in (("GT", 1.0), ("Ours", 0.9)):
            rows.append(dict(source="4dgs", region=name, method=method,
                             displacement_mm_5mm=scale * 5.0, stress_mpa_5mm=scale * 0.05))
    pd.DataFrame(rows).to_csv(tables / "regional_summary.csv", index=False)
    s2 = docs.table_s2_comparison(tmp_path)
    assert "| R3 | 5.000 (1.510) | 4.500 (1.458) | 0.050 (0.052) | 0.045 (0.058) |" in s2
    pd.DataFrame([dict(source="4dgs", metric="Stress (MPa)", condition="w/o SCF", n_pairs=25,
                       slope=1.2476, intercept=0.0012, r2=0.88, ba_bias=0.02, lower_loa=-0.07,
                       upper_loa=0.11)]).to_csv(tables / "scf_ablation.csv", index=False)
    s3 = docs.table_s3_comparison(tmp_path)
    assert ("| Stress (MPa) | w/o SCF | 25 (25) | 1.248 (1.083) | 0.001 (0.008) | 0.880 (0.964) | "
            "0.020 (0.010) | -0.070 (0.003) | 0.110 (0.016) |") in s3


def test_docs_command_rewrites_and_fails_on_stale_blocks(tmp_path, capsys):
    from vessel4d.cli import main

    _fake_study(tmp_path)
    (tmp_path / "docs").mkdir()
    page = tmp_path / "docs" / "validation.md"
    page.write_text("<!-- generated: default-study-trials -->\n<!-- /generated: default-study-trials -->\n")
    assert main(["docs", "--root", str(tmp_path)]) == 0
    assert f"rewrote {page}" in capsys.readouterr().out
    assert main(["docs", "--root", str(tmp_path)]) == 0
    assert "every generated block is up to date" in capsys.readouterr().out
    # Results recorded with other code: rewritten, but still stale, so the command fails.
    record = json.loads((tmp_path / "results" / "provenance.json").read_text())
    record["code"]["track"] = "f" * 64
    (tmp_path / "results" / "provenance.json").write_text(json.dumps(record))
    with pytest.raises(SystemExit) as exit_info:
        main(["docs", "--root", str(tmp_path)])
    assert exit_info.value.code == 1
    assert "still older than its code: docs/validation.md: default-study-trials: track" in \
        capsys.readouterr().out


def test_table_s2_gt_and_our_pull_response_line_up_by_roi_and_pull():
    ref = paper.table_s2_gt(["R3", "R9"], [2.0, 2.5])
    np.testing.assert_array_equal(ref["displacement"][0], [0.604, np.nan])
    np.testing.assert_array_equal(ref["stress"][0], [0.021, np.nan])
    assert np.isnan(ref["displacement"][1]).all()
    rows = pd.DataFrame([dict(condition=c, magnitude_mm=m, roi=r, gt_displacement_mm=d,
                              gt_stress_mpa=s)
                         for c, m, r, d, s in (("pull", 2, "R2", 1.9, 0.02), ("pull", 1, "R2", 0.9, 0.01),
                                               ("pull", 1, "R1", 1.0, 0.005), ("bulk", 14, "R1", 14, 0.0))])
    magnitudes, rois, response = paper.gt_pull_response(rows)
    assert magnitudes == [1.0, 2.0] and rois == ["R2", "R1"]
    np.testing.assert_array_equal(response["displacement"], [[0.9, 1.9], [1.0, np.nan]])
    np.testing.assert_array_equal(response["stress"][0], [0.01, 0.02])


def test_run_time_counts_the_time_jobs_ran_not_the_idle_time_between_runs(tmp_path):
    import os

    from vessel4d.docs import run_time_line

    logs = tmp_path / "logs"
    # Two overlapping jobs (0-100 s, 50-150 s), a reconstruction, and a job of a later
    # run 850 s after: 150 + 100 s of jobs, not 1100 s of span.
    for name, seconds, end in (("a/ingest", 100, 1_000_100), ("b/reconstruct", 100, 1_000_150),
                               ("later", 100, 1_001_100)):
        path = logs / f"{name}.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        stage = "reconstruct_trial" if "reconstruct" in name else "stage"
        path.write_text(f"2026-01-01 INFO vessel4d: {stage} finished in {seconds:.1f} s\n")
        os.utime(path, (end, end))
    (logs / "no_timing.log").write_text("a log without a finished line\n")
    line = run_time_line(tmp_path)
    assert line.startswith("4 min 10 s of wall time with at least one job running")
    assert line.rstrip().endswith("; 1 reconstructions of 1.7-1.7 min")


def test_targets_table_takes_the_worst_condition_and_judges_the_seed_mean(tmp_path):
    tables, validation = tmp_path / "tables", tmp_path / "validation"
    tables.mkdir()
    validation.mkdir()
    rows = []
    # The benchtop-like condition is worse everywhere, but it has its own target.
    for condition, precision, cd, disp in (("Bulk", 0.99, 1.2, 0.01), ("1 mm", 0.985, 1.45, 0.04),
                                            ("3 mm", 0.97, 1.40, 0.06),
                                            ("bench-terminus 1.5 mm", 0.9, 1.9, 0.3)):
        for statistic, mean in (("precision", precision), ("cd_mm", cd),
                                ("displacement_error_mm_abs", disp)):
            rows.append(dict(source="4dgs", table="Table 1", condition=condition,
                             statistic=statistic, seeds=3, mean=mean, sd=0.001, min=mean,
                             max=mean))
    for metric, slope, r2 in (("Displacement (mm)", 1.01, 0.996), ("Stress (MPa)", 1.2, 0.9)):
        for statistic, mean in (("slope", slope), ("r2", r2)):
            rows.append(dict(source="4dgs", table="Table S3", condition=f"{metric}, w/ SCF",
                             statistic=statistic, seeds=3, mean=mean, sd=0.01, min=mean,
                             max=mean))
            rows.append(dict(source="4dgs", table="Table S3",
                             condition=f"{metric}, w/ SCF, GT on the graph",
                             statistic=statistic, seeds=3, mean=mean - 0.1, sd=0.02,
                             min=mean, max=mean))
    pd.DataFrame(rows).to_csv(tables / "seed_spread.csv", index=False)
    for seed, (median, p90) in enumerate(((0.001, 0.008), (0.002, 0.012), (0.003, 0.01))):
        pd.DataFrame([dict(trial=f"synth_bulk_seed{seed}", condition="bulk", source="4dgs",
                           variant="scf", precision_1mm=0.99, edge_stress_median_mpa=median,
                           edge_stress_p90_mpa=p90)]).to_csv(validation / f"b{seed}.csv",
                                                             index=False)
    text = docs.targets_table(tmp_path)
    # Worst precision is the 3 mm pull's (not met); the bulk's CD is not a pull's.
    assert "| 0.970 ± 0.001 (3 mm) | **no** |" in text
    assert "| <= 1.5 | 1.450 ± 0.001 (1 mm) | yes |" in text
    assert "| <= 0.05 | 0.060 ± 0.001 (3 mm) | **no** |" in text
    assert "| 1 ± 0.02 / >= 0.995 | 1.010 ± 0.010 / 0.996 ± 0.010 | yes |" in text
    assert "| 1.068 / 0.969 | 1 ± 0.05 / >= 0.98 | 1.200 ± 0.010 / 0.900 ± 0.010 | **no** |" in text
    # Bulk: mean of the seeds 0.002 / 0.010, SD 0.001 / 0.002; both just met.
    assert "| 0.0020 ± 0.0010 / 0.0100 ± 0.0020 (3 seeds) | yes |" in text
    # No reconstruct logs: no time row.
    assert "reconstruct time" not in text and text.count("\n") == 10
    # The same-graph diagnostic, after the table, from the "GT on the graph" rows.
    assert text.endswith("w/ SCF: displacement slope 0.910 ± 0.020, R^2 0.896 ± 0.020; "
                         "stress slope 1.100 ± 0.020, R^2 0.800 ± 0.020.\n")
    # Seed runs of one trial are its seeds: the mean judges the precision, and a gap in
    # any seed is a lost segment.
    bench = pd.DataFrame([dict(trial=trial, condition=trial.split("_")[1].replace("bench", "bench-"),
                               source="4dgs", variant="scf", precision_1mm=p, gap_max_mm=gap)
                          for trial, p, gap in (
                              ("synth_benchterminus", 0.96, 2.0),
                              ("synth_benchterminus_seed1", 0.95, 3.21),
                              ("synth_benchterminus_seed2", 0.97, 2.2),
                              ("synth_benchcervical", 0.96, 2.5),
                              ("synth_benchcervical_seed1", 0.93, 2.4),
                              ("synth_benchcervical_seed2", 0.95, 2.6))])
    bench.to_csv(validation / "bench.csv", index=False)
    assert docs.bench_precision_line(tmp_path) == (
        "- Precision at 1 mm of the benchtop-like trials (mean of 3 seeds; target >= 0.95, "
        "**not met**): `synth_benchcervical` 0.947 (0.960, 0.930, 0.950), "
        "`synth_benchterminus` 0.960 (0.960, 0.950, 0.970).\n"
        "- No lost segment in any seed (the largest distance from the ground-truth surface to "
        "a tracked vertex at the last frame, below 3 mm, the paper's largest tolerance: "
        "**not met**): `synth_benchcervical` 2.60 mm (2.50, 2.40, 2.60), "
        "`synth_benchterminus` 3.21 mm (2.00, 3.21, 2.20).\n")
    # One seed (the default study): the values alone.
    bench[~bench["trial"].str.contains("seed")].to_csv(validation / "bench.csv", index=False)
    assert docs.bench_precision_line(tmp_path).startswith(
        "- Precision at 1 mm of the benchtop-like trials (1 seed; target >= 0.95, met): "
        "`synth_benchcervical` 0.960, `synth_benchterminus` 0.960.\n")
