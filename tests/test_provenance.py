"""Code digests from import closures (vessel4d.provenance): what each rule's digest covers,
checked against the modules Python really loads."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from vessel4d.provenance import code_digest, import_closure, module_file

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "workflow" / "scripts"
SRC = REPO / "src" / "vessel4d"

# The stages that must never rerun because a figure changed (issue 16).
UPSTREAM_OF_FIGURES = ("synthesize", "calibrate", "segment", "prepare_views", "reconstruct",
                       "ingest", "import_trajectories", "oracle_trajectories", "cluster",
                       "build_graph", "curate", "suggest_curation", "track", "metrics")


def all_modules() -> list[str]:
    names = []
    for path in sorted(SRC.rglob("*.py")):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def rule_scripts() -> dict[str, str]:
    """{rule: script stem} parsed from rules/*.smk."""
    found = {}
    for smk in sorted((REPO / "rules").glob("*.smk")):
        for block in re.split(r"(?m)^rule ", smk.read_text())[1:]:
            name = block.split(":", 1)[0].strip()
            script = re.search(r'script:\s*"\.\./workflow/scripts/(\w+)\.py"', block)
            if script:
                found[name] = script.group(1)
    return found


def closure(script: str) -> set[str]:
    return set(import_closure(SCRIPTS / f"{script}.py"))


def plotting_modules() -> set[str]:
    """Every package module whose source imports matplotlib or vessel4d.plotting."""
    return {name for name in all_modules()
            if re.search(r"^\s*(import matplotlib|from matplotlib|from vessel4d.plotting|"
                         r"from vessel4d import .*plotting)", module_file(name).read_text(),
                         re.M)}


def test_every_rule_has_a_script_and_a_digest_of_it():
    rules = rule_scripts()
    assert len(rules) >= 25
    for smk in (REPO / "rules").glob("*.smk"):
        for block in re.split(r"(?m)^rule ", smk.read_text())[1:]:
            name = block.split(":", 1)[0].strip()
            if name in rules:
                assert f'code=script_code("{rules[name]}")' in block, name


def test_closure_follows_imports_inside_functions_and_package_inits():
    track = closure("track")
    # track_graph imports the coherence filter at module level; vessel4d.graph's
    # __init__ runs for any graph submodule.
    assert {"vessel4d.stages.track", "vessel4d.graph.coherence", "vessel4d.graph.tracking",
            "vessel4d.graph", "vessel4d", "vessel4d.runner"} <= track
    # Lazy package exports load nothing else.
    assert "vessel4d.graph.clustering" not in track
    # A lazy import inside a function counts: synthesize_trial imports the generator there.
    assert "vessel4d.synthetic.generate" in closure("synthesize")
    assert "vessel4d.reconstruct.raster_torch" in closure("reconstruct")
    assert "vessel4d.reconstruct.raster_gsplat" in closure("reconstruct")


def test_coherence_filter_is_in_track_and_in_no_upstream_stage():
    for rule in ("synthesize", "ingest", "calibrate", "segment", "prepare_views",
                 "reconstruct", "import_trajectories", "oracle_trajectories", "cluster",
                 "build_graph", "curate", "suggest_curation"):
        assert "vessel4d.graph.coherence" not in closure(rule_scripts()[rule]), rule
    assert "vessel4d.graph.coherence" in closure("track")


def test_no_stage_upstream_of_the_figures_imports_a_plotting_module():
    plotting = plotting_modules()
    assert {"vessel4d.plotting", "vessel4d.figures", "vessel4d.videos"} <= plotting
    scripts = rule_scripts()
    for rule in UPSTREAM_OF_FIGURES:
        leaked = closure(scripts[rule]) & plotting
        assert not leaked, (rule, sorted(leaked))
    assert "vessel4d.figures" in closure(scripts["validation_figures"])


def test_rasterizer_is_in_reconstruct_only():
    scripts = rule_scripts()
    for rule, script in scripts.items():
        if "vessel4d.reconstruct.raster" in closure(script):
            assert rule in ("reconstruct", "reconstruction_preview"), rule


def test_closure_contains_what_python_loads_for_every_module():
    """Importing any package module in a clean interpreter loads only modules of its
    derived closure (the package inits run, lazy exports stay unloaded)."""
    code = (
        "import importlib, json, sys\n"
        "names = json.loads(sys.argv[1])\n"
        "out = {}\n"
        "for name in names:\n"
        "    for loaded in [m for m in sys.modules if m.split('.')[0] == 'vessel4d']:\n"
        "        del sys.modules[loaded]\n"
        "    importlib.import_module(name)\n"
        "    out[name] = sorted(m for m in sys.modules if m.split('.')[0] == 'vessel4d')\n"
        "print(json.dumps(out))\n"
    )
    # Optional backends (viser, sam2) need not be installed for their importers to count.
    names = [n for n in all_modules() if not n.startswith("vessel4d.editor")]
    result = subprocess.run([sys.executable, "-c", code, json.dumps(names)],
                            capture_output=True, text=True, timeout=600, cwd=REPO)
    assert result.returncode == 0, result.stderr[-3000:]
    loaded = json.loads(result.stdout.splitlines()[-1])
    for name, modules in loaded.items():
        missing = set(modules) - set(import_closure(name))
        assert not missing, (name, sorted(missing))


def test_digest_changes_with_a_module_in_the_closure_only(tmp_path):
    """An edited copy of the package (first on PYTHONPATH) changes exactly the digests of
    the scripts whose closure contains the edited module."""
    import shutil

    src = tmp_path / "src"
    shutil.copytree(SRC.parent, src, ignore=shutil.ignore_patterns("*.egg-info",
                                                                   "__pycache__"))
    target = src / "vessel4d" / "graph" / "coherence.py"
    target.write_text(target.read_text() + "\n# an edit\n")
    scripts = sorted(rule_scripts().values())
    code = ("import json, sys\nfrom vessel4d.provenance import code_digest\n"
            f"print(json.dumps({{s: code_digest({str(SCRIPTS)!r} + '/' + s + '.py') "
            f"for s in {scripts!r}}}))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env={"PYTHONPATH": str(src), "PATH": ""}, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    edited = json.loads(result.stdout)
    changed = {s for s in scripts if edited[s] != code_digest(SCRIPTS / f"{s}.py")}
    assert changed == {s for s in scripts if "vessel4d.graph.coherence" in closure(s)}
    assert "track" in changed and "cluster" not in changed


def test_script_bytes_are_part_of_the_digest(tmp_path):
    a = tmp_path / "a.py"
    a.write_text("from vessel4d.stages.track import track_graph\n")
    b = tmp_path / "b.py"
    b.write_text("from vessel4d.stages.track import track_graph  # other text\n")
    assert import_closure(a) == import_closure(b)
    assert code_digest(a) != code_digest(b)
    assert len(code_digest(a)) == 16


def test_an_import_of_a_missing_package_module_is_an_error(tmp_path):
    script = tmp_path / "s.py"
    script.write_text("from vessel4d.graph import no_such_module_or_name\n"
                      "import vessel4d.not_a_module\n")
    with pytest.raises(ImportError, match="not_a_module"):
        import_closure(script)


def test_type_checking_imports_are_skipped(tmp_path):
    script = tmp_path / "s.py"
    script.write_text("from typing import TYPE_CHECKING\n"
                      "if TYPE_CHECKING:\n    from vessel4d import figures\n"
                      "from vessel4d import errors\n")
    assert import_closure(script) == ("vessel4d", "vessel4d.errors")


def check_audit(audit_file: Path) -> int:
    """Every stage run recorded in ``audit_file`` (VESSEL4D_IMPORT_AUDIT) loaded only
    modules of its rule's derived closure; returns the number of records. Used by the
    workflow tests, which run the real stages."""
    scripts = rule_scripts()
    records = [json.loads(line) for line in audit_file.read_text().splitlines()]
    for record in records:
        derived = closure(scripts[record["rule"]])
        missing = set(record["modules"]) - derived
        assert not missing, (record["rule"], sorted(missing))
    return len(records)
