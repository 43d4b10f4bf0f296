"""The editors' pure-Python parts: editing models, picking, metric mapping, dry run, CLI errors.

Expected kept vertices and edges are computed by brute force with Python sets; the
browser side is tests/test_editor_browser.py.
"""

from __future__ import annotations

import itertools
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import REPO
from vessel4d.editor import CurationModel, EditError, RoiModel
from vessel4d.editor.dryrun import _job_table, dry_run
from vessel4d.editor.picking import (in_rectangle, pick_edge, pick_sphere, pick_vertex, project,
                                     quaternion_matrix, ray_point_distance, ray_segment_distance)
from vessel4d.editor.trial_data import (GREY, FrameValues, colour_map, load_frame_values,
                                        load_graph, vertex_and_edge_values)
from vessel4d.errors import InputError
from vessel4d.graph import Curation, apply_curation
from vessel4d.io.regions import (Roi, read_curation, read_rois, vertex_set_roi, write_curation,
                                 write_rois)


# ---------------------------------------------------------------------- helpers


def grid(nx=5, ny=4, nz=3):
    """Unit grid vertices and axis-neighbour edges (i < j, sorted)."""
    coords = list(itertools.product(range(nx), range(ny), range(nz)))
    index = {c: n for n, c in enumerate(coords)}
    edges = set()
    for c, n in index.items():
        for d in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
            m = index.get(tuple(a + b for a, b in zip(c, d)))
            if m is not None:
                edges.add((n, m))
    return np.array(coords, dtype=float), np.array(sorted(edges), dtype=np.int64)


def brute(points, edges, removed_vertices=(), removed_edges=(), keep=lambda p: True):
    """Kept vertex indices and kept edges (as uncurated index pairs)."""
    gone = set(removed_vertices)
    kept = [k for k in range(len(points)) if k not in gone and keep(points[k])]
    kept_set = set(kept)
    dropped = {tuple(edges[e]) for e in removed_edges}
    kept_edges = {(i, j) for i, j in edges.tolist()
                  if i in kept_set and j in kept_set and (i, j) not in dropped}
    return kept, kept_edges


def applied(points, edges, curation):
    """What the workflow's curate stage keeps: vertex indices and uncurated edge pairs."""
    result = apply_curation(points, edges, curation)
    return (result.kept_vertices.tolist(),
            {tuple(e) for e in result.kept_vertices[result.edges].tolist()})


def shown(model):
    """What the model shows as kept."""
    kept = np.flatnonzero(~model.vertex_removed_mask()).tolist()
    return kept, {tuple(e) for e in model.edges[~model.edge_removed_mask()].tolist()}


def round_trip(tmp_path, curation):
    path = tmp_path / "curation.yaml"
    write_curation(path, curation)
    return read_curation(path)


# ------------------------------------------------------------ delete / restore


def test_delete_clusters_and_edges_matches_brute_force_and_round_trips(tmp_path):
    points, edges = grid()
    model = CurationModel(points, edges)
    model.select(vertices=[0, 7], edges=[10])
    model.select(vertices=[33], mode="add")
    assert model.delete_selected()
    assert model.selected_vertices == frozenset() and model.selected_edges == frozenset()
    expected = brute(points, edges, [0, 7, 33], [10])
    assert shown(model) == expected
    curation = model.to_curation()
    np.testing.assert_array_equal(curation.remove_clusters, points[[0, 7, 33]])
    np.testing.assert_array_equal(curation.remove_edges, points[edges[[10]]])
    assert applied(points, edges, curation) == expected
    assert applied(points, edges, round_trip(tmp_path, curation)) == expected
    model.verify(curation)
    s = model.summary()
    assert (s["clusters_deleted"], s["edges_deleted"], s["vertices_removed"]) == (3, 1, 3)
    assert s["edges_removed"] == len(edges) - len(expected[1])


def test_select_modes():
    points, edges = grid()
    model = CurationModel(points, edges)
    model.select(vertices=[1, 2])
    model.select(vertices=[2, 3], mode="toggle")
    assert model.selected_vertices == {1, 3}
    model.select(vertices=[4], edges=[5], mode="add")
    assert model.selected_vertices == {1, 3, 4} and model.selected_edges == {5}
    model.select(vertices=[9])
    assert model.selected_vertices == {9} and model.selected_edges == frozenset()
    with pytest.raises(EditError, match="does not have"):
        model.select(vertices=[len(points)])
    with pytest.raises(ValueError, match="mode"):
        model.select(vertices=[1], mode="xor")
    model.clear_selection()
    assert not model.selected_vertices


def test_restore_selected_undeletes_but_not_crop():
    points, edges = grid()
    model = CurationModel(points, edges)
    model.select(vertices=[0, 59])           # 59 = (4, 3, 2), cropped below
    model.delete_selected()
    model.set_crop_box([-1, -1, -1], [3.5, 5, 5])
    model.select(vertices=[0, 59])
    assert model.restore_selected()
    keep_box = lambda p: p[0] <= 3.5
    assert shown(model) == brute(points, edges, keep=keep_box)
    assert model.state.removed_vertices == frozenset()
    assert bool(model.vertex_removed_mask()[59])        # still cropped


