"""ParaView exports: VTK XML time series of the edge graph and the PLY point cloud."""

from __future__ import annotations

import base64
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from vessel4d.errors import InputError
from vessel4d.io import vtk as vtk_export
from vessel4d.io.vtk import write_point_cloud_ply, write_vtk_series

T, K, E = 12, 7, 9


@pytest.fixture()
def series():
    """A small deforming graph with the arrays the workflow exports."""
    rng = np.random.default_rng(42)
    rest = rng.normal(scale=5.0, size=(K, 3))
    vertices = rest + np.cumsum(rng.normal(scale=0.3, size=(T, K, 3)), axis=0)
    vertices[0] = rest
    edges = np.array([[0, 1], [0, 2], [1, 2], [1, 3], [2, 4], [3, 4], [3, 5], [4, 6], [5, 6]],
                     dtype=np.int32)
    disp = vertices - vertices[0]
    rest_len = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    length = np.linalg.norm(vertices[:, edges[:, 0]] - vertices[:, edges[:, 1]], axis=2)
    stretch = length / rest_len
    stress = 1.15 / 3 * (stretch ** 2 - 1 / stretch)
    return {
        "time_s": np.arange(T) / 30.0,
        "vertices": vertices,
        "edges": edges,
        "point_data": {
            "displacement_mm": disp,
            "displacement_magnitude_mm": np.linalg.norm(disp, axis=2),
            "present": np.ones((T, K), dtype=bool),
            "label_f32": rng.random((T, K)).astype(np.float32),
        },
        "cell_data": {"stretch": stretch, "abs_stress_mpa": np.abs(stress)},
    }


def _write(out_dir, s, **kwargs):
    return write_vtk_series(out_dir, s["time_s"], s["vertices"], s["edges"],
                            point_data=s["point_data"], cell_data=s["cell_data"], **kwargs)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# --------------------------------------------------------------- layout, without VTK


def test_pvd_is_well_formed_and_lists_every_frame(tmp_path, series):
    pvd = _write(tmp_path / "vtk", series)
    assert pvd == tmp_path / "vtk" / "graph.pvd"
    names = [f"graph_{t:02d}.vtp" for t in range(T)]  # T = 12 -> two digits
    assert sorted(p.name for p in (tmp_path / "vtk").iterdir()) == sorted(names + ["graph.pvd"])

    root = ET.parse(pvd).getroot()
    assert root.tag == "VTKFile"
    assert root.attrib["type"] == "Collection"
    assert root.attrib["byte_order"] == "LittleEndian"
    (collection,) = list(root)
    assert collection.tag == "Collection"
    datasets = list(collection)
    assert [d.tag for d in datasets] == ["DataSet"] * T
    assert [d.attrib["file"] for d in datasets] == names
    # Timesteps are written with repr: they parse back to the very same floats.
    assert [float(d.attrib["timestep"]) for d in datasets] == series["time_s"].tolist()
    for d in datasets:
        assert not Path(d.attrib["file"]).is_absolute()
        assert (pvd.parent / d.attrib["file"]).is_file()
    assert not list(tmp_path.glob(".vtk.*")), "temporary folder left behind"


def _decode(array_el, header_bytes=8):
    raw = base64.b64decode(array_el.text.strip())
    n = int.from_bytes(raw[:header_bytes], "little")
    assert len(raw) == header_bytes + n
    dtype = {"Float64": "<f8", "Float32": "<f4", "Int64": "<i8", "UInt8": "u1"}[
        array_el.attrib["type"]]
    return np.frombuffer(raw[header_bytes:], dtype=dtype)


def test_vtp_is_well_formed_xml_with_exact_binary_payload(tmp_path, series):
    """Decode the inline base64 ourselves (no VTK): the format is what the docstring says."""
    _write(tmp_path / "vtk", series)
    root = ET.parse(tmp_path / "vtk" / "graph_03.vtp").getroot()
    assert root.attrib == {"type": "PolyData", "version": "1.0",
                           "byte_order": "LittleEndian", "header_type": "UInt64"}
    piece = root.find("PolyData/Piece")
    assert piece.attrib["NumberOfPoints"] == str(K)
    assert piece.attrib["NumberOfLines"] == str(E)
    pts = piece.find("Points/DataArray")
    assert pts.attrib["format"] == "binary" and pts.attrib["type"] == "Float64"
    np.testing.assert_array_equal(_decode(pts).reshape(K, 3), series["vertices"][3])
    conn, offs = piece.findall("Lines/DataArray")
    np.testing.assert_array_equal(_decode(conn), series["edges"].ravel())
    np.testing.assert_array_equal(_decode(offs), np.arange(2, 2 * E + 1, 2))
    names = [a.attrib["Name"] for a in piece.findall("PointData/DataArray")]
    assert names == sorted(series["point_data"])
    (time_value,) = root.findall("PolyData/FieldData/DataArray")
    assert _decode(time_value).tolist() == [series["time_s"][3]]


