"""Shared fixtures: a small tube example and a copy of the workflow to run in."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
WORKFLOW_PARTS = ("Snakefile", "rules", "workflow", "config", "profiles", "resources")


@pytest.fixture(scope="session")
def tube_npy(tmp_path_factory) -> Path:
    """The pull example (T = 8) written once per session."""
    from vessel4d import stages

    path = tmp_path_factory.mktemp("example") / "tube_pull.npy"
    stages.make_example(path, condition="pull", magnitude_mm=2.0, n_frames=8)
    return path


def result_digests(root: Path, suffixes=(".h5", ".csv", ".npy", ".png", ".yaml")) -> dict:
    """SHA-256 of every result file (of ``suffixes``) under ``root/results``, by path.

    Follows symlinks: outputs taken from the between-workflow cache are links into it.
    """
    import hashlib

    files = sorted(Path(folder, name) for folder, _, names in
                   os.walk(root / "results", followlinks=True) for name in names)
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files if p.suffix in suffixes}


def copy_workflow(dest: Path) -> Path:
    """Copy the workflow (no results) into ``dest`` and return it."""
    dest.mkdir(parents=True, exist_ok=True)
    for part in WORKFLOW_PARTS:
        src = REPO / part
        if src.is_dir():
            shutil.copytree(src, dest / part)
        else:
            shutil.copy2(src, dest / part)
    return dest


def run_snakemake(workdir: Path, *args: str, timeout: int = 600,
                  env: dict | None = None) -> subprocess.CompletedProcess:
    """Run snakemake in ``workdir`` with the test interpreter's environment (+ ``env``)."""
    env = {**os.environ, **(env or {})}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run(
        [sys.executable, "-m", "snakemake", "--cores", "2", *args],
        cwd=workdir, env=env, capture_output=True, text=True, timeout=timeout,
    )


@pytest.fixture
def workflow_dir(tmp_path) -> Path:
    return copy_workflow(tmp_path / "wf")