def test_nothing_selected_is_not_an_edit():
    points, edges = grid()
    model = CurationModel(points, edges)
    assert not model.delete_selected()
    assert not model.can_undo


# ------------------------------------------------------------------ undo/redo


def test_undo_redo_walks_the_full_history_and_a_new_edit_drops_redo():
    points, edges = grid()
    model = CurationModel(points, edges)
    states = [model.state]
    model.select(vertices=[5]); model.delete_selected(); states.append(model.state)
    model.select(edges=[3]); model.delete_selected(); states.append(model.state)
    model.set_crop_box([-1, -1, -1], [3, 9, 9]); states.append(model.state)
    model.add_crop_plane([0, 0, 0.5], [0, 0, 1]); states.append(model.state)
    for k in range(len(states) - 1, 0, -1):
        assert model.state == states[k]
        assert model.undo()
    assert model.state == states[0] and not model.can_undo and not model.undo()
    assert shown(model) == brute(points, edges)
    for k in range(1, len(states)):
        assert model.redo()
        assert model.state == states[k]
    assert not model.can_redo and not model.redo()
    model.undo(); model.undo()
    assert model.state == states[2] and model.can_redo
    model.select(vertices=[11]); model.delete_selected()
    assert not model.can_redo
    assert model.state.removed_vertices == {5, 11} and model.state.crop_box is None
    expected = brute(points, edges, [5, 11], [3])
    assert shown(model) == expected == applied(points, edges, model.to_curation())


# ----------------------------------------------------------------------- crops


def test_crop_box_and_planes_match_brute_force(tmp_path):
    points, edges = grid()
    model = CurationModel(points, edges)
    model.set_crop_box([0.5, -1, -1], [9, 2.5, 9])
    model.add_crop_plane([0, 0, 1.5], [0, 0, -1])      # keep z <= 1.5
    keep = lambda p: 0.5 <= p[0] and p[1] <= 2.5 and p[2] <= 1.5
    expected = brute(points, edges, keep=keep)
    assert shown(model) == expected
    assert applied(points, edges, round_trip(tmp_path, model.to_curation())) == expected
    assert model.summary()["vertices_cropped"] == len(points) - len(expected[0])
    assert model.clear_crop_box() and model.state.crop_box is None
    assert model.clear_crop_planes()
    assert shown(model) == brute(points, edges)


def test_refused_crops_leave_the_state_unchanged():
    points, edges = grid()
    model = CurationModel(points, edges)
    with pytest.raises(EditError, match="removes no vertex"):
        model.set_crop_box([-1, -1, -1], [10, 10, 10])
    with pytest.raises(EditError, match="below max"):
        model.set_crop_box([0, 0, 2], [4, 3, 2])
    with pytest.raises(EditError, match="every vertex"):
        model.set_crop_box([10, 10, 10], [11, 11, 11])
    with pytest.raises(EditError, match="non-zero"):
        model.add_crop_plane([0, 0, 0], [0, 0, 0])
    with pytest.raises(EditError, match="removes no vertex"):
        model.add_crop_plane([-1, 0, 0], [1, 0, 0])
    assert not model.can_undo and shown(model) == brute(points, edges)


def test_removing_every_vertex_or_edge_is_refused():
    points = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    edges = np.array([[0, 1], [1, 2]])
    model = CurationModel(points, edges)
    model.select(vertices=[0, 1, 2])
    with pytest.raises(EditError, match="every vertex"):
        model.delete_selected()
    model.select(vertices=[1])
    with pytest.raises(EditError, match="every edge"):
        model.delete_selected()
    assert not model.can_undo


# ----------------------------------------------------------------- suggestions


def _curation(points, edges, vertices=(), edge_rows=(), **kw):
    return Curation(remove_clusters=points[list(vertices)].reshape(-1, 3),
                    remove_edges=points[edges[list(edge_rows)]].reshape(-1, 2, 3),
                    source="suggested.yaml", **kw)


def test_initial_curation_is_the_start_and_suggestions_exclude_it(tmp_path):
    points, edges = grid()
    initial = round_trip(tmp_path, _curation(points, edges, [3], [20]))
    suggested = _curation(points, edges, [3, 8, 9], [20, 21])
    model = CurationModel(points, edges, initial=initial, suggested=suggested)
    assert not model.can_undo
    assert model.state.removed_vertices == {3} and model.state.removed_edges == {20}
    assert model.state.pending_vertices == {8, 9} and model.state.pending_edges == {21}
    assert np.flatnonzero(model.suggested_vertex_mask()).tolist() == [8, 9]
    assert model.has_pending
    # Suggestions are not removals until accepted.
    assert shown(model) == brute(points, edges, [3], [20])
    assert applied(points, edges, model.to_curation()) == brute(points, edges, [3], [20])