def test_array_names_are_escaped(tmp_path, series):
    names = ['a "quoted" <name> & more', "\u03c3_mpa"]
    s = dict(series, cell_data={n: series["cell_data"]["stretch"] for n in names})
    _write(tmp_path / "vtk", s)
    raw = (tmp_path / "vtk" / "graph_00.vtp").read_bytes()
    assert raw.isascii()
    root = ET.fromstring(raw)
    assert [a.attrib["Name"] for a in root.findall("PolyData/Piece/CellData/DataArray")] == \
        sorted(names)


# --------------------------------------------------------------- read back with VTK


def _read_vtp(path: Path):
    vtk = pytest.importorskip("vtk", reason="vtk is not installed: VTK read-back skipped")
    reader = vtk.vtkXMLPolyDataReader()
    problems = []
    for event in ("ErrorEvent", "WarningEvent"):
        reader.AddObserver(event, lambda obj, ev: problems.append(ev))
    reader.SetFileName(str(path))
    reader.Update()
    assert not problems, f"VTK reported {problems} reading {path}"
    return reader.GetOutput()


def test_vtk_reads_back_every_frame_exactly(tmp_path, series):
    vtk = pytest.importorskip("vtk", reason="vtk is not installed: VTK read-back skipped")
    from vtk.util.numpy_support import vtk_to_numpy

    pvd = _write(tmp_path / "vtk", series)
    datasets = ET.parse(pvd).getroot().find("Collection")
    for t, ds in enumerate(datasets):
        poly = _read_vtp(pvd.parent / ds.attrib["file"])
        assert poly.GetNumberOfPoints() == K
        assert poly.GetPoints().GetData().GetDataType() == vtk.VTK_DOUBLE
        np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()),
                                      series["vertices"][t])

        assert poly.GetNumberOfCells() == poly.GetNumberOfLines() == E
        lines = poly.GetLines()
        np.testing.assert_array_equal(vtk_to_numpy(lines.GetOffsetsArray()),
                                      np.arange(0, 2 * E + 1, 2))
        np.testing.assert_array_equal(
            vtk_to_numpy(lines.GetConnectivityArray()).reshape(E, 2), series["edges"])
        assert {poly.GetCellType(c) for c in range(E)} == {vtk.VTK_LINE}

        pd = poly.GetPointData()
        assert sorted(pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays())) == \
            sorted(series["point_data"])
        for name, value in series["point_data"].items():
            arr = pd.GetArray(name)
            assert arr.GetNumberOfComponents() == (3 if value.ndim == 3 else 1), name
            expected = value[t].astype(np.uint8) if value.dtype == bool else value[t]
            got = vtk_to_numpy(arr)
            assert got.dtype == expected.dtype, name
            np.testing.assert_array_equal(got, expected)

        cd = poly.GetCellData()
        assert sorted(cd.GetArrayName(i) for i in range(cd.GetNumberOfArrays())) == \
            sorted(series["cell_data"])
        for name, value in series["cell_data"].items():
            arr = cd.GetArray(name)
            assert arr.GetNumberOfComponents() == 1
            assert arr.GetDataType() == vtk.VTK_DOUBLE
            np.testing.assert_array_equal(vtk_to_numpy(arr), value[t])

        assert poly.GetFieldData().GetArray("TimeValue").GetValue(0) == series["time_s"][t]


def test_vtk_reads_a_single_frame_without_edges(tmp_path):
    pytest.importorskip("vtk", reason="vtk is not installed: VTK read-back skipped")
    from vtk.util.numpy_support import vtk_to_numpy

    points = np.array([[[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]])
    write_vtk_series(tmp_path / "one", [0.0], points, np.zeros((0, 2), dtype=int),
                     prefix="cloud")
    assert sorted(p.name for p in (tmp_path / "one").iterdir()) == ["cloud.pvd", "cloud_0.vtp"]
    poly = _read_vtp(tmp_path / "one" / "cloud_0.vtp")
    assert poly.GetNumberOfCells() == 0
    np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()), points[0])


# --------------------------------------------------------------- determinism, atomicity


def test_series_bytes_are_deterministic(tmp_path, series):
    _write(tmp_path / "a", series)
    _write(tmp_path / "b", series)
    shuffled = dict(series, point_data=dict(reversed(list(series["point_data"].items()))))
    _write(tmp_path / "c", shuffled)
    a = _files(tmp_path / "a")
    assert a == _files(tmp_path / "b") == _files(tmp_path / "c")
    text = a["graph_00.vtp"] + a["graph.pvd"]
    assert str(tmp_path).encode() not in text  # no absolute paths (nor anything host-specific)


