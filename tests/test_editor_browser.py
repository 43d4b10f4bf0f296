"""The editors end to end in a real browser (headless Chromium through Playwright).

A tiny workflow checkout runs the tube example to graph.h5 and metrics.h5; the
curation editor is driven through the page (a click on the pixel where a chosen
cluster projects, a Shift+drag box, Delete, Undo/Redo, Reject all, Save), the
written curation file is compared with the clusters selected, and the workflow's
next run drops exactly those clusters. The ROI editor places an ROI by a click and
edits it through the panel. With VESSEL4D_EDITOR_SCREENSHOTS=DIR the screenshots of
docs/editor.md are written to DIR (``docs/images`` from the repository root).
"""

from __future__ import annotations

import os
import re
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import copy_workflow, run_snakemake

pytestmark = pytest.mark.workflow

CHROMIUM = Path("/usr/bin/chromium")
LAUNCH_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update",
               "--disable-sync"]
VIEWPORT = {"width": 1400, "height": 900}
SHEET = ("trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration\n"
         "tube_pull\tpull\tresults/examples/tube_pull_2mm.npy\tnpy-xyzrgb\t1.0\t20\t"
         "resources/rois/tube.yaml\t\n")
TRIAL = "tube_pull"
SCREENSHOTS = os.environ.get("VESSEL4D_EDITOR_SCREENSHOTS")
SCREENSHOT_CAMERA = ((-12.0, -27.0, 8.0), (-1.5, 0.0, 0.0), (0.0, 0.0, 1.0))


def _browser_or_skip():
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not found (Debian: apt-get install chromium; Playwright's own "
                    "browser download is not used)")
    pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")
    pytest.importorskip("viser", reason="viser is not installed (pip install 'vessel4d[editor]')")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A workflow checkout with graph.h5, metrics.h5 and a known suggestion file."""
    _browser_or_skip()
    wd = copy_workflow(tmp_path_factory.mktemp("editor") / "wf")
    # The sheet's curation cell is empty, so the workflow (and the editor) use
    # resources/curation/tube_pull.yaml, which must not exist before the editor writes it.
    (wd / "resources" / "curation" / f"{TRIAL}.yaml").unlink(missing_ok=True)
    (wd / "config" / "tiny.tsv").write_text(SHEET)
    config = (wd / "config" / "config.yaml").read_text()
    assert "trials: config/trials.tsv" in config
    (wd / "config" / "tiny.yaml").write_text(
        config.replace("trials: config/trials.tsv", "trials: config/tiny.tsv"))
    result = run_snakemake(wd, f"results/trials/{TRIAL}/metrics.h5", "--configfile",
                           "config/tiny.yaml")
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    from vessel4d.editor.trial_data import load_graph
    from vessel4d.graph import Curation
    from vessel4d.io.regions import write_curation

    graph = load_graph(wd / "results" / "trials" / TRIAL / "graph.h5")
    # Known suggestions (whatever the workflow's own suggestion rule wrote): two clusters
    # near the middle of the tube and the longest edge near x = 5 mm on the wall facing
    # the camera (-y); the test rejects them.
    middle = np.argsort(np.abs(graph.positions[:, 0]))[:2]
    ends = graph.positions[graph.edges]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    mid = ends.mean(axis=1)
    length[(np.abs(mid[:, 0] - 5.0) > 2.0) | (mid[:, 1] > -1.0)] = 0.0
    edge = int(np.argmax(length))
    write_curation(wd / "results" / "trials" / TRIAL / "curation_suggested.yaml",
                   Curation(remove_clusters=graph.positions[middle],
                            remove_edges=graph.positions[graph.edges[[edge]]]))
    return wd, graph


@pytest.fixture(scope="module")
def browser(study):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                     args=LAUNCH_ARGS)
        yield chromium
        chromium.close()


def _until(predicate, what: str, timeout_s: float = 30.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def _open_page(browser, editor):
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(editor.url)
    page.get_by_role("button", name="Save").wait_for(timeout=60_000)
    client = _until(lambda: next(iter(editor.server.get_clients().values()), None),
                    "the page to connect")
    close = page.locator(".mantine-Notification-closeButton")   # "software WebGL" notice
    if close.count():
        close.first.click()
    return page, client


def _set_camera(client, position, look_at, up=(0.0, 0.0, 1.0)):
    """Move the browser's camera from the server and wait until the page reports it."""
    seen = threading.Event()
    client.camera.on_update(lambda camera: seen.set() if (
        np.allclose(camera.position, position, atol=1e-4)
        and np.allclose(camera.look_at, look_at, atol=1e-4)) else None)
    # viser moves look_at along with position, so position goes first.
    client.camera.position = position
    client.camera.look_at = look_at
    client.camera.up_direction = up
    assert seen.wait(20), "the page did not report the new camera"
    time.sleep(0.3)
    return client.camera.fov, client.camera.aspect