def test_accept_and_reject_selected_then_all_with_undo():
    points, edges = grid()
    suggested = _curation(points, edges, [8, 9, 10], [40, 41])
    model = CurationModel(points, edges, suggested=suggested)
    model.select(vertices=[9, 30], edges=[41])      # 30 is not suggested: ignored
    assert model.accept_suggestions(selected_only=True)
    assert model.state.removed_vertices == {9} and model.state.removed_edges == {41}
    assert model.state.pending_vertices == {8, 10} and model.state.pending_edges == {40}
    model.select(vertices=[8])
    assert model.reject_suggestions(selected_only=True)
    assert model.state.pending_vertices == {10}
    assert model.accept_suggestions()
    assert not model.has_pending
    expected = brute(points, edges, [9, 10], [40, 41])
    assert shown(model) == expected == applied(points, edges, model.to_curation())
    model.undo()                                   # back to pending {10}, {40}
    assert model.state.pending_vertices == {10} and model.state.pending_edges == {40}
    assert model.reject_suggestions()
    assert not model.has_pending and shown(model) == brute(points, edges, [9], [41])
    model.undo(); model.undo(); model.undo()
    assert model.state.pending_vertices == {8, 9, 10} and not model.can_undo


def test_suggested_crops_accept_as_a_whole_and_boxes_intersect(tmp_path):
    points, edges = grid()
    suggested = Curation(crop_box=np.array([[-1.0, -1, -1], [3.5, 9, 9]]),
                         crop_planes=np.array([[[0.0, 0, 0.5], [0, 0, 1]]]), source="s.yaml")
    model = CurationModel(points, edges, suggested=suggested)
    outside = [k for k, p in enumerate(points) if p[0] > 3.5 or p[2] < 0.5]
    assert np.flatnonzero(model.suggested_vertex_mask()).tolist() == outside
    model.set_crop_box([0.5, -1, -1], [9, 9, 9])
    model.select(vertices=outside)
    assert not model.accept_suggestions(selected_only=True)   # crops only as a whole
    assert model.accept_suggestions()
    assert model.state.crop_box == ((0.5, -1.0, -1.0), (3.5, 9.0, 9.0))
    keep = lambda p: 0.5 <= p[0] <= 3.5 and p[2] >= 0.5
    expected = brute(points, edges, keep=keep)
    assert shown(model) == expected
    assert applied(points, edges, round_trip(tmp_path, model.to_curation())) == expected


def test_a_curation_that_does_not_match_the_graph_names_its_file(tmp_path):
    points, edges = grid()
    path = tmp_path / "old.yaml"
    path.write_text("remove_clusters:\n  - [50.0, 0.0, 0.0]\n")
    with pytest.raises(InputError, match="old.yaml.*remove_clusters entry #0"):
        CurationModel(points, edges, initial=read_curation(path))


def test_verify_catches_positions_the_rounding_would_confuse():
    points = np.array([[0.00002, 0, 0], [0.00004, 0, 0], [1, 0, 0], [2, 0, 0]])
    edges = np.array([[0, 2], [1, 2], [2, 3]])
    model = CurationModel(points, edges)
    model.select(vertices=[1])
    model.delete_selected()
    model.verify(model.to_curation())               # exact positions: fine
    rounded = model.to_curation()
    rounded = Curation(remove_clusters=np.round(rounded.remove_clusters, 4))
    with pytest.raises(EditError, match="same vertices"):
        model.verify(rounded)


# ---------------------------------------------------------------------- ROIs


def test_roi_model_add_update_delete_undo_and_round_trip(tmp_path):
    start = [Roi("R1", "centre", (0.0, 0.0, 0.0), 3.0)]
    model = RoiModel(start, default_radius_mm=2.0)
    assert model.add([1, 2, 3]) == 1 and model.selected == 1
    assert model.rois[1] == Roi("R2", "R2", (1.0, 2.0, 3.0), 2.0)
    model.add([4, 5, 6], radius_mm=1.5, name="M1", label="M1 mid")
    assert model.update(1, name="R7", label="distal", radius_mm=2.5, center_mm=[1, 1, 1])
    assert model.rois[1] == Roi("R7", "distal", (1.0, 1.0, 1.0), 2.5)
    assert not model.update(1, radius_mm=2.5)       # no change: not an edit
    for bad, message in ((dict(name="M1"), "already used"), (dict(name="a b"), "letters"),
                         (dict(radius_mm=0.0), "positive"), (dict(name="-x"), "start")):
        with pytest.raises(EditError, match=message):
            model.update(1, **bad)
    model.select(2)
    assert model.delete(2) and model.selected == 1
    path = tmp_path / "rois.yaml"
    write_rois(path, model.to_rois())
    assert read_rois(path) == [Roi("R1", "centre", (0.0, 0.0, 0.0), 3.0),
                               Roi("R7", "distal", (1.0, 1.0, 1.0), 2.5)]
    assert model.undo() and len(model.rois) == 3
    assert model.undo() and model.rois[1].name == "R2"
    assert model.undo() and model.undo() and model.rois == tuple(start)
    assert not model.can_undo and model.selected == 0
    assert model.redo() and len(model.rois) == 2
    assert model.next_name() == "R3"


