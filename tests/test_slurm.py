"""The workflow on a SLURM cluster (the one-node Slurm of .ci/slurm.sh): same bytes as locally."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import copy_workflow, result_digests, run_snakemake

pytestmark = pytest.mark.workflow

UNAVAILABLE = Path("/tmp/vessel4d-slurm/unavailable")
SHEET = ("trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration\n"
         "tube_pull\tpull\tresults/examples/tube_pull_2mm.npy\tnpy-xyzrgb\t1.0\t20\t"
         "resources/rois/tube.yaml\tresources/curation/tube_pull.yaml\n")


def _cluster_or_skip():
    if shutil.which("sbatch") is None or shutil.which("sinfo") is None:
        reason = UNAVAILABLE.read_text().strip() if UNAVAILABLE.is_file() else ""
        pytest.skip(f"no Slurm here (sbatch/sinfo not found; CI starts one with "
                    f".ci/slurm.sh start){': ' + reason if reason else ''}")
    state = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True)
    if state.returncode != 0 or not any(s in state.stdout for s in ("idle", "mix")):
        pytest.skip(f"Slurm is installed but no node is idle: {state.stdout or state.stderr}")


def test_tiny_study_on_slurm_matches_the_local_run(tmp_path):
    _cluster_or_skip()
    runs = {}
    # Faster polling than the profile's cluster-friendly defaults: the jobs here are seconds.
    fast_polling = ("--seconds-between-status-checks", "2",
                    "--slurm-init-seconds-before-status-checks", "1")
    for name, extra in (("local", ()), ("slurm", ("--profile", "profiles/slurm", *fast_polling))):
        wd = copy_workflow(tmp_path / name)
        (wd / "config" / "tiny.tsv").write_text(SHEET)
        result = run_snakemake(wd, *extra, "--config", "trials=config/tiny.tsv", timeout=900)
        assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
        runs[name] = (wd, result.stdout + result.stderr)
    slurm_log = runs["slurm"][1]
    assert "SLURM jobid" in slurm_log or "slurm jobid" in slurm_log.lower(), slurm_log[-3000:]
    suffixes = (".h5", ".csv", ".npy", ".png", ".yaml", ".mp4")
    local = result_digests(runs["local"][0], suffixes)
    cluster = result_digests(runs["slurm"][0], suffixes)
    assert "results/trials/tube_pull/metrics.h5" in local
    assert cluster == local
