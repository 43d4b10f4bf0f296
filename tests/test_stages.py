"""The analysis chain through the stage functions, checked against the example's closed form."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pytest

from vessel4d import metrics, stages
from vessel4d.cli import analyze
from vessel4d.errors import InputError
from vessel4d.examples import tube_displacement
from vessel4d.io import read_artifact

ARTIFACTS = ("trajectories.h5", "clusters.h5", "graph.h5", "graph_curated.h5", "tracks.h5",
             "metrics.h5", "metrics.csv", "summary.csv")


def _rois(tmp_path):
    path = tmp_path / "rois.yaml"
    path.write_text("""
rois:
  - {name: R1, label: centre, center_mm: [0, 0, 0], radius_mm: 3}
  - {name: R2, label: flank, center_mm: [-8, 0, 0], radius_mm: 3}
""")
    return path


def _run(tmp_path, npy, *, curation=None, name="run"):
    out = tmp_path / name
    stages.import_trajectories(npy, out / "trajectories.h5", source_format="npy-xyzrgb", fps=20)
    analyze(out / "trajectories.h5", _rois(tmp_path), out, curation=curation)
    return out


def test_pull_chain_matches_closed_form(tmp_path, tube_npy):
    out = _run(tmp_path, tube_npy)
    tracks = read_artifact(out / "tracks.h5", "tracks")
    result = read_artifact(out / "metrics.h5", "metrics")
    rest = tracks["raw/vertices"][0]
    edges = tracks["edges"]
    n_frames = len(tracks["time_s"])
    # Ground truth: the same graph moved by the example's closed-form displacement field.
    gt = np.stack([rest + tube_displacement(rest, f, condition="pull", magnitude_mm=2.0,
                                            length_mm=36.0)
                   for f in np.linspace(0, 1, n_frames)])
    gt_stress = metrics.neo_hookean_stress(metrics.edge_stretch(gt, edges))
    for k, roi_name in enumerate(result["roi_names"]):
        members = np.flatnonzero(result["roi_membership"][k])
        gt_disp = metrics.roi_displacement(gt, members)
        gt_s = metrics.roi_stress(gt_stress, edges, members)
        for variant in ("raw", "scf"):
            disp = result[f"{variant}/displacement_median_mm"][k]
            # centroid noise is ~0.01 mm / sqrt(14) per vertex
            np.testing.assert_allclose(disp, gt_disp, atol=0.02, err_msg=f"{roi_name} {variant}")
            stress = result[f"{variant}/stress_median_mpa"][k]
            np.testing.assert_allclose(stress[-1], gt_s[-1], atol=0.003, err_msg=roi_name)
    # Surface strain: the same triangles moved by the closed-form field (graph_curated.h5's
    # faces, carried to tracks and metrics), E1 per ROI against the one stored.
    faces = read_artifact(out / "graph_curated.h5", "graph")["faces"]
    np.testing.assert_array_equal(tracks["faces"], faces)
    np.testing.assert_array_equal(result["faces"], faces)
    assert len(faces) > len(rest)
    gt_e1 = metrics.surface_strain(gt, faces)[0][..., 0]
    for k in range(len(result["roi_names"])):
        members = np.flatnonzero(result["roi_membership"][k])
        assert result["roi_face_counts"][k] == metrics.roi_face_mask(faces, members).sum() > 0
        expected = metrics.roi_strain(gt_e1, faces, members)
        assert expected[-1] > 0.001  # the pull strains both ROIs
        np.testing.assert_allclose(result["raw/strain_median"][k], expected, atol=0.004)
        assert result["raw/max_median_max_principal_strain"][k] == pytest.approx(
            expected.max(), abs=0.004)
    summary = pd.read_csv(out / "summary.csv").set_index("roi")
    np.testing.assert_allclose(summary.loc[["R1", "R2"], "max_median_max_principal_strain"],
                               result["scf/max_median_max_principal_strain"], rtol=1e-8)
    r1_gt = metrics.roi_displacement(gt, np.flatnonzero(result["roi_membership"][0]))
    assert result["scf/max_median_displacement_mm"][0] == pytest.approx(r1_gt.max(), abs=0.02)
    assert result.attrs["peak_frame"] == n_frames - 1
    assert result.attrs["primary_variant"] == "scf"


def test_bulk_translation_gives_motion_and_near_zero_stress(tmp_path):
    npy = tmp_path / "bulk.npy"
    stages.make_example(npy, condition="bulk", magnitude_mm=14.0, n_frames=6)
    out = _run(tmp_path, npy)
    result = read_artifact(out / "metrics.h5", "metrics")
    np.testing.assert_allclose(result["scf/max_median_displacement_mm"], 14.0, atol=0.01)
    np.testing.assert_allclose(result["scf/displacement_median_mm"][:, 1], 14.0 / 5, atol=0.01)
    # only reconstruction jitter is left: |sigma| far below the pull's ~0.01 MPa
    assert np.median(np.abs(result["scf/edge_stress_mpa"][-1])) < 0.002


def test_tables_agree_with_the_artifact(tmp_path, tube_npy):
    out = _run(tmp_path, tube_npy)
    result = read_artifact(out / "metrics.h5", "metrics")
    table = pd.read_csv(out / "metrics.csv")
    summary = pd.read_csv(out / "summary.csv")
    assert list(table.columns) == ["roi", "frame", "time_s", "displacement_median_mm",
                                   "stress_median_mpa", "strain_median"]
    assert list(summary.columns[:5]) == ["roi", "max_median_displacement_mm",
                                         "displacement_peak_frame", "max_median_stress_mpa",
                                         "stress_peak_frame"]
    assert list(summary["roi"]) == ["R1", "R2", "whole_vessel"]
    r1 = table[table.roi == "R1"]
    np.testing.assert_allclose(r1["displacement_median_mm"], result["scf/displacement_median_mm"][0],
                               rtol=1e-8)
    np.testing.assert_allclose(r1["time_s"], np.arange(len(r1)) / 20.0)
    whole = table[table.roi == "whole_vessel"]["displacement_median_mm"].to_numpy()
    assert summary.set_index("roi").loc["whole_vessel", "displacement_peak_frame"] == \
        int(np.argmax(whole)) == result.attrs["peak_frame"]
    np.testing.assert_allclose(summary["max_median_stress_mpa"][:2], result["scf/max_median_stress_mpa"],
                               rtol=1e-8)


def test_chain_is_deterministic_byte_for_byte(tmp_path, tube_npy):
    first = _run(tmp_path, tube_npy, name="a")
    second = _run(tmp_path, tube_npy, name="b")
    for name in ARTIFACTS:
        a = hashlib.sha256((first / name).read_bytes()).hexdigest()
        b = hashlib.sha256((second / name).read_bytes()).hexdigest()
        assert a == b, name


def test_xyzrgb_source_skips_and_records_filters(tmp_path, tube_npy):
    out = _run(tmp_path, tube_npy)
    clusters = read_artifact(out / "clusters.h5", "clusters")
    assert clusters.attrs["filters_skipped"] == '["min_radius_mm","min_opacity","min_visibility"]'
    assert clusters.attrs["filters_applied"] == '["min_rgb_std"]'
    # grey wall primitives (last block of the example before floaters) are filtered out
    assert 0 < clusters["keep"].sum() < len(clusters["keep"])


def test_visibility_filter_drops_the_primitives_no_pixel_sees(tmp_path, tube_npy):
    from vessel4d.io import write_artifact
    from vessel4d.reconstruct.diagnostics import trajectories_data

    plain = _run(tmp_path, tube_npy, name="plain")
    traj = read_artifact(plain / "trajectories.h5", "trajectories")
    positions, colors = traj["positions"], traj["colors"]
    n = positions.shape[1]
    # Every fifth primitive unseen (0) or just below the threshold; the rest seen.
    visibility = np.full(n, 0.4)
    visibility[::5] = 0.0
    visibility[1::10] = 0.0099
    seen = tmp_path / "seen.h5"
    write_artifact(seen, "trajectories",
                   trajectories_data(positions, colors, np.ones(n), np.full((n, 3), 0.2),
                                     traj["time_s"], visibility=visibility),
                   attrs={"source_format": "vessel4d-4dgs"})
    for threshold, name in ((0.01, "on"), (0.0, "off")):
        stages.cluster_trajectories(seen, tmp_path / f"{name}.h5", min_visibility=threshold)
    on = read_artifact(tmp_path / "on.h5", "clusters")
    off = read_artifact(tmp_path / "off.h5", "clusters")
    assert on.attrs["filters_applied"] == '["min_radius_mm","min_opacity","min_visibility","min_rgb_std"]'
    assert off.attrs["filters_applied"] == '["min_radius_mm","min_opacity","min_rgb_std"]'
    assert on.attrs["filters_skipped"] == off.attrs["filters_skipped"] == "[]"
    np.testing.assert_array_equal(on["keep"], off["keep"] & (visibility >= 0.01))
    assert on["keep"].sum() < off["keep"].sum()
    assert on.params["min_visibility"] == 0.01
    with pytest.raises(InputError, match="min_visibility=0.5"):
        stages.cluster_trajectories(seen, tmp_path / "all.h5", min_visibility=0.5)
    assert not (tmp_path / "all.h5").exists()


def test_curation_is_applied_once_and_locked(tmp_path, tube_npy):
    plain = _run(tmp_path, tube_npy, name="plain")
    graph = read_artifact(plain / "graph.h5", "graph")
    rest, edges = graph["rest_positions"], graph["edges"]
    target = rest[5]
    edge = edges[np.flatnonzero((edges != 5).all(axis=1))[0]]
    curation = tmp_path / "cur.yaml"
    curation.write_text(
        f"remove_clusters: [{target.tolist()}]\n"
        f"remove_edges: [[{rest[edge[1]].tolist()}, {rest[edge[0]].tolist()}]]\n"
        "crop:\n  planes: [{point: [-15, 0, 0], normal: [1, 0, 0]}]\n")
    out = _run(tmp_path, tube_npy, curation=curation, name="curated")
    curated = read_artifact(out / "graph_curated.h5", "graph")
    expected_kept = (rest[:, 0] >= -15) & (np.arange(len(rest)) != 5)
    np.testing.assert_array_equal(curated["cluster_ids"], graph["cluster_ids"][expected_kept])
    tracks = read_artifact(out / "tracks.h5", "tracks")
    assert tracks["raw/vertices"].shape[1] == expected_kept.sum()
    np.testing.assert_array_equal(tracks["edges"], curated["edges"])
    assert curated.attrs["curated"]
    assert "curation" in curated.inputs


def test_roi_outside_vessel_is_a_clear_error_and_writes_nothing(tmp_path, tube_npy):
    out = _run(tmp_path, tube_npy)
    far = tmp_path / "far.yaml"
    far.write_text("rois:\n  - {name: R9, center_mm: [0, 40, 0], radius_mm: 2}\n")
    with pytest.raises(InputError, match=r"far\.yaml: ROI 'R9'.*contains no graph vertex"):
        stages.compute_metrics(out / "tracks.h5", far, tmp_path / "m.h5", tmp_path / "m.csv",
                               tmp_path / "s.csv")
    assert not any((tmp_path / n).exists() for n in ("m.h5", "m.csv", "s.csv"))


def test_vertex_set_roi_is_the_listed_vertices(tmp_path, tube_npy):
    """An ROI listing the rest positions of a sphere ROI's vertices (jittered within the
    tolerance) gives that ROI's numbers; a position off the graph is a clear error."""
    out = _run(tmp_path, tube_npy)
    sphere = read_artifact(out / "metrics.h5", "metrics")
    rest = sphere["rest_positions"]
    picked = rest[sphere["roi_membership"][0]]
    jitter = np.random.default_rng(0).normal(0, 0.02, picked.shape)
    listed = tmp_path / "listed.yaml"
    listed.write_text("rois:\n  - name: R1\n    vertices_mm:\n" + "".join(
        f"      - [{x!r}, {y!r}, {z!r}]\n" for x, y, z in (picked + jitter).tolist())
        + "    tolerance_mm: 0.1\n")
    stages.compute_metrics(out / "tracks.h5", listed, tmp_path / "m.h5", tmp_path / "m.csv",
                           tmp_path / "s.csv")
    result = read_artifact(tmp_path / "m.h5", "metrics")
    np.testing.assert_array_equal(result["roi_membership"][0], sphere["roi_membership"][0])
    assert list(result["roi_is_vertex_set"]) == [True]
    for name in ("scf/displacement_median_mm", "scf/stress_median_mpa", "scf/strain_median"):
        np.testing.assert_array_equal(result[name][0], sphere[name][0])
    off = tmp_path / "off.yaml"
    off.write_text("rois:\n  - {name: B, vertices_mm: [%s, [0, 40, 0]]}\n"
                   % list(picked[0].tolist()))
    with pytest.raises(InputError, match=r"off\.yaml: ROI 'B': vertices_mm\[1\].*mm from the "
                                         r"nearest graph vertex.*1 of 2 positions"):
        stages.compute_metrics(out / "tracks.h5", off, tmp_path / "o.h5", tmp_path / "o.csv",
                               tmp_path / "os.csv")
    assert not (tmp_path / "o.h5").exists()