def test_roi_names_the_model_accepts_read_back(tmp_path):
    model = RoiModel()
    for k, name in enumerate(["A", "r_2", "M1.left", "9-x"]):
        model.add([k, 0, 0], name=name)
    path = tmp_path / "rois.yaml"
    write_rois(path, model.to_rois())
    assert [r.name for r in read_rois(path)] == ["A", "r_2", "M1.left", "9-x"]
    for name in ["_a", "a/b", "ä"]:
        with pytest.raises(EditError):
            model.add([0, 0, 0], name=name)
        (tmp_path / "bad.yaml").write_text(
            f"rois:\n  - {{name: '{name}', center_mm: [0, 0, 0], radius_mm: 1}}\n")
        with pytest.raises(InputError):
            read_rois(tmp_path / "bad.yaml")


def _grid_index(x, y, z, ny=4, nz=3):
    """Index of grid()'s vertex (x, y, z)."""
    return (x * ny + y) * nz + z


def test_vertex_set_add_and_toggle_keep_the_listed_positions_in_order():
    points, _ = grid()
    model = RoiModel(rest_positions=points)
    a, b, c, d = (_grid_index(*p) for p in ((0, 1, 0), (0, 2, 1), (0, 3, 1), (1, 0, 0)))
    assert model.add_vertex_set(points[[a, b, a]], name="B1", label="benchtop",
                                tolerance_mm=0.25) == 0
    roi = model.rois[0]
    assert model.selected == 0 and roi.is_vertex_set
    assert roi.vertices_mm == ((0.0, 1.0, 0.0), (0.0, 2.0, 1.0))      # the repeat kept once
    assert roi.center_mm == (0.0, 1.5, 0.5) and roi.tolerance_mm == 0.25
    assert roi.radius_mm == pytest.approx(np.sqrt(0.5))               # half of |a - b|
    assert model.members(0).tolist() == sorted([a, b])
    assert model.toggle_vertices(0, [b, c, d])                        # b out, c and d in
    assert model.rois[0].vertices_mm == ((0.0, 1.0, 0.0), (0.0, 3.0, 1.0), (1.0, 0.0, 0.0))
    assert model.members(0).tolist() == sorted([a, c, d])
    assert not model.add_vertices(0, [c])                             # already in: no edit
    assert model.remove_vertices(0, [a])
    assert model.rois[0].vertices_mm == ((0.0, 3.0, 1.0), (1.0, 0.0, 0.0))
    np.testing.assert_allclose(model.rois[0].center_mm, (0.5, 1.5, 0.5))
    assert model.rois[0].name == "B1" and model.rois[0].label == "benchtop"


def test_vertex_set_from_a_file_keeps_its_digits_and_drops_only_what_is_removed():
    points, _ = grid()
    a, b = _grid_index(2, 1, 1), _grid_index(2, 2, 1)
    listed = points[[a, b, b]] + [[0.1, 0, 0], [0, -0.2, 0], [0, 0, 0.3]]  # two name b
    start = vertex_set_roi("B1", listed, tolerance_mm=0.4)
    model = RoiModel([start], rest_positions=points)
    assert model.members(0).tolist() == [a, b] and model.unmatched(0).tolist() == []
    assert model.remove_vertices(0, [b])                              # both of b's go
    assert model.rois[0].vertices_mm == ((2.1, 1.0, 1.0),)
    assert model.add_vertices(0, [b])                                 # b's exact position
    assert model.rois[0].vertices_mm == ((2.1, 1.0, 1.0), (2.0, 2.0, 1.0))
    far = RoiModel([vertex_set_roi("F", [[2.0, 1.0, 1.0], [9.0, 9.0, 9.0]])],
                   rest_positions=points)
    assert far.unmatched(0).tolist() == [1] and far.members(0).tolist() == [a]


def test_box_and_click_select_vertices_with_a_known_camera():
    # Identity rotation: the camera looks along +z with x right and y down (viser's
    # OpenCV convention), from (2, 1.5, -10); tan(30 deg) = 0.577 with a 60 deg fov:
    # u = 0.5 + (x - 2) / (2 * depth * 0.577), v = 0.5 + (y - 1.5) / (2 * depth * 0.577).
    positions = np.array([[2.0, 1.5, 0],       # u = v = 0.5: in
                          [0, 0, 0],           # u = 0.327, v = 0.370: in
                          [3, 1.5, 0],         # u = 0.587: right of the box
                          [2, 3, 0],           # v = 0.630: below it
                          [2, 1.5, -20],       # behind the camera
                          [1, 1, 5]])          # depth 15: u = 0.442, v = 0.471: in
    camera = dict(position=[2.0, 1.5, -10.0], wxyz=[1.0, 0, 0, 0], fov_rad=np.radians(60),
                  aspect=1.0)
    model = RoiModel([Roi("S", "S", (3.0, 1.5, 0.0), 0.5)], rest_positions=positions)
    inside = model.box_vertices((0.3, 0.3), (0.52, 0.52), **camera)
    assert inside.tolist() == [0, 1, 5]
    assert model.box_vertices((0.0, 0.0), (0.4, 1.0), **camera).tolist() == [1]
    # Nothing (or a sphere) selected: the box starts a vertex set of what it holds.
    model.select(0)
    assert model.edit_selected_vertices(inside, mode="add")
    assert model.selected == 1 and model.rois[1].name == "R1"
    assert model.rois[1].vertices_mm == ((2.0, 1.5, 0.0), (0.0, 0.0, 0.0), (1.0, 1.0, 5.0))
    assert model.edit_selected_vertices([1], mode="remove")
    assert model.members(1).tolist() == [0, 5]
    # A click along +z through x = 2, y = 1.5 names the front vertex, 4 is behind it.
    assert model.pick_vertex([2, 1.5, -10], [0, 0, 1], radius_mm=0.1) == 0
    assert model.pick_vertex([2, 2.5, -10], [0, 0, 1], radius_mm=0.1) is None
    assert model.edit_selected_vertices([0], mode="toggle")
    assert model.members(1).tolist() == [5]
    # Shift+click: a vertex set by one of its vertices, else the sphere the ray enters.
    assert model.roi_at([1, 1, -10], [0, 0, 1], radius_mm=0.1) == 1
    assert model.roi_at([3, 1.7, -10], [0, 0, 1], radius_mm=0.1) == 0
    assert model.roi_at([0, 0, -10], [0, 0, 1], radius_mm=0.1) is None    # 1 is no member


