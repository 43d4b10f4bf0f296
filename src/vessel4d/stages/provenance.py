"""Where and with what code a study's results were made (``results/provenance.json``).

The documented numbers (README, docs/) are generated from ``results/`` by
``vessel4d docs`` (:mod:`vessel4d.docs`), which copies this record next to every table
it writes: the commit and machine the results were measured on, and the code digest
(:func:`vessel4d.provenance.code_digest`) of every workflow script. The rule takes the
digests as params, so editing any code a job runs reruns this rule too and the record
always describes the code that made the results. ``tests/test_docs.py`` compares the
digests in the docs with today's code: a table older than its code fails the suite.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
from collections.abc import Mapping
from pathlib import Path

from vessel4d.io.artifact import atomic_path

FORMAT = "vessel4d-provenance 1"


def _git(repository: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(repository), *args], capture_output=True,
                              text=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip()


def _memory_gib() -> float | None:
    try:
        return round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        return None


def machine() -> dict:
    """The machine a run is on: OS, architecture, CPU model, core count, memory (GiB)."""
    cpu = platform.processor() or None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"system": f"{platform.system()} {platform.release()}", "architecture": platform.machine(),
            "cpu": cpu, "cpus": os.cpu_count(), "memory_gib": _memory_gib(),
            "python": platform.python_version()}


def write_provenance(path: str | os.PathLike, *, code: Mapping[str, str], repository: str | os.PathLike,
                     study: str) -> dict:
    """Write the provenance record of a finished study.

    Parameters
    ----------
    path : path-like
        JSON to write (atomically).
    code : mapping of str to str, keyword-only
        Workflow script name -> code digest of its import closure.
    repository : path-like, keyword-only
        The workflow's directory (its git commit is recorded; ``null`` outside git).
    study : str, keyword-only
        The study's results folder, for the reader.

    Returns
    -------
    record : dict
    """
    repository = Path(repository)
    status = _git(repository, "status", "--porcelain", "--untracked-files=no")
    record = {
        "format": FORMAT,
        "commit": _git(repository, "rev-parse", "HEAD"),
        "modified_files": None if status is None else bool(status),
        "study": study,
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": machine(),
        "code": dict(sorted(code.items())),
    }
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")
    return record