def test_auto_onset_is_reported_and_changes_nothing_else(tmp_path):
    """A recording that starts static: the onset is found where the motion starts, logged
    into metrics.h5 and summary.csv; the metrics themselves are those without it."""
    npy = tmp_path / "late.npy"
    stages.make_example(npy, condition="pull", magnitude_mm=2.0, n_frames=16)
    frames = np.load(npy)
    late = np.concatenate([np.repeat(frames[:1], 8, axis=0), frames[1:]])  # onset at frame 8
    np.save(npy, late)
    out = _run(tmp_path, npy)
    stages.compute_metrics(out / "tracks.h5", _rois(tmp_path), tmp_path / "m.h5",
                           tmp_path / "m.csv", tmp_path / "s.csv", auto_onset=True)
    with_onset = read_artifact(tmp_path / "m.h5", "metrics")
    plain = read_artifact(out / "metrics.h5", "metrics")
    assert with_onset.attrs["onset_frame"] == 8
    assert with_onset.attrs["onset_s"] == pytest.approx(8 / 20.0)
    assert "onset_frame" not in plain.attrs
    summary = pd.read_csv(tmp_path / "s.csv")
    assert set(summary["onset_frame"]) == {8}
    assert "onset_frame" not in pd.read_csv(out / "summary.csv").columns
    np.testing.assert_array_equal(with_onset["scf/displacement_median_mm"],
                                  plain["scf/displacement_median_mm"])