def test_vertex_set_edits_undo_and_redo():
    points, _ = grid()
    model = RoiModel([Roi("S", "sphere", tuple(points[_grid_index(2, 2, 1)]), 1.0)],
                     rest_positions=points)
    states = [model.rois]
    model.add_vertex_set(points[[0, 1]], name="B"); states.append(model.rois)
    model.toggle_vertices(1, [1, 2, 3]); states.append(model.rois)
    model.update(1, label="benchtop", tolerance_mm=0.3); states.append(model.rois)
    assert model.to_vertex_set(0); states.append(model.rois)
    assert model.to_sphere(1); states.append(model.rois)
    centre = _grid_index(2, 2, 1)
    neighbours = sorted(_grid_index(*p) for p in
                        ((2, 2, 1), (1, 2, 1), (3, 2, 1), (2, 1, 1), (2, 3, 1), (2, 2, 0),
                         (2, 2, 2)))
    assert centre in neighbours and model.members(0).tolist() == neighbours
    assert states[3][1].vertices_mm == tuple(map(tuple, points[[0, 2, 3]].tolist()))
    assert states[3][1].label == "benchtop" and states[3][1].tolerance_mm == 0.3
    assert states[5][1] == Roi("B", "benchtop", states[3][1].center_mm,
                               states[3][1].radius_mm)
    for k in range(len(states) - 1, 0, -1):
        assert model.rois == states[k] and model.undo()
    assert model.rois == states[0] and not model.can_undo
    for k in range(1, len(states)):
        assert model.redo() and model.rois == states[k]
    assert not model.can_redo
    model.undo(); model.undo()
    model.remove_vertices(1, [2])                  # a new edit drops the redo branch
    assert not model.can_redo and model.members(1).tolist() == [0, 3]


def test_invalid_vertex_set_edits_are_refused_and_change_nothing():
    points, _ = grid()
    model = RoiModel([Roi("S", "S", (0.0, 0.0, 0.0), 1.0)], rest_positions=points)
    model.add_vertex_set(points[[5, 6]], name="B")
    before, history = model.rois, model.can_redo
    refused = [
        (lambda: model.add_vertex_set(np.zeros((0, 3))), "at least one vertex"),
        (lambda: model.add_vertex_set([[0.0, np.nan, 0.0]]), "finite"),
        (lambda: model.add_vertex_set([[0.0, 0.0]]), "triples"),
        (lambda: model.add_vertex_set([[0.0, 0.0, 0.0]], tolerance_mm=0.0), "positive"),
        (lambda: model.add_vertex_set([[0.0, 0.0, 0.0]], tolerance_mm=True), "positive"),
        (lambda: model.add_vertex_set([[0.0, 0.0, 0.0]], tolerance_mm=np.inf), "positive"),
        (lambda: model.add_vertex_set([[0.5, 0.5, 0.5]]), "0.866 mm from the nearest"),
        (lambda: model.add_vertex_set([[0.0, 0.0, 0.0]], name="B"), "already used"),
        (lambda: model.update(1, radius_mm=2.0), "vertex set: its centre and radius"),
        (lambda: model.update(1, center_mm=[0, 0, 0]), "vertex set"),
        (lambda: model.update(1, tolerance_mm=-1.0), "positive"),
        (lambda: model.update(1, name="S"), "already used"),
        (lambda: model.update(0, tolerance_mm=0.2), "vertex sets only"),
        (lambda: model.add_vertices(0, [1]), "is a sphere"),
        (lambda: model.add_vertices(1, [len(points)]), "has no vertex"),
        (lambda: model.add_vertices(1, [0.5]), "indices"),
        (lambda: model.remove_vertices(1, [5, 6]), "no vertex"),
        (lambda: model.toggle_vertices(1, [5, 6]), "no vertex"),
        (lambda: model.toggle_vertices(7, [5]), "no ROI"),
    ]
    for edit, message in refused:
        with pytest.raises(EditError, match=message):
            edit()
            pytest.fail(f"not refused: {message}")
        assert model.rois == before and model.can_redo == history
    # The panel echoes a vertex set's own centre and radius: not a change, not refused.
    roi = model.rois[1]
    assert not model.update(1, radius_mm=roi.radius_mm, center_mm=roi.center_mm)
    model.select(0)
    with pytest.raises(EditError, match="select a vertex-set ROI"):
        model.edit_selected_vertices([1], mode="remove")
    with pytest.raises(ValueError, match="mode"):
        model.edit_selected_vertices([1], mode="xor")
    with pytest.raises(EditError, match="rest positions"):
        RoiModel([roi]).members(0)                 # no graph: no vertex to name
    assert model.rois == before


