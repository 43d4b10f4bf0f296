"""What the next ``snakemake`` run will re-execute after a save (a dry run, never a run)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class DryRun:
    """Outcome of ``snakemake -n``.

    Attributes
    ----------
    ok : bool
        Snakemake ran and built its plan.
    text : str
        The job table and the reasons (``ok``), or why it could not tell.
    rules : tuple of str
        Rule names of the job table (empty when nothing is to be done or not ``ok``).
    """

    ok: bool
    text: str
    rules: tuple = ()


def command(configfile: str | os.PathLike) -> list[str]:
    """``python -m snakemake -n --quiet rules --configfile CONFIG`` (Snakemake 9 flags:
    ``--quiet rules`` drops the per-job blocks and keeps the job table and reasons)."""
    return [sys.executable, "-m", "snakemake", "-n", "--quiet", "rules",
            "--configfile", str(configfile)]


def _job_table(output: str) -> tuple[str, tuple]:
    """The first 'Job stats' table and the 'Reasons' block of a dry run's output."""
    lines = output.splitlines()
    if not any(line.startswith("Job stats") for line in lines):
        return "", ()
    start = next(k for k, line in enumerate(lines) if line.startswith("Job stats"))
    table, rules = [], []
    for line in lines[start:]:
        if not line.strip():
            break
        table.append(line)
        parts = line.split()
        if len(parts) == 2 and parts[1].isdigit() and parts[0] not in ("total", "job"):
            rules.append(parts[0])
    reasons = []
    if any(line.startswith("Reasons:") for line in lines):
        at = next(k for k, line in enumerate(lines) if line.startswith("Reasons:"))
        for line in lines[at:]:
            if line.startswith("This was a dry-run"):
                break
            reasons.append(line)
    return "\n".join(table + [""] + reasons).rstrip(), tuple(rules)


def dry_run(workdir: str | os.PathLike, configfile: str | os.PathLike, *,
            timeout_s: float = 180.0) -> DryRun:
    """Ask Snakemake which jobs its next run in ``workdir`` would execute.

    Never raises for a Snakemake problem: a missing Snakemake, a timeout or a failed
    dry run come back as ``ok=False`` with a message, so a save never fails on it.
    """
    cmd = command(configfile)
    shown = "snakemake -n --quiet rules --configfile " + str(configfile)
    if importlib.util.find_spec("snakemake") is None:
        # Snakemake is the optional `workflow` extra: without it there is nothing to ask.
        return DryRun(False, "Snakemake is not installed here (pip install -e \".[workflow]\"),"
                             " so the jobs of the next run cannot be listed")
    try:
        done = subprocess.run(cmd, cwd=Path(workdir), capture_output=True, text=True,
                              timeout=timeout_s)
    except (OSError, subprocess.SubprocessError) as exc:
        return DryRun(False, f"could not run `{shown}` in {workdir}: {exc}")
    output = done.stdout + "\n" + done.stderr
    if done.returncode != 0:
        tail = "\n".join(output.strip().splitlines()[-15:])
        return DryRun(False, f"`{shown}` failed (exit {done.returncode}) in {workdir}:\n{tail}")
    table, rules = _job_table(output)
    if not table:
        return DryRun(True, "Nothing to be done: the results are up to date.")
    return DryRun(True, table, rules)