def test_paraview_export_reads_back_as_the_tracks_and_metrics(tmp_path, tube_npy):
    vtk = pytest.importorskip("vtk")
    from plyfile import PlyData
    from vtk.util.numpy_support import vtk_to_numpy

    out = _run(tmp_path, tube_npy)
    stages.export_paraview(out / "tracks.h5", out / "metrics.h5", out / "trajectories.h5",
                           out / "clusters.h5", out / "paraview", out / "cloud.ply")
    tracks = read_artifact(out / "tracks.h5", "tracks")
    m = read_artifact(out / "metrics.h5", "metrics")
    files = sorted((out / "paraview").glob("graph_*.vtp"))
    assert len(files) == len(tracks["time_s"])
    last = len(files) - 1
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(files[last]))
    reader.Update()
    poly = reader.GetOutput()
    np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()),
                                  tracks["scf/vertices"][last])
    lines = vtk_to_numpy(poly.GetLines().GetConnectivityArray()).reshape(-1, 2)
    np.testing.assert_array_equal(lines, tracks["edges"])
    displacement = vtk_to_numpy(poly.GetPointData().GetArray("displacement_mm"))
    np.testing.assert_array_equal(displacement,
                                  tracks["scf/vertices"][last] - tracks["scf/vertices"][0])
    np.testing.assert_allclose(np.linalg.norm(displacement, axis=1),
                               m["scf/vertex_displacement_mm"][last], atol=1e-12)
    stress = vtk_to_numpy(poly.GetCellData().GetArray("abs_stress_mpa"))
    np.testing.assert_array_equal(stress, np.abs(m["scf/edge_stress_mpa"][last]))
    stretch = vtk_to_numpy(poly.GetCellData().GetArray("stretch"))
    np.testing.assert_array_equal(stretch, m["scf/edge_stretch"][last])
    surface = sorted((out / "paraview" / "surface").glob("surface_*.vtp"))
    assert len(surface) == len(files)
    reader.SetFileName(str(surface[last]))
    reader.Update()
    poly = reader.GetOutput()
    triangles = vtk_to_numpy(poly.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    np.testing.assert_array_equal(triangles, tracks["faces"])
    np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()),
                                  tracks["scf/vertices"][last])
    for name, values in (("max_principal_strain", m["scf/principal_strains"][last, :, 0]),
                         ("min_principal_strain", m["scf/principal_strains"][last, :, 1]),
                         ("area_ratio", m["scf/area_ratio"][last])):
        np.testing.assert_array_equal(vtk_to_numpy(poly.GetCellData().GetArray(name)), values)
    cloud = PlyData.read(str(out / "cloud.ply"))["vertex"]
    clusters = read_artifact(out / "clusters.h5", "clusters")
    trajectories = read_artifact(out / "trajectories.h5", "trajectories")
    kept = trajectories["positions"][0][clusters["keep"]]
    np.testing.assert_array_equal(np.column_stack([cloud["x"], cloud["y"], cloud["z"]]), kept)
    np.testing.assert_array_equal(cloud["cluster"], clusters["labels"][clusters["keep"]])