def test_roi_model_with_spheres_and_vertex_sets_round_trips(tmp_path):
    points, _ = grid()
    rest = points * 0.5 + [0.1234, -2.5, 7.0]      # 4 decimals: written as they are
    model = RoiModel([Roi("R1", "proximal", (1.0, -2.0, 7.5), 1.5)], rest_positions=rest)
    model.add_vertex_set(rest[[4, 9, 30]], name="B1", label="benchtop", tolerance_mm=0.25)
    model.add(rest[40], radius_mm=0.75)
    path = tmp_path / "rois.yaml"
    write_rois(path, model.to_rois(), header="test")
    back = read_rois(path)
    assert back == model.to_rois() == list(model.rois)
    assert back[1].vertices_mm == tuple(map(tuple, rest[[4, 9, 30]].tolist()))
    assert [r.is_vertex_set for r in back] == [False, True, False]
    assert RoiModel(back, rest_positions=rest).members(1).tolist() == [4, 9, 30]
    text = path.read_text()
    assert "vertices_mm" in text and "tolerance_mm: 0.25" in text
    # Unrounded positions: to_rois(decimals=4) is what read_rois reads back.
    jitter = rest + np.random.default_rng(0).normal(scale=1e-6, size=rest.shape)
    fine = RoiModel([Roi("R1", "x", (1.000012345, 0.0, 0.0), 1.234567)], rest_positions=jitter)
    fine.add_vertex_set(jitter[[2, 3]], tolerance_mm=0.123456)
    write_rois(path, fine.to_rois())
    assert read_rois(path) == fine.to_rois(decimals=4) != fine.to_rois()
    fine.verify(fine.to_rois(decimals=4))


def test_verify_catches_vertex_positions_the_rounding_would_confuse():
    points = np.array([[0.00002, 0, 0], [0.00004, 0, 0], [1, 0, 0]])
    model = RoiModel(rest_positions=points)
    model.add_vertex_set(points[[1, 2]])
    model.verify(model.to_rois())
    with pytest.raises(EditError, match="same vertices"):
        model.verify(model.to_rois(decimals=4))      # 0.0 is nearer vertex 0
    with pytest.raises(EditError, match="not the model's"):
        model.verify([])


# ------------------------------------------------------------------- picking


def test_quaternion_matrix_matches_scipy():
    quats = Rotation.random(20, random_state=1).as_quat()      # x, y, z, w
    for q in quats:
        wxyz = np.r_[q[3], q[:3]]
        np.testing.assert_allclose(quaternion_matrix(wxyz), Rotation.from_quat(q).as_matrix(),
                                   atol=1e-12)


def test_pick_vertex_takes_the_front_one_within_the_radius():
    points = np.array([[0.0, 0, 5], [0.1, 0, 2], [0, 0, -1], [2, 0, 1]])
    origin, direction = [0, 0, 0], [0, 0, 2]
    assert pick_vertex(points, origin, direction, radius_mm=0.2) == 1
    assert pick_vertex(points, origin, direction, radius_mm=0.05) == 0   # 1 is 0.1 off
    assert pick_vertex(points[[2, 3]], origin, direction, radius_mm=0.5) is None  # behind/far
    distance, depth = ray_point_distance(points, origin, direction)
    np.testing.assert_allclose(distance, [0, 0.1, 1, 2])
    np.testing.assert_allclose(depth, [5, 2, -1, 1])


def test_ray_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(3)
    starts, ends = rng.normal(size=(40, 3)) * 3, rng.normal(size=(40, 3)) * 3
    ends[0] = starts[0]                                   # degenerate segment
    ends[1] = starts[1] + [0, 0, 1]                       # parallel to the ray
    origin, direction = np.array([0.2, -0.1, -8.0]), np.array([0.05, 0.02, 1.0])
    got = ray_segment_distance(starts, ends, origin, direction)
    d = direction / np.linalg.norm(direction)
    s = np.linspace(0, 1, 801)[:, None]
    for k in range(len(starts)):
        segment = starts[k] + s * (ends[k] - starts[k])
        rel = segment - origin
        along = np.clip(rel @ d, 0, None)
        brute_force = np.linalg.norm(rel - along[:, None] * d, axis=1).min()
        assert got[k] == pytest.approx(brute_force, abs=2e-3)
        assert got[k] <= brute_force + 1e-9


def test_pick_edge_nearest_within_radius():
    points = np.array([[-1.0, 0.3, 5], [1, 0.3, 5], [-1, 1, 3], [1, 1, 3]])
    edges = np.array([[0, 1], [2, 3]])
    assert pick_edge(points, edges, [0, 0, 0], [0, 0, 1], radius_mm=0.5) == 0
    assert pick_edge(points, edges, [0, 0, 0], [0, 0, 1], radius_mm=0.2) is None