def _screen(points, position, look_at, up, fov, aspect):
    """Normalised (u, v) and depth of points for a look-at pinhole (x right, y down)."""
    forward = np.subtract(look_at, position)
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rel = points - np.asarray(position)
    depth = rel @ forward
    half = np.tan(fov / 2)
    u = 0.5 + (rel @ right) / (2 * depth * half * aspect)
    v = 0.5 + (rel @ down) / (2 * depth * half)
    return np.stack([u, v], axis=1), depth


def _canvas(page):
    return page.locator("canvas").first.bounding_box()


def _pixel(box, uv):
    # viser maps pixel x to (x + 0.5) / width.
    return box["x"] + uv[0] * box["width"] - 0.5, box["y"] + uv[1] * box["height"] - 0.5


def _isolated_vertex(points, position, uv, depth, *, clearance_mm, avoid):
    """A vertex well inside the view whose camera ray passes no vertex IN FRONT of it
    closely (the editor picks the front-most cluster within the pick radius)."""
    best, best_gap = None, 0.0
    for k in np.flatnonzero((uv[:, 0] > 0.15) & (uv[:, 0] < 0.85) & (uv[:, 1] > 0.2)
                            & (uv[:, 1] < 0.8) & (depth > 0)):
        if k in avoid:
            continue
        d = (points[k] - position) / np.linalg.norm(points[k] - position)
        rel = points - position
        along = rel @ d
        gap = np.linalg.norm(rel - np.outer(along, d), axis=1)
        gap[along >= along[k]] = np.inf              # k itself and everything behind it
        if gap.min() > best_gap:
            best, best_gap = int(k), float(gap.min())
    assert best is not None and best_gap > clearance_mm, best_gap
    return best


def _save_screenshot(page, name: str, tmp_path: Path) -> Path:
    path = tmp_path / name
    page.screenshot(path=str(path))
    assert 10_000 < path.stat().st_size < 500_000
    if SCREENSHOTS:
        Path(SCREENSHOTS).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(SCREENSHOTS) / name)
    return path


