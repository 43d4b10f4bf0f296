"""ROI and curation files: parsing and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from vessel4d.errors import InputError
from vessel4d.io.regions import read_curation, read_rois


def _write(tmp_path, text, name="f.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_read_rois_values(tmp_path):
    path = _write(tmp_path, """
rois:
  - {name: R1, label: M1 mid segment, center_mm: [1, 2, 3], radius_mm: 2.5}
  - {name: R2, center_mm: [0, 0, 0.5], radius_mm: 1}
""")
    rois = read_rois(path)
    assert [r.name for r in rois] == ["R1", "R2"]
    assert rois[0].label == "M1 mid segment" and rois[1].label == "R2"
    assert rois[0].center_mm == (1.0, 2.0, 3.0) and rois[1].radius_mm == 1.0


@pytest.mark.parametrize("text, message", [
    ("rois: []", "at least one ROI"),
    ("rois:\n  - {name: R1, radius_mm: 1}", r"rois\[0\] is missing center_mm"),
    ("rois:\n  - {name: R1, center_mm: [1, 2], radius_mm: 1}", r"rois\[0\]\.center_mm must be a list of 3"),
    ("rois:\n  - {name: R1, center_mm: [1, 2, 3], radius_mm: -1}", "radius_mm must be a positive"),
    ("rois:\n  - {name: R1, center_mm: [1, 2, 3], radius_mm: 1}\n  - {name: R1, center_mm: [1, 2, 3], radius_mm: 1}",
     "appears twice"),
    ("rois:\n  - {name: 'a b', center_mm: [1, 2, 3], radius_mm: 1}", "must be letters"),
    ("rois: [", "not valid YAML"),
    ("rois:\n  - {name: R1, center_mm: [1, 2, 3], radius_mm: true}", "radius_mm must be a positive"),
    ("rois:\n  - {name: R1, center_mm: [1, 2, 3], radius_mm: .inf}", "radius_mm must be a positive"),
    ("rois:\n  - {name: \"R1\\n\", center_mm: [1, 2, 3], radius_mm: 1}", "must be letters"),
    ("rois:\n  - {name: R1, centre_mm: [1, 2, 3], radius_mm: 1}", r"unknown keys \['centre_mm'\]"),
    ("rois:\n  - {name: R1, vertices_mm: [[1, 2, 3]], radius_mm: 1}", "not both"),
    ("rois:\n  - {name: R1, vertices_mm: []}", r"vertices_mm must be a non-empty list"),
    ("rois:\n  - {name: R1, vertices_mm: [[1, 2]]}", r"vertices_mm\[0\] must be a list of 3"),
    ("rois:\n  - {name: R1, vertices_mm: [[1, 2, 3]], tolerance_mm: 0}", "tolerance_mm must be"),
    ("rois:\n  - {name: R1, center_mm: [1, 2, 3], radius_mm: 1, tolerance_mm: 1}",
     "applies to vertices_mm only"),
])
def test_read_rois_errors_name_file_and_field(tmp_path, text, message):
    path = _write(tmp_path, text, "my_rois.yaml")
    with pytest.raises(InputError, match=rf"my_rois\.yaml.*{message}"):
        read_rois(path)


def test_missing_roi_file(tmp_path):
    with pytest.raises(InputError, match="ROI file not found"):
        read_rois(tmp_path / "absent.yaml")


def test_read_curation_full(tmp_path):
    path = _write(tmp_path, """
tolerance_mm: 0.25
remove_clusters: [[1, 2, 3], [4, 5, 6]]
remove_edges: [[[0, 0, 0], [1, 1, 1]]]
crop:
  box: {min: [-1, -1, -1], max: [1, 1, 1]}
  planes: [{point: [0, 0, 0], normal: [0, 0, 1]}]
