"""Repository-level promises: README commands, CI script, dependency rules."""

from __future__ import annotations

import os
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


CORE_PACKAGES = ("graph", "validation")
CORE_MODULES = ("metrics", "geometry")


def _core_modules():
    names = [f"vessel4d.{m}" for m in CORE_MODULES]
    for package in CORE_PACKAGES:
        names += [f"vessel4d.{package}.{p.stem}" for p in
                  sorted((REPO / "src" / "vessel4d" / package).glob("*.py"))
                  if p.stem != "__init__"]
    return names


def test_analysis_core_imports_neither_torch_nor_files_libraries():
    """The math core (graph, metrics, validation) works on arrays: importing every module
    of it loads no torch, no file-format library and no Snakemake, and no module of it
    opens a file."""
    names = _core_modules()
    assert len(names) >= 12
    code = (f"import importlib, sys\nfor n in {names!r}: importlib.import_module(n)\n"
            "bad = [m for m in ('torch', 'cv2', 'h5py', 'snakemake', 'yaml', 'imageio') "
            "if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)
    for name in names:
        path = REPO / "src" / Path(*name.split(".")).with_suffix(".py")
        text = path.read_text()
        assert not re.search(r"\bopen\(|np\.(load|save)\w*\(|read_csv|to_csv|\.write_text",
                             text), path


def test_analysis_runs_without_torch_and_snakemake(tmp_path, tube_npy):
    """The core install (no `workflow`, no `reconstruct` extra): import -> analyze with the
    CLI while importing torch or snakemake fails."""
    blocker = tmp_path / "block" / "sitecustomize.py"
    blocker.parent.mkdir()
    blocker.write_text(
        "import importlib.abc, sys\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'snakemake'):\n"
        "            raise ImportError(f'{name} is blocked (core install)')\n"
        "sys.meta_path.insert(0, Block())\n")
    env = {**os.environ, "PYTHONPATH": str(blocker.parent)}
    run = lambda *args: subprocess.run([sys.executable, "-m", "vessel4d.cli", *args],  # noqa: E731
                                       capture_output=True, text=True, env=env, timeout=300)
    probe = subprocess.run([sys.executable, "-c", "import torch"], env=env,
                           capture_output=True, text=True)
    assert "blocked" in probe.stderr
    traj = tmp_path / "trajectories.h5"
    done = run("import", str(tube_npy), "--format", "npy-xyzrgb", "--fps", "20", "--out",
               str(traj))
    assert done.returncode == 0, done.stderr[-2000:]
    done = run("analyze", str(traj), "--rois", str(REPO / "resources" / "rois" / "tube.yaml"),
               "--out", str(tmp_path / "trial"))
    assert done.returncode == 0, done.stderr[-2000:]
    summary = (tmp_path / "trial" / "summary.csv").read_text()
    assert "whole_vessel" in summary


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


def test_the_installed_packages_are_the_declared_ones():
    """The environment the tests run in satisfies pyproject.toml and constraints.txt (a
    resolver that backtracked to an older Snakemake once failed every workflow test at
    parse time, far from the cause)."""
    from importlib.metadata import version

    import pytest

    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    from packaging.requirements import Requirement

    with open(REPO / "pyproject.toml", "rb") as fh:
        project = tomllib.load(fh)["project"]
    declared = [Requirement(r) for r in project["optional-dependencies"]["workflow"]]
    declared += [Requirement(line) for line in (REPO / "constraints.txt").read_text().splitlines()
                 if line.strip() and not line.startswith("#")]
    for requirement in declared:
        installed = version(requirement.name)
        assert requirement.specifier.contains(installed, prereleases=True), (
            f"{requirement.name} {installed} installed, {requirement} declared")


def test_csv_tables_are_written_through_io_only():
    """Every CSV goes through vessel4d.io.tables (atomic, LF, fixed float format)."""
    for path in (REPO / "src" / "vessel4d").rglob("*.py"):
        if "io" in path.relative_to(REPO / "src" / "vessel4d").parts[:1]:
            continue
        text = path.read_text()
        assert not re.search(r"\.to_csv\(|csv\.writer\(|csv\.DictWriter\(", text), path