def test_invalid_input_leaves_nothing(tmp_path, series):
    bad = dict(series, vertices=series["vertices"].copy())
    bad["vertices"][5, 2, 1] = np.nan
    with pytest.raises(InputError, match=r"vertices: 1 non-finite value\(s\) \(first at index "
                                         r"\(5, 2, 1\)\)"):
        _write(tmp_path / "vtk", bad)
    assert list(tmp_path.iterdir()) == []


def test_existing_folder_is_replaced_not_merged(tmp_path, series):
    out = tmp_path / "vtk"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    (out / "graph_99.vtp").write_text("old frame")
    _write(out, series)
    assert "stale.txt" not in _files(out) and "graph_99.vtp" not in _files(out)
    assert len(_files(out)) == T + 1
    # A shorter series replaces a longer one entirely.
    short = dict(series, time_s=series["time_s"][:3], vertices=series["vertices"][:3],
                 point_data={"m": series["point_data"]["displacement_magnitude_mm"][:3]},
                 cell_data={})
    _write(out, short)
    assert sorted(_files(out)) == ["graph.pvd", "graph_0.vtp", "graph_1.vtp", "graph_2.vtp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vtk"], "temporary folders left"


def test_failure_while_writing_keeps_the_previous_series(tmp_path, series, monkeypatch):
    out = tmp_path / "vtk"
    _write(out, series)
    before = _files(out)
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError("disk full")
        return original(*args, **kwargs)

    original = vtk_export._polydata_xml
    monkeypatch.setattr(vtk_export, "_polydata_xml", failing)
    changed = dict(series, vertices=series["vertices"] + 1.0)
    with pytest.raises(OSError, match="disk full"):
        _write(out, changed)
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vtk"], "temporary folder left"


def test_out_dir_that_is_a_file_is_rejected(tmp_path, series):
    (tmp_path / "vtk").write_text("not a folder")
    with pytest.raises(InputError, match="not a folder"):
        _write(tmp_path / "vtk", series)
    assert (tmp_path / "vtk").read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vtk"]


# --------------------------------------------------------------- validation messages


def _case(**changes):
    def apply(s):
        out = dict(s)
        for key, fn in changes.items():
            out[key] = fn(s)
        return out
    return apply


@pytest.mark.parametrize("change, message", [
    (_case(time_s=lambda s: s["time_s"][:, None]), r"time_s: shape \(12, 1\), expected \(T,\)"),
    (_case(time_s=lambda s: s["time_s"][::-1]), r"time_s: frame times must be strictly increasing"),
    (_case(time_s=lambda s: np.where(np.arange(T) == 4, np.inf, s["time_s"])),
     r"time_s: 1 non-finite value"),
    (_case(vertices=lambda s: s["vertices"][:5]),
     r"vertices: shape \(5, 7, 3\), expected \(T, K, 3\) = \(12, K, 3\)"),
    (_case(vertices=lambda s: s["vertices"][..., :2]), r"vertices: shape \(12, 7, 2\)"),
    (_case(vertices=lambda s: s["vertices"].astype(complex)), r"vertices: dtype complex128"),
    (_case(edges=lambda s: s["edges"].astype(float)), r"edges: dtype float64, expected an integer"),
    (_case(edges=lambda s: s["edges"].T), r"edges: shape \(2, 9\), expected \(E, 2\)"),
    (_case(edges=lambda s: s["edges"] + 1),
     r"edges: vertex indices must lie in \[0, 7\) .* got range \[1, 7\]"),
    (_case(point_data=lambda s: {"displacement_magnitude_mm": np.zeros((T, K + 1))}),
     r"point_data\['displacement_magnitude_mm'\]: shape \(12, 8\), expected \(T, K\) or "
     r"\(T, K, 3\) = \(12, 7\[, 3\]\)"),
    (_case(point_data=lambda s: {"v": np.zeros((T, K, 2))}),
     r"point_data\['v'\]: shape \(12, 7, 2\)"),
    (_case(point_data=lambda s: {"v": np.full((T, K), np.nan)}),
     r"point_data\['v'\]: 84 non-finite value\(s\)"),
    (_case(point_data=lambda s: {"": np.zeros((T, K))}), r"point_data: array name ''"),
    (_case(cell_data=lambda s: {"stretch": s["cell_data"]["stretch"][:, :-1]}),
     r"cell_data\['stretch'\]: shape \(12, 8\), expected \(T, E\) = \(12, 9\)"),
    (_case(cell_data=lambda s: {"stretch": np.zeros((T, E, 3))}),
     r"cell_data\['stretch'\]: shape \(12, 9, 3\), expected \(T, E\)"),
    (_case(cell_data=lambda s: {"s": np.zeros((T, E), dtype=object)}),
     r"cell_data\['s'\]: dtype object"),
])
def test_invalid_series_input_is_named(tmp_path, series, change, message):
    with pytest.raises(InputError, match=message):
        _write(tmp_path / "vtk", change(series))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("prefix", ["", "../up", "a/b", "-x", "with space"])