def test_curate_in_the_browser_and_the_workflow_uses_the_file(study, browser, tmp_path, capsys):
    from vessel4d.editor.curate_ui import open_curation_editor
    from vessel4d.io import open_artifact
    from vessel4d.io.regions import read_curation

    wd, graph = study
    points = graph.positions
    editor = open_curation_editor(TRIAL, workdir=wd, configfile="config/tiny.yaml",
                                  port=0)
    try:
        assert editor.values is not None                     # metrics.h5 was found
        suggested = set(np.flatnonzero(editor.model.suggested_vertex_mask()).tolist())
        assert len(suggested) == 2 and editor.model.suggested_edge_mask().sum() == 1
        page, client = _open_page(browser, editor)
        position, look_at, up = (0.0, -26.0, 10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)
        fov, aspect = _set_camera(client, position, look_at, up)
        box = _canvas(page)
        assert aspect == pytest.approx(box["width"] / box["height"], rel=1e-3)
        uv, depth = _screen(points, position, look_at, up, fov, aspect)

        # 1. Click the pixel of one cluster.
        clicked = _isolated_vertex(points, np.asarray(position), uv, depth,
                                   clearance_mm=2 * float(editor.pick_radius.value),
                                   avoid=suggested)
        page.mouse.click(*_pixel(box, uv[clicked]))
        _until(lambda: editor.model.selected_vertices == {clicked}, "the click selection")

        # 2. Shift+drag a box around the +x end of the tube, edges clear of any cluster.
        end = np.flatnonzero(points[:, 0] > 14.0)
        px = uv[:, 0] * box["width"]
        lo = px[end].min() - 2
        gaps = [x for x in np.arange(lo - 25, lo, 0.5) if np.abs(px - x).min() > 3]
        left = max(gaps)
        right = px[end].max() + 20
        top = uv[end, 1].min() * box["height"] - 20
        bottom = uv[end, 1].max() * box["height"] + 20
        start = (box["x"] + left, box["y"] + top)
        stop = (box["x"] + right, box["y"] + bottom)
        u0, v0 = (left + 0.5) / box["width"], (top + 0.5) / box["height"]
        u1, v1 = (right + 0.5) / box["width"], (bottom + 0.5) / box["height"]
        in_box = set(np.flatnonzero((uv[:, 0] >= u0) & (uv[:, 0] <= u1) & (uv[:, 1] >= v0)
                                    & (uv[:, 1] <= v1) & (depth > 0)).tolist())
        assert set(end.tolist()) <= in_box and clicked not in in_box
        page.keyboard.down("Shift")
        page.mouse.move(*start)
        page.mouse.down()
        page.mouse.move(*stop, steps=10)
        page.mouse.up()
        page.keyboard.up("Shift")
        expected = {clicked} | in_box
        _until(lambda: editor.model.selected_vertices == expected, "the box selection")

        with editor.lock:
            editor.colour_by.value = "displacement"
            editor.frame.value = editor.values.n_frames - 1
            editor.redraw()
        _set_camera(client, *SCREENSHOT_CAMERA)      # closer, from above: for the docs
        time.sleep(1.5)
        _save_screenshot(page, "editor_curate.png", tmp_path)

        # 3. Delete, undo, redo, reject the suggestions and save, all through the panel.
        page.get_by_role("button", name="Delete selected").click()
        _until(lambda: editor.model.state.removed_vertices == expected, "the deletion")
        page.get_by_role("button", name="Undo").click()
        _until(lambda: not editor.model.state.removed_vertices, "undo")
        page.get_by_role("button", name="Redo").click()
        _until(lambda: editor.model.state.removed_vertices == expected, "redo")
        page.get_by_role("button", name="Reject all").click()
        _until(lambda: not editor.model.has_pending, "rejecting the suggestions")
        page.get_by_role("button", name="Save").click()
        target = wd / "resources" / "curation" / f"{TRIAL}.yaml"
        _until(target.is_file, "the curation file")
        result = _until(lambda: editor.wait_for_dry_run(1.0), "the dry run", timeout_s=240)
        _until(lambda: "Next snakemake run will execute" in page.inner_text("body")
               and re.search(r"^curate\s+1$", page.inner_text("body"), re.M),
               "the dry run's job table in the panel")
        page.close()
    finally:
        editor.stop()

    assert result.ok, result.text
    assert "curate" in result.rules and "track" in result.rules
    printed = capsys.readouterr().out
    assert f"wrote {target}" in printed and "Next snakemake run:" in printed
    assert "curate" in printed.split("Next snakemake run:")[1]

    curation = read_curation(target)
    written = {tuple(p) for p in np.round(curation.remove_clusters, 4).tolist()}
    assert written == {tuple(p) for p in np.round(points[sorted(expected)], 4).tolist()}
    assert len(curation.remove_edges) == 0 and curation.crop_box is None
    assert len(curation.crop_planes) == 0

    rerun = run_snakemake(wd, f"results/trials/{TRIAL}/graph_curated.h5", "--configfile",
                          "config/tiny.yaml")
    assert rerun.returncode == 0, (rerun.stdout + rerun.stderr)[-4000:]
    assert "rule curate" in rerun.stdout + rerun.stderr
    with open_artifact(wd / "results" / "trials" / TRIAL / "graph_curated.h5", "graph") as art:
        curated = art["rest_positions"][()]
        assert bool(art.attrs["curated"])
    kept = [k for k in range(len(points)) if k not in expected]
    np.testing.assert_array_equal(curated, points[kept])


