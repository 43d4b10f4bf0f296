"""Repository-level promises: README commands, CI script, dependency rules."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _readme_commands():
    text = (REPO / "README.md").read_text()
    head = text.split("## What the workflow does")[0]
    return re.findall(r"```\n(.+?)\n```", head)


def test_readme_has_the_two_commands_and_ci_runs_the_test_one():
    commands = _readme_commands()
    assert len(commands) == 2, commands
    main, tests = commands
    assert "&& snakemake --cores 2 &&" in main and main.endswith("--report results/report.html")
    assert "pytest" in tests and "constraints.txt" in tests
    assert tests in (REPO / ".ci" / "run").read_text()


def test_analysis_core_imports_neither_torch_nor_files_libraries():
    code = ("import sys, vessel4d.graph, vessel4d.metrics\n"
            "bad = [m for m in ('torch', 'cv2', 'h5py', 'snakemake') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_package_never_imports_snakemake_or_unpickles():
    for path in (REPO / "src" / "vessel4d").rglob("*.py"):
        text = path.read_text()
        assert not re.search(r"^\s*(import|from)\s+snakemake", text, re.M), path
        assert "allow_pickle=True" not in text, path
        assert "pickle.load" not in text, path
        for call in re.findall(r"torch\.load\((.*?)\)", text, re.S):
            assert "weights_only=True" in call, (path, call)


def test_profile_raises_checksum_limit():
    profile = (REPO / "profiles" / "default" / "config.yaml").read_text()
    assert re.search(r"^max-checksum-file-size:\s*2GB", profile, re.M)


def test_constraints_pin_cpu_torch():
    assert "torch==2.13.0" in (REPO / "constraints.txt").read_text().split()