def test_project_matches_a_look_at_pinhole_and_rectangle():
    # Camera at y = -10 looking at the origin, z up: OpenCV axes right=+x, down=-z, fwd=+y.
    columns = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T
    x, y, z, w = Rotation.from_matrix(columns).as_quat()
    fov, aspect = np.radians(60), 1.5
    points = np.array([[0.0, 0, 0], [1, 0, 0], [0, 0, 2], [0, -20, 0]])
    uv, depth = project(points, position=[0, -10, 0], wxyz=[w, x, y, z], fov_rad=fov,
                        aspect=aspect)
    half = np.tan(fov / 2)
    np.testing.assert_allclose(depth, [10, 10, 10, -10])
    np.testing.assert_allclose(uv[:3], [[0.5, 0.5], [0.5 + 1 / (20 * half * aspect), 0.5],
                                        [0.5, 0.5 - 2 / (20 * half)]])
    inside = in_rectangle(uv, depth, (0.45, 0.3), (0.6, 0.55))
    assert inside.tolist() == [True, True, True, False]
    assert in_rectangle(uv, depth, (0.51, 0.0), (1, 1)).tolist() == [False, True, False, False]


def test_pick_sphere_first_entered():
    centers = [[0.0, 0, 10], [0, 0, 5], [3, 0, 5]]
    assert pick_sphere(centers, [2.0, 1.0, 1.0], [0, 0, 0], [0, 0, 1]) == 1
    assert pick_sphere(centers, [2.0, 1.0, 1.0], [1.5, 0, 0], [0, 0, 1]) == 0
    assert pick_sphere(centers, [0.5, 0.5, 0.5], [0, 5, 0], [0, 0, 1]) is None
    assert pick_sphere([], [], [0, 0, 0], [0, 0, 1]) is None


# ------------------------------------------------------------ colours, values


def test_colour_map_and_values():
    rgb = colour_map(np.array([0.0, 2.0, np.nan, 5.0]), 2.0)
    from matplotlib import colormaps
    viridis = (colormaps["viridis"]([0.0, 1.0])[:, :3] * 255).round()
    np.testing.assert_array_equal(rgb[[0, 1, 3]], viridis[[0, 1, 1]])
    np.testing.assert_array_equal(rgb[2], GREY)
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    values = FrameValues(np.array([0.0, 0.1]),
                         np.array([[0, 0, 0, 0], [1.0, 3.0, np.nan, 2.0]]),
                         np.array([[0, 0, 0], [0.2, np.nan, 0.4]]), "scf")
    v, e, vmax = vertex_and_edge_values(values, 1, "displacement", edges)
    np.testing.assert_array_equal(v, [1, 3, np.nan, 2])
    np.testing.assert_array_equal(e, [2, np.nan, np.nan])
    assert vmax == 3.0
    v, e, vmax = vertex_and_edge_values(values, 1, "stress", edges)
    np.testing.assert_allclose(v, [0.2, 0.2, 0.4, 0.4])
    np.testing.assert_array_equal(e, [0.2, np.nan, 0.4])
    assert vmax == 0.4


@pytest.fixture(scope="module")
def curated_trial(tmp_path_factory, tube_npy):
    """graph.h5 (uncurated) and metrics.h5 of a curated tube example."""
    from vessel4d import stages

    out = tmp_path_factory.mktemp("editor_trial")
    traj = out / "trajectories.h5"
    stages.import_trajectories(tube_npy, traj, source_format="npy-xyzrgb", fps=20.0)
    stages.cluster_trajectories(traj, out / "clusters.h5")
    stages.build_graph(traj, out / "clusters.h5", out / "graph.h5")
    graph = load_graph(out / "graph.h5")
    removed_vertices, removed_edge = [0, 17, 40], 100
    curation = Curation(remove_clusters=graph.positions[removed_vertices],
                        remove_edges=graph.positions[graph.edges[[removed_edge]]])
    write_curation(out / "curation.yaml", curation)
    stages.curate_graph(out / "graph.h5", out / "graph_curated.h5",
                        curation=out / "curation.yaml")
    stages.track_graph(traj, out / "clusters.h5", out / "graph_curated.h5", out / "tracks.h5")
    rois = out / "rois.yaml"
    rois.write_text("rois:\n  - {name: A, center_mm: [0, 0, 0], radius_mm: 6}\n")
    stages.compute_metrics(out / "tracks.h5", rois, out / "metrics.h5", out / "metrics.csv",
                           out / "summary.csv")
    return out, graph, removed_vertices, removed_edge


