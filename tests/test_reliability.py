"""Bad input as a hostile user gives it: one clear line, a non-zero exit, nothing left.

Every case runs the real command line in a fresh folder and records what the user sees
(the last line on stderr, the folder's path replaced by ``<tmp>``), the exit status,
whether a traceback was printed and which files the command left. The table of
``docs/reliability.md`` is this test's output: the test fails when the page differs from
what the cases do now; ``VESSEL4D_WRITE_DOCS=1 pytest tests/test_reliability.py``
rewrites it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "reliability.md"
_BEGIN, _END = "<!-- BEGIN GENERATED: tests/test_reliability.py -->\n", "<!-- END GENERATED -->"
_STAMP = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ (ERROR|WARNING|INFO) vessel4d: ")


@dataclass(frozen=True)
class Case:
    """One bad input: ``setup(folder)`` writes the inputs and returns the command's
    arguments (after ``vessel4d``); ``expect`` must be in the last stderr line."""

    name: str
    setup: Callable[[Path], list[str]]
    expect: str
    exit_code: int = 1
    #: Complete artifacts of the stages before the failing one, which may stay (never a
    #: temporary file, never an output of the stage that failed).
    may_leave: tuple[str, ...] = ()


def _example(folder: Path, *, frames: int = 4) -> Path:
    npy = folder / "tube.npy"
    _run(["example-tube", "--frames", str(frames), "--out", str(npy)], folder)
    return npy


def _trajectories(folder: Path, change: Callable[[dict], None], *, name="traj.h5") -> Path:
    """A valid trajectories artifact of the example, then ``change(data)`` applied."""
    from vessel4d.io import write_artifact
    from vessel4d.io.importers import import_npy_xyzrgb

    data = import_npy_xyzrgb(_example(folder), fps=10.0)
    change(data)
    path = folder / name
    write_artifact(path, "trajectories", data, attrs={"source_format": "npy-xyzrgb"})
    (folder / "tube.npy").unlink()
    return path


def _rois(folder: Path, text: str = "rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: 6}\n"
          ) -> Path:
    path = folder / "rois.yaml"
    path.write_text(text)
    return path


def _import(path: Path) -> list[str]:
    return ["import", str(path), "--format", "trajectories-h5", "--out",
            str(path.parent / "out" / "trajectories.h5")]


def _nan_with(valid: bool):
    def change(data):
        data["positions"][2, 7] = np.nan
        if valid:
            data["valid"] = np.ones(data["positions"].shape[:2], bool)
            data["valid"][2, 7] = False
    return change


def _analyze(folder: Path, rois: str | None = None, curation: str | None = None,
             change=lambda data: None) -> list[str]:
    traj = _trajectories(folder, change)
    args = ["analyze", str(traj), "--rois", str(_rois(folder, *(() if rois is None else (rois,)))),
            "--out", str(folder / "out")]
    if curation is not None:
        (folder / "curation.yaml").write_text(curation)
        args += ["--curation", str(folder / "curation.yaml")]
    return args


def _bad_out(folder: Path, kind: str) -> list[str]:
    if kind == "folder":
        (folder / "adir").mkdir()
        out = folder / "adir"
    else:
        (folder / "afile").write_text("")
        out = folder / "afile" / "t.h5"
    return ["import", str(_example(folder)), "--format", "npy-xyzrgb", "--fps", "10",
            "--out", str(out)]


def _npy(folder: Path, change) -> list[str]:
    npy = _example(folder)
    array = np.load(npy)
    change(array)
    np.save(npy, array)
    return ["import", str(npy), "--format", "npy-xyzrgb", "--fps", "10", "--out",
            str(folder / "out" / "trajectories.h5")]


def _truncated(folder: Path) -> list[str]:
    traj = _trajectories(folder, lambda data: None)
    data = traj.read_bytes()
    traj.write_bytes(data[: len(data) // 2])
    return _analyze_file(folder, traj)


def _analyze_file(folder: Path, path: Path) -> list[str]:
    return ["analyze", str(path), "--rois", str(_rois(folder)), "--out", str(folder / "out")]


def _text_file(folder: Path, name: str) -> Path:
    (folder / name).write_text("hello")
    return folder / name


_SYNTHETIC_LOCK = threading.Lock()


def _synthetic(folder: Path, part: str) -> Path:
    """A copy of ``part`` (``recording`` or ``calibration``) of a small synthetic trial,
    synthesized once per session beside the case folders."""
    cache = folder.parent / "_synthetic"
    with _SYNTHETIC_LOCK:
        if not cache.is_dir():
            done = _run(["synthesize", "--condition", "pull", "--frames", "3", "--scale",
                         "0.25", "--lead-in-frames", "0", "--calibration-scale", "0.25",
                         "--out", str(cache)], folder.parent)
            assert done.returncode == 0, done.stderr[-2000:]
    shutil.copytree(cache / part, folder / part)
    return folder / part


def _recording_without(folder: Path, camera: str) -> list[str]:
    recording = _synthetic(folder, "recording")
    shutil.rmtree(recording / camera)
    return ["ingest", str(recording), "--out", str(folder / "frames.h5")]


def _recording_with_a_broken_frame(folder: Path) -> list[str]:
    recording = _synthetic(folder, "recording")
    (recording / "cam3" / "000001.png").write_text("not an image")
    return ["ingest", str(recording), "--out", str(folder / "frames.h5")]


def _calibration_without(folder: Path, camera: str) -> list[str]:
    stills = _synthetic(folder, "calibration")
    (stills / f"{camera}.png").unlink()
    return ["calibrate", "--folder", str(stills), "--out", str(folder / "calibration.h5")]


def _flat(data):
    data["positions"][..., 2] = 0.0


CASES = (
    Case("trajectories-h5, colours in 0-255",
         lambda f: _import(_trajectories(f, lambda d: d.update(colors=d["colors"] * 255))),
         "colors has values outside [0, 1]"),
    Case("trajectories-h5, every time_s 0",
         lambda f: _import(_trajectories(f, lambda d: d.update(time_s=np.zeros_like(d["time_s"])))),
         "time_s must be strictly increasing"),
    Case("trajectories-h5, NaN position not marked missing",
         lambda f: _import(_trajectories(f, _nan_with(valid=False))),
         "dataset positions is NaN or inf at frame 2, point 7"),
    Case("trajectories-h5, NaN position marked valid = False (accepted: missing)",
         lambda f: _import(_trajectories(f, _nan_with(valid=True))), "", exit_code=0),
    Case("npy-xyzrgb, colours in 0-255",
         lambda f: _npy(f, lambda a: a.__setitem__((..., slice(3, 6)), a[..., 3:] * 255)),
         "RGB values outside [0, 1]"),
    Case("npy-xyzrgb, a NaN coordinate",
         lambda f: _npy(f, lambda a: a.__setitem__((1, 5, 0), np.nan)),
         "NaN or inf at frame 1, primitive 5, column 0"),
    Case("import of a file that is not there",
         lambda f: ["import", str(f / "absent.npy"), "--format", "npy-xyzrgb", "--fps", "10",
                    "--out", str(f / "out.h5")], "file not found"),
    Case("analyze a truncated trajectories.h5", _truncated, "traj.h5"),
    Case("analyze a file that is not HDF5", lambda f: _analyze_file(f, _text_file(f, "notes.h5")),
         "notes.h5"),
    Case("ingest a recording with a camera's folder missing",
         lambda f: _recording_without(f, "cam9"), "cam9: image folder not found"),
    Case("ingest a recording with an unreadable frame",
         _recording_with_a_broken_frame, "cam3/000001.png: cannot read image"),
    Case("calibrate a folder with a camera's still missing",
         lambda f: _calibration_without(f, "cam4"), "lists ['cam4'], which have no image"),
    Case("import --out is an existing folder", lambda f: _bad_out(f, "folder"),
         "a folder is where the output file should go"),
    Case("import --out lies under a file", lambda f: _bad_out(f, "under a file"),
         "a file is in the way of a folder"),
    Case("analyze, ROI file with a misspelt key",
         lambda f: _analyze(f, rois="rois:\n  - {name: A, centre_mm: [0, 0, 0], radius_mm: 6}\n"),
         "unknown keys ['centre_mm']"),
    Case("analyze, ROI radius_mm: true",
         lambda f: _analyze(f, rois="rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: true}\n"),
         "radius_mm must be a positive finite number"),
    Case("analyze, ROI radius_mm: .inf",
         lambda f: _analyze(f, rois="rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: .inf}\n"),
         "radius_mm must be a positive finite number"),
    Case("analyze, ROI of hand-picked vertices off the graph (known only once the graph is)",
         lambda f: _analyze(f, rois="rois:\n  - {name: B, vertices_mm: [[0, 40, 0]]}\n"),
         "mm from the nearest graph vertex",
         may_leave=("out/clusters.h5", "out/graph.h5", "out/graph_curated.h5", "out/tracks.h5")),
    Case("analyze, curation file with a misspelt key (checked before the first stage)",
         lambda f: _analyze(f, curation="remove_cluster: [[0, 0, 0]]\n"), "curation.yaml"),
    Case("analyze, flat geometry (every z = 0)",
         lambda f: _analyze(f, change=_flat), "give no graph: 3D Delaunay failed",
         may_leave=("out/clusters.h5",)),
)


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    return subprocess.run([sys.executable, "-m", "vessel4d.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True)


def _left(folder: Path, before: set[str]) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                  if p.is_file() and p.relative_to(folder).as_posix() not in before)


def _outcome(case: Case, root: Path) -> dict:
    folder = root / re.sub(r"\W+", "_", case.name).strip("_")
    folder.mkdir()
    args = case.setup(folder)
    before = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
    done = _run(args, folder)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    seen = _STAMP.sub("", lines[-1]) if lines and done.returncode else "(accepted)"
    seen = seen.replace(str(folder.resolve()), "<tmp>").replace(str(folder), "<tmp>")
    command = " ".join(a.replace(str(folder.resolve()), "<tmp>").replace(str(folder), "<tmp>")
                       for a in args[:1] + [a for a in args[1:] if a.startswith("-")])
    return {"case": case, "rc": done.returncode, "seen": seen,
            "traceback": "Traceback" in done.stderr, "left": _left(folder, before),
            "stderr": done.stderr, "command": command}


def _table(outcomes) -> str:
    rows = ["| case | command | exit | what the user sees (last line) | traceback | left on disk |",
            "|---|---|---|---|---|---|"]
    for o in outcomes:
        seen = o["seen"].replace("|", "\\|")
        left = ", ".join(f"`{f}`" for f in o["left"]) if o["left"] else "nothing"
        if o["left"] and o["rc"]:
            left += " (complete artifacts of the stages before)"
        rows.append(f"| {o['case'].name} | `vessel4d {o['command']}` | {o['rc']} | {seen} | "
                    f"{'yes' if o['traceback'] else 'no'} | {left} |")
    return "\n".join(rows) + "\n"


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    root = tmp_path_factory.mktemp("reliability")
    with ThreadPoolExecutor(max_workers=2) as pool:
        return list(pool.map(lambda case: _outcome(case, root), CASES))


def test_every_bad_input_is_one_clear_line_and_leaves_nothing(outcomes):
    for o in outcomes:
        case = o["case"]
        assert o["rc"] == case.exit_code, (case.name, o["stderr"][-2000:])
        assert not o["traceback"], (case.name, o["stderr"][-2000:])
        assert case.expect in o["seen"], (case.name, o["seen"])
        if case.exit_code:
            assert set(o["left"]) <= set(case.may_leave), (case.name, o["left"])


def test_docs_reliability_table_is_what_the_cases_do(outcomes):
    table = _table(outcomes)
    text = DOC.read_text(encoding="utf-8")
    start, end = text.index(_BEGIN) + len(_BEGIN), text.index(_END)
    if os.environ.get("VESSEL4D_WRITE_DOCS") == "1":
        DOC.write_text(text[:start] + table + text[end:], encoding="utf-8")
        text = DOC.read_text(encoding="utf-8")
    assert text[start:text.index(_END)] == table, (
        "docs/reliability.md is stale: VESSEL4D_WRITE_DOCS=1 pytest tests/test_reliability.py")