def test_rois_in_the_browser(study, browser, tmp_path):
    from vessel4d.editor.rois_ui import open_roi_editor
    from vessel4d.io.regions import read_rois

    wd, graph = study
    points = graph.positions
    target = wd / "resources" / "rois" / "tube.yaml"       # the sheet's ROI file
    before = read_rois(target)
    editor = open_roi_editor(TRIAL, workdir=wd, configfile="config/tiny.yaml",
                             port=0)
    try:
        assert editor.rois_path == editor.target_path == target
        assert list(editor.model.rois) == before
        page, client = _open_page(browser, editor)
        position, look_at, up = (0.0, -26.0, 10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)
        fov, aspect = _set_camera(client, position, look_at, up)
        box = _canvas(page)
        uv, depth = _screen(points, position, look_at, up, fov, aspect)
        near_roi = {k for k, p in enumerate(points) for roi in before
                    if np.linalg.norm(p - roi.center_mm) < roi.radius_mm + 2.0}
        chosen = _isolated_vertex(points, np.asarray(position), uv, depth,
                                  clearance_mm=editor.spacing_mm, avoid=near_roi)
        page.mouse.click(*_pixel(box, uv[chosen]))
        _until(lambda: len(editor.model.rois) == len(before) + 1, "the new ROI")
        new = editor.model.rois[-1]
        assert new.center_mm == tuple(points[chosen]) and new.name == "R4"

        # viser's text input is not tied to its label by id: find it in the label's row.
        page.locator("label", has_text=re.compile("^Name$")).locator(
            "xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input").fill("M2")
        page.get_by_label("Radius (mm)", exact=True).fill("2.5")
        _until(lambda: editor.name.value == "M2" and editor.radius.value == 2.5,
               "the typed fields")
        page.get_by_role("button", name="Apply changes").click()
        _until(lambda: editor.model.rois[-1].name == "M2", "applying the fields")

        # Shift+click the centre of R1 (at the origin) selects it.
        origin_uv, _ = _screen(np.zeros((1, 3)), position, look_at, up, fov, aspect)
        page.keyboard.down("Shift")
        page.mouse.click(*_pixel(box, origin_uv[0]))
        page.keyboard.up("Shift")
        _until(lambda: editor.model.selected == 0, "selecting R1")
        with editor.lock:
            editor.colour_by.value = "|stress|"
            editor.frame.value = editor.values.n_frames - 1
            editor.redraw()
        _set_camera(client, *SCREENSHOT_CAMERA)
        time.sleep(1.5)
        _save_screenshot(page, "editor_rois.png", tmp_path)
        page.get_by_role("button", name="Save").click()
        result = _until(lambda: editor.wait_for_dry_run(1.0), "the dry run", timeout_s=240)
        page.close()
    finally:
        editor.stop()
    assert result.ok and "metrics" in result.rules, result.text
    rois = read_rois(target)
    assert rois[:3] == before
    assert rois[3].name == "M2" and rois[3].radius_mm == 2.5
    np.testing.assert_allclose(rois[3].center_mm, points[chosen], atol=1e-4)