def test_metrics_are_mapped_to_graph_vertices_and_edges(curated_trial):
    from vessel4d.io import read_artifact

    out, graph, removed_vertices, removed_edge = curated_trial
    values = load_frame_values(out / "metrics.h5", graph)
    metrics = read_artifact(out / "metrics.h5", "metrics")
    kept_v, kept_e = brute(graph.positions, graph.edges, removed_vertices, [removed_edge])
    nan_v = np.flatnonzero(np.isnan(values.displacement_mm[0])).tolist()
    assert nan_v == removed_vertices
    np.testing.assert_array_equal(values.displacement_mm[:, kept_v],
                                  metrics["scf/vertex_displacement_mm"])
    finite_e = {tuple(graph.edges[e]) for e in
                np.flatnonzero(np.isfinite(values.stress_abs_mpa[0]))}
    assert finite_e == kept_e
    # Curated edge (a, b) in metrics order is uncurated (kept_v[a], kept_v[b]).
    row = {tuple(e): k for k, e in enumerate(graph.edges.tolist())}
    order = [row[(kept_v[a], kept_v[b])] for a, b in metrics["edges"].tolist()]
    np.testing.assert_allclose(values.stress_abs_mpa[:, order],
                               np.abs(metrics["scf/edge_stress_mpa"]))
    assert values.n_frames == len(metrics["time_s"])
    assert load_frame_values(out / "missing.h5", graph) is None


def test_editor_model_on_a_real_graph_matches_the_curate_stage(curated_trial, tmp_path):
    from vessel4d.io import read_artifact
    from vessel4d import stages

    out, graph, removed_vertices, removed_edge = curated_trial
    model = CurationModel(graph.positions, graph.edges,
                          initial=read_curation(out / "curation.yaml"))
    assert model.state.removed_vertices == set(removed_vertices)
    assert model.state.removed_edges == {removed_edge}
    model.select(vertices=[5, 6])
    model.delete_selected()
    model.add_crop_plane([10.0, 0, 0], [-1.0, 0, 0])
    write_curation(tmp_path / "c.yaml", model.to_curation(), header="test")
    stages.curate_graph(out / "graph.h5", tmp_path / "curated.h5", curation=tmp_path / "c.yaml")
    curated = read_artifact(tmp_path / "curated.h5", "graph")
    kept, kept_edges = brute(graph.positions, graph.edges, removed_vertices + [5, 6],
                             [removed_edge], keep=lambda p: p[0] <= 10.0)
    np.testing.assert_array_equal(curated["rest_positions"], graph.positions[kept])
    assert {(kept[a], kept[b]) for a, b in curated["edges"].tolist()} == kept_edges
    assert curated.attrs["curated"]


# ------------------------------------------------------------------- dry run


DRY_RUN_OUTPUT = """Building DAG of jobs...
Job stats:
job           count
----------  -------
curate            1
track             1
all               1
total             3

Job stats:
job           count
----------  -------
curate            1

Reasons:
    (check individual jobs above for details)
    input files updated by another job:
        all, track
    set of input files has changed since last execution:
        curate
This was a dry-run (flag -n). The order of jobs does not reflect the order of execution.
"""


def test_job_table_parsing():
    table, rules = _job_table(DRY_RUN_OUTPUT)
    assert rules == ("curate", "track", "all")
    assert table.startswith("Job stats:") and "total             3" in table
    assert "set of input files has changed since last execution:\n        curate" in table
    assert "dry-run" not in table
    assert _job_table("Building DAG of jobs...\nNothing to be done.\n") == ("", ())


def test_dry_run_outside_a_workflow_is_a_message_not_an_error(tmp_path):
    result = dry_run(tmp_path, "config/config.yaml", timeout_s=120)
    assert not result.ok and "failed" in result.text and str(tmp_path) in result.text
    result = dry_run(tmp_path / "missing", "config/config.yaml", timeout_s=120)
    assert not result.ok and "could not run" in result.text


def test_dry_run_without_snakemake_says_so_and_runs_nothing(tmp_path, monkeypatch):
    import importlib.util

    import vessel4d.editor.dryrun as dryrun

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "snakemake" else real(name, *a))
    monkeypatch.setattr(dryrun.subprocess, "run", lambda *a, **k: pytest.fail("ran snakemake"))
    result = dry_run(tmp_path, "config/config.yaml")
    assert not result.ok and "Snakemake is not installed" in result.text


# ----------------------------------------------------------------------- CLI


def test_cli_editor_without_graph_says_run_snakemake_first(tmp_path):
    (tmp_path / "config").mkdir()
    for name in ("config.yaml", "sessions.tsv"):
        shutil.copy(REPO / "config" / name, tmp_path / "config" / name)
    config = tmp_path / "config" / "config.yaml"
    config.write_text(config.read_text().replace("config/trials.tsv", "config/t.tsv"))
    (tmp_path / "config" / "t.tsv").write_text(
        "trial\tcondition\tsource\tsource_format\tmm_per_unit\tfps\trois\tcuration\n"
        "tube_pull\tpull\tx.npy\tnpy-xyzrgb\t1.0\t20\t\t\n")
    for command in ("curate", "rois"):
        result = subprocess.run([sys.executable, "-m", "vessel4d.cli", command, "tube_pull",
                                 "--workdir", str(tmp_path), "--port", "0"],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 1, result.stderr
        assert "results/trials/tube_pull/graph.h5: graph not found" in result.stderr
        assert "run snakemake" in result.stderr and "Traceback" not in result.stderr
    result = subprocess.run([sys.executable, "-m", "vessel4d.cli", "curate", "nosuch",
                             "--workdir", str(tmp_path)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 1 and "no trial 'nosuch'" in result.stderr