""")
    cur = read_curation(path)
    assert cur.tolerance_mm == 0.25
    np.testing.assert_array_equal(cur.remove_clusters, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(cur.remove_edges, [[[0, 0, 0], [1, 1, 1]]])
    np.testing.assert_array_equal(cur.crop_box, [[-1, -1, -1], [1, 1, 1]])
    np.testing.assert_array_equal(cur.crop_planes, [[[0, 0, 0], [0, 0, 1]]])
    assert cur.source == str(path)


def test_empty_curation_file_is_no_edit(tmp_path):
    cur = read_curation(_write(tmp_path, ""))
    assert cur.remove_clusters.shape == (0, 3) and cur.crop_box is None


@pytest.mark.parametrize("text, message", [
    ("remove_cluster: [[1, 2, 3]]", "unknown keys"),
    ("remove_clusters: [[1, 2]]", r"remove_clusters\[0\] must be a list of 3"),
    ("remove_edges: [[[1, 2, 3]]]", r"remove_edges\[0\] must be a pair"),
    ("crop: {box: {min: [1, 1, 1], max: [0, 2, 2]}}", "min must be below"),
    ("crop: {planes: [{point: [0, 0, 0], normal: [0, 0, 0]}]}", "normal must be non-zero"),
    ("tolerance_mm: 0", "tolerance_mm must be a positive"),
])
def test_read_curation_errors(tmp_path, text, message):
    path = _write(tmp_path, text, "trial_a.yaml")
    with pytest.raises(InputError, match=rf"trial_a\.yaml.*{message}"):
        read_curation(path)


def test_written_curation_reads_back_and_applies_the_same(tmp_path):
    from vessel4d.graph import Curation, apply_curation
    from vessel4d.io.regions import write_curation

    rest = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [1.5, 1, 0]])
    edges = np.array([[0, 1], [1, 2], [2, 3], [1, 4], [2, 4]])
    curation = Curation(remove_clusters=rest[[3]], remove_edges=rest[[[1, 4]]],
                        crop_planes=np.array([[[-0.5, 0, 0], [1.0, 0, 0]]]),
                        crop_box=np.array([[-1.0, -1, -1], [2.5, 2, 1]]), tolerance_mm=0.1)
    path = tmp_path / "c.yaml"
    write_curation(path, curation, header="two lines\nof header")
    text = path.read_text()
    assert text.startswith("# two lines\n# of header\n")
    back = read_curation(path)
    np.testing.assert_array_equal(back.remove_clusters, curation.remove_clusters)
    np.testing.assert_array_equal(back.remove_edges, curation.remove_edges)
    np.testing.assert_array_equal(back.crop_box, curation.crop_box)
    np.testing.assert_array_equal(back.crop_planes, curation.crop_planes)
    assert back.tolerance_mm == 0.1
    result = apply_curation(rest, edges, back)
    np.testing.assert_array_equal(result.kept_vertices, [0, 1, 2, 4])
    # Kept: (0,1), (1,2), (2,4) -> re-indexed (0,1), (1,2), (2,3).
    np.testing.assert_array_equal(result.edges, [[0, 1], [1, 2], [2, 3]])
    # Positions are rounded to 1e-4 mm; an empty curation is just its tolerance.
    write_curation(path, Curation(remove_clusters=np.array([[1 / 3, -0.0, 2.0]])))
    assert "[0.3333, 0.0, 2.0]" in path.read_text()
    write_curation(path, Curation())
    assert path.read_text() == "tolerance_mm: 0.5\n"


def test_written_rois_read_back_and_bad_rois_are_refused(tmp_path):
    from vessel4d.io.regions import Roi, write_rois

    rois = [Roi("R1", "M1 mid segment", (0.0, 1.5, -2.25), 3.0),
            Roi("R2", "bifurcation", (4.0, 0.0, 0.0), 2.5)]
    path = tmp_path / "rois.yaml"
    write_rois(path, rois)
    assert read_rois(path) == rois
    for bad, message in (([], "at least one"), (rois[:1] * 2, "unique"),
                         ([Roi("bad name", "x", (0, 0, 0), 1.0)], "letters"),
                         ([Roi("R9", "x", (0, 0, 0), 0.0)], "positive")):
        with pytest.raises(InputError, match=message):
            write_rois(tmp_path / "bad.yaml", bad)
    assert not (tmp_path / "bad.yaml").exists()


def test_vertex_set_rois_read_back(tmp_path):
    from vessel4d.io.regions import write_rois

    path = _write(tmp_path, """
rois:
  - {name: B1, label: hand-picked, vertices_mm: [[0, 0, 0], [2, 0, 0]], tolerance_mm: 0.25}
  - {name: B2, vertices_mm: [[5, 5, 5]]}
  - {name: R1, center_mm: [1, 2, 3], radius_mm: 2}
""")
    rois = read_rois(path)
    assert [r.is_vertex_set for r in rois] == [True, True, False]
    assert rois[0].vertices_mm == ((0.0, 0.0, 0.0), (2.0, 0.0, 0.0))
    assert rois[0].center_mm == (1.0, 0.0, 0.0) and rois[0].radius_mm == 1.0
    assert rois[0].tolerance_mm == 0.25 and rois[1].tolerance_mm == 0.5
    # A single vertex: the display sphere is the tolerance.
    assert rois[1].radius_mm == 0.5 and rois[1].label == "B2"
    write_rois(tmp_path / "out.yaml", rois)
    assert read_rois(tmp_path / "out.yaml") == rois