def test_invalid_prefix(tmp_path, series, prefix):
    with pytest.raises(InputError, match="prefix: .* is not a valid file prefix"):
        _write(tmp_path / "vtk", series, prefix=prefix)
    assert list(tmp_path.iterdir()) == []


def test_input_error_is_a_value_error():
    assert issubclass(InputError, ValueError)


# --------------------------------------------------------------- PLY point cloud


@pytest.fixture()
def cloud():
    rng = np.random.default_rng(7)
    n = 50
    return {
        "points": rng.normal(scale=10.0, size=(n, 3)),
        "colors": np.vstack([[0.0, 0.5, 1.0], rng.random((n - 1, 3))]),
        "scalars": {"opacity": rng.random(n), "cluster": rng.integers(0, 5, n).astype(float),
                    "radius_f32": rng.random(n).astype(np.float32)},
    }


def test_ply_reads_back_exactly(tmp_path, cloud):
    plyfile = pytest.importorskip("plyfile")
    path = write_point_cloud_ply(tmp_path / "sub" / "t0.ply", cloud["points"],
                                 colors=cloud["colors"], scalars=cloud["scalars"])
    assert path == tmp_path / "sub" / "t0.ply"
    ply = plyfile.PlyData.read(str(path))
    assert not ply.text and ply.byte_order == "<"
    v = ply["vertex"].data
    assert v.dtype.names == ("x", "y", "z", "red", "green", "blue",
                             "cluster", "opacity", "radius_f32")
    np.testing.assert_array_equal(np.column_stack([v["x"], v["y"], v["z"]]), cloud["points"])
    assert v["x"].dtype == np.float64 and v["red"].dtype == np.uint8
    rgb = np.column_stack([v["red"], v["green"], v["blue"]])
    np.testing.assert_array_equal(rgb, np.rint(cloud["colors"] * 255).astype(np.uint8))
    assert rgb[0].tolist() == [0, 128, 255]
    for name, value in cloud["scalars"].items():
        assert v[name].dtype == value.dtype
        np.testing.assert_array_equal(v[name], value)
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    assert list(path.parent.iterdir()) == [path]


def test_ply_float32_points_without_extras(tmp_path, cloud):
    plyfile = pytest.importorskip("plyfile")
    points = cloud["points"].astype(np.float32)
    path = write_point_cloud_ply(tmp_path / "t0.ply", points)
    v = plyfile.PlyData.read(str(path))["vertex"].data
    assert v.dtype.names == ("x", "y", "z") and v["x"].dtype == np.float32
    np.testing.assert_array_equal(np.column_stack([v["x"], v["y"], v["z"]]), points)


def test_ply_is_deterministic_and_atomic(tmp_path, cloud):
    a = write_point_cloud_ply(tmp_path / "a.ply", cloud["points"], colors=cloud["colors"],
                              scalars=cloud["scalars"])
    b = write_point_cloud_ply(tmp_path / "b.ply", cloud["points"], colors=cloud["colors"],
                              scalars=dict(reversed(list(cloud["scalars"].items()))))
    assert a.read_bytes() == b.read_bytes()
    before = a.read_bytes()
    with pytest.raises(InputError, match=r"colors: values in \[.*\], expected RGB in \[0, 1\]"):
        write_point_cloud_ply(a, cloud["points"], colors=cloud["colors"] * 2)
    assert a.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.ply", "b.ply"]


@pytest.mark.parametrize("kwargs, message", [
    ({"points": np.zeros((4, 2))}, r"points: shape \(4, 2\), expected \(N, 3\)"),
    ({"points": np.full((4, 3), np.inf)}, r"points: 12 non-finite value\(s\)"),
    ({"colors": np.zeros((3, 3))}, r"colors: shape \(3, 3\), expected \(N, 3\) = \(4, 3\)"),
    ({"scalars": {"opacity": np.zeros(5)}},
     r"scalars\['opacity'\]: shape \(5,\), expected \(N,\) = \(4,\)"),
    ({"scalars": {"red": np.zeros(4)}}, r"scalars: property name 'red'"),
    ({"scalars": {"two words": np.zeros(4)}}, r"scalars: property name 'two words'"),
])
def test_invalid_ply_input_is_named(tmp_path, kwargs, message):
    args = {"points": np.zeros((4, 3)), **kwargs}
    points = args.pop("points")
    with pytest.raises(InputError, match=message):
        write_point_cloud_ply(tmp_path / "x.ply", points, **args)
    assert list(tmp_path.iterdir()) == []
