"""The command-line interface drives the same stages."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd

from vessel4d.io import read_artifact


def _cli(*args, check=True):
    return subprocess.run([sys.executable, "-m", "vessel4d.cli", *args], capture_output=True,
                          text=True, check=check)


def test_example_import_analyze_inspect(tmp_path):
    npy = tmp_path / "tube.npy"
    _cli("example-tube", "--condition", "bulk", "--magnitude-mm", "5", "--frames", "4",
         "--out", str(npy))
    assert np.load(npy).shape[:1] == (4,)
    traj = tmp_path / "trial" / "trajectories.h5"
    _cli("import", str(npy), "--format", "npy-xyzrgb", "--fps", "10", "--mm-per-unit", "2",
         "--out", str(traj))
    np.testing.assert_allclose(read_artifact(traj, "trajectories")["time_s"], [0, 0.1, 0.2, 0.3])
    rois = tmp_path / "rois.yaml"
    rois.write_text("rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: 6}\n")
    _cli("analyze", str(traj), "--rois", str(rois), "--out", str(tmp_path / "trial"))
    summary = pd.read_csv(tmp_path / "trial" / "summary.csv").set_index("roi")
    # 5 mm of translation in source units, 2 mm per unit
    assert abs(summary.loc["A", "max_median_displacement_mm"] - 10.0) < 0.05
    shown = _cli("inspect", str(tmp_path / "trial" / "metrics.h5")).stdout
    assert "metrics 2.0.0" in shown and "scf/edge_stress_mpa" in shown and "[MPa]" in shown
    # Every analysis setting is a flag (from the settings dataclasses), recorded in the
    # artifacts like the workflow's config values.
    assert read_artifact(tmp_path / "trial" / "tracks.h5", "tracks").params["alpha"] == 0.1
    _cli("analyze", str(traj), "--rois", str(rois), "--out", str(tmp_path / "tuned"),
         "--alpha", "0.3", "--no-robust", "--gamma", "0.5", "--youngs-modulus-mpa", "2.3")
    tracks = read_artifact(tmp_path / "tuned" / "tracks.h5", "tracks").params
    assert tracks["alpha"] == 0.3 and tracks["robust"] is False
    assert read_artifact(tmp_path / "tuned" / "graph.h5", "graph").params["gamma"] == 0.5
    metrics = read_artifact(tmp_path / "tuned" / "metrics.h5", "metrics").params
    assert metrics["youngs_modulus_mpa"] == 2.3


def test_bad_input_is_one_message_and_exit_1(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((1, 10, 6)))
    result = _cli("import", str(bad), "--format", "npy-xyzrgb", "--fps", "10",
                  "--out", str(tmp_path / "t.h5"), check=False)
    assert result.returncode == 1
    assert "bad.npy" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "t.h5").exists()


def test_synthesize_writes_a_trial(tmp_path):
    out = tmp_path / "synth"
    _cli("synthesize", "--condition", "bench-cervical", "--frames", "2", "--scale", "0.1",
         "--layout", "composite", "--calibration-scale", "0.1", "--out", str(out))
    gt = read_artifact(out / "gt.h5", "synthetic-gt")
    assert gt.attrs["condition"] == "bench-cervical" and gt.attrs["magnitude_mm"] == 4.0
    assert gt.attrs["variant"] == "benchtop"
    assert (out / "recording" / "composite.mkv").is_file()
    for name in ("preview_views.png", "preview_deformation.png"):
        assert (out / name).is_file()


def test_front_commands_from_renders_to_views(tmp_path):
    """synthesize -> calibrate -> ingest -> segment -> views through the CLI."""
    synth = tmp_path / "synth"
    _cli("synthesize", "--condition", "pull", "--frames", "3", "--scale", "0.2",
         "--lead-in-frames", "8", "--calibration-scale", "0.5", "--out", str(synth))
    gt = read_artifact(synth / "gt.h5", "synthetic-gt")
    calib = tmp_path / "calibration.h5"
    _cli("calibrate", "--folder", str(synth / "calibration"), "--board", "7x5",
         "--square-mm", "7.74375", "--marker", "blue", "--report-dir", str(tmp_path / "report"),
         "--out", str(calib))
    cameras = read_artifact(calib, "calibration")
    assert list(cameras["order_source"]) == ["marker"] * 9
    centres = -np.einsum("cji,cj->ci", cameras["R_cam_world"], cameras["t_cam_world"])
    true = -np.einsum("cji,cj->ci", gt["cameras/R_cam_world"], gt["cameras/t_cam_world"])
    assert np.abs(centres - true).max() < 1.0           # 680 px stills
    for name in ("corners.png", "rig.png", "cameras.csv"):
        assert (tmp_path / "report" / name).is_file()
    frames = tmp_path / "frames.h5"
    _cli("ingest", str(synth / "recording"), "--start-s", "0.4", "--out", str(frames))
    assert read_artifact(frames, "frames")["images"].shape[:2] == (9, 3)
    masks = tmp_path / "masks.h5"
    _cli("segment", str(frames), "--out", str(masks))
    assert (tmp_path / "masks_coverage.csv").is_file()
    assert (tmp_path / "masks_coverage.png").is_file()
    views = tmp_path / "views.h5"
    # --size-px is in calibration pixels: 600 of the 680 px stills = 1200 of 1360 px.
    _cli("views", str(frames), str(masks), str(calib), "--size-px", "600", "--resize-px", "120",
         "--out", str(views))
    art = read_artifact(views, "views")
    assert art["images"].shape == (9, 3, 120, 120, 3)
    # 240 of the 272 px frames resized to 120: f = 640 px * 120 / 240 = 320 px.
    np.testing.assert_allclose(art["K"][:, 0, 0], 320.0, rtol=0.01)
    dnerf = tmp_path / "dnerf"
    _cli("export-dnerf", str(views), "--test-views", "cam5", "--fused-ply", "--fused-points",
         "500", "--out", str(dnerf))
    import json

    from plyfile import PlyData

    from vessel4d.reconstruct.init import hull_points_from_views

    train = json.loads((dnerf / "transforms_train.json").read_text())
    assert len(train["frames"]) == 8 * 3 and 0.3 < train["camera_angle_x"] < 0.45
    # fused.ply: the visual hull points of frame 0, in export units (50 mm per unit).
    fused = PlyData.read(str(dnerf / "fused.ply"))["vertex"]
    hull, colors = hull_points_from_views(views, n_points=500)
    np.testing.assert_allclose(np.column_stack([fused["x"], fused["y"], fused["z"]]),
                               hull / 50.0, rtol=1e-6)
    np.testing.assert_array_equal(fused["red"], np.rint(colors[:, 0].astype(float) * 255))
    traj = tmp_path / "trajectories.h5"
    _cli("reconstruct", str(views), "--set", json.dumps({
        "coarse_iterations": 3, "fine_iterations": 3, "init_points": 300, "image_px": 60,
        "deformation": {"resolution": [8, 8, 8, 3]}}), "--report-dir", str(tmp_path / "rec"),
        "--out", str(traj))
    assert read_artifact(traj, "trajectories")["positions"].shape[0] == 3
    for name in ("psnr.csv", "training_log.csv", "preview.h5", "preview.png"):
        assert (tmp_path / "rec" / name).is_file(), name
    bad = _cli("calibrate", "--images", "cam1", "--out", str(tmp_path / "x.h5"), check=False)
    assert bad.returncode != 0 and "NAME=VALUE" in bad.stderr


def test_export_vtk_of_a_trial_in_a_workflow_checkout(tmp_path):
    from vessel4d import stages

    import shutil

    from conftest import REPO

    root = tmp_path / "study"
    (root / "config").mkdir(parents=True)
    for name in ("config.yaml", "sessions.tsv"):
        shutil.copy(REPO / "config" / name, root / "config" / name)
    config = root / "config" / "config.yaml"
    config.write_text(config.read_text().replace("config/trials.tsv", "config/t.tsv"))
    (root / "config" / "t.tsv").write_text(
        "trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration\n"
        "tube\tbulk\ttube.npy\tnpy-xyzrgb\t1.0\t10\trois.yaml\t\n")
    npy, trial = root / "tube.npy", root / "results" / "trials" / "tube"
    _cli("example-tube", "--condition", "bulk", "--magnitude-mm", "5", "--frames", "4",
         "--out", str(npy))
    _cli("import", str(npy), "--format", "npy-xyzrgb", "--fps", "10", "--out",
         str(trial / "trajectories.h5"))
    (root / "rois.yaml").write_text("rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: 6}\n")
    # Before the analysis: a clear message, nothing written.
    early = _cli("export-vtk", "tube", "--workdir", str(root), check=False)
    assert early.returncode != 0 and "tracks.h5" in early.stderr and "snakemake" in early.stderr
    assert not (trial / "paraview").exists()
    _cli("analyze", str(trial / "trajectories.h5"), "--rois", str(root / "rois.yaml"),
         "--out", str(trial))
    done = _cli("export-vtk", "tube", "--workdir", str(root))
    assert "graph.pvd" in done.stdout
    # The same bytes as the stage the workflow's rule calls.
    stages.export_paraview(*(trial / name for name in ("tracks.h5", "metrics.h5",
                                                       "trajectories.h5", "clusters.h5")),
                           tmp_path / "direct", tmp_path / "direct.ply")
    written = sorted(p.relative_to(trial / "paraview").as_posix()
                     for p in (trial / "paraview").rglob("*") if p.is_file())
    assert written == sorted(p.relative_to(tmp_path / "direct").as_posix()
                             for p in (tmp_path / "direct").rglob("*") if p.is_file())
    assert len(written) == 10 and "graph.pvd" in written and "surface/surface.pvd" in written
    for name in written:
        assert (trial / "paraview" / name).read_bytes() == (tmp_path / "direct" / name).read_bytes()
    assert (trial / "clusters_t0.ply").read_bytes() == (tmp_path / "direct.ply").read_bytes()
    unknown = _cli("export-vtk", "nope", "--workdir", str(root), check=False)
    assert unknown.returncode == 1 and "no trial 'nope'" in unknown.stderr


def test_import_of_reference_plys_with_the_export_record(tmp_path):
    from test_importers import ply_folder, write_record

    record = write_record(tmp_path / "dnerf", frames={"time_s": [0.0, 0.05, 0.1]})
    folder = ply_folder(tmp_path, names=[f"time_{k:05d}.ply" for k in range(3)])
    out = tmp_path / "trajectories.h5"
    _cli("import", str(folder), "--format", "ply-4dgs", "--export-record",
         str(record.parent), "--out", str(out))
    traj = read_artifact(out, "trajectories")
    np.testing.assert_array_equal(traj["time_s"], [0.0, 0.05, 0.1])
    from vessel4d.io import sha256_path

    assert traj.inputs["export_record"] == sha256_path(record)
    # Four PLYs for the record's three frames: refused, and nothing written.
    ply_folder(tmp_path, names=[f"time_{k:05d}.ply" for k in range(4)])
    bad = _cli("import", str(folder), "--format", "ply-4dgs", "--export-record",
               str(record), "--out", str(tmp_path / "t2.h5"), check=False)
    assert bad.returncode == 1 and "4 PLY files, but the export" in bad.stderr
    assert not (tmp_path / "t2.h5").exists()


def test_a_bad_out_path_is_one_clear_line(tmp_path):
    """Issue 20 (item 3): --out naming a folder for a file, or a path under a file, is one
    line naming the path, exit 1, no traceback and nothing written."""
    npy = tmp_path / "tube.npy"
    _cli("example-tube", "--frames", "4", "--out", str(npy))
    (tmp_path / "afile").write_text("")
    (tmp_path / "adir").mkdir()
    for out, hint in ((tmp_path / "adir", "a folder is where the output file should go"),
                      (tmp_path / "afile" / "t.h5", "a file is in the way of a folder")):
        done = _cli("import", str(npy), "--format", "npy-xyzrgb", "--fps", "10", "--out",
                    str(out), check=False)
        assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
        assert f"vessel4d import: cannot write {out.parent if 'afile' in str(out) else out}" \
            in done.stderr and hint in done.stderr, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile", "tube.npy"]
    assert not any((tmp_path / "adir").iterdir())


def test_analyze_checks_its_files_before_the_first_stage(tmp_path):
    """Issue 20 (item 7): a bad ROI or curation file stops `vessel4d analyze` before any
    artifact is written."""
    npy = tmp_path / "tube.npy"
    _cli("example-tube", "--frames", "4", "--out", str(npy))
    traj = tmp_path / "traj.h5"
    _cli("import", str(npy), "--format", "npy-xyzrgb", "--fps", "10", "--out", str(traj))
    rois = tmp_path / "rois.yaml"
    rois.write_text("rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: 6}\n")
    bad_rois = tmp_path / "bad_rois.yaml"
    bad_rois.write_text("rois:\n  - {name: A, centre_mm: [0, 0, 0], radius_mm: 6}\n")
    bad_curation = tmp_path / "cur.yaml"
    bad_curation.write_text("remove_cluster: [[0, 0, 0]]\n")
    for extra, message in ((["--rois", str(bad_rois)], "bad_rois.yaml"),
                           (["--rois", str(rois), "--curation", str(bad_curation)], "cur.yaml")):
        out = tmp_path / "out"
        done = _cli("analyze", str(traj), *extra, "--out", str(out), check=False)
        assert done.returncode == 1 and message in done.stderr, done.stderr
        assert not out.exists()
