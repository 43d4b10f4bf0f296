"""Tests of vessel4d.graph.apply_curation (position-keyed curation of the t = 0 graph).

Expected kept vertices and re-indexed edges are computed by brute force with
Python sets and dicts.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from vessel4d.errors import InputError
from vessel4d.graph import Curation, CurationResult, apply_curation


# ---------------------------------------------------------------------- helpers


def grid_graph(nx=4, ny=3, nz=2, spacing=1.0):
    """Vertices on a regular grid, edges between axis neighbours (i < j, sorted)."""
    coords = list(itertools.product(range(nx), range(ny), range(nz)))
    index = {c: n for n, c in enumerate(coords)}
    points = np.array(coords, dtype=float) * spacing
    edges = set()
    for c, n in index.items():
        for d in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
            m = index.get((c[0] + d[0], c[1] + d[1], c[2] + d[2]))
            if m is not None:
                edges.add((min(n, m), max(n, m)))
    return points, np.array(sorted(edges), dtype=np.int64)


def brute_curate(points, edges, removed_vertices=(), removed_edges=(), keep_fn=None):
    K = len(points)
    keep = [k not in set(removed_vertices) and (keep_fn is None or keep_fn(points[k]))
            for k in range(K)]
    kept = [k for k in range(K) if keep[k]]
    new = {k: n for n, k in enumerate(kept)}
    dropped = {tuple(sorted(e)) for e in removed_edges}
    out = sorted((new[i], new[j]) for i, j in edges.tolist()
                 if keep[i] and keep[j] and (i, j) not in dropped)
    return kept, out


def check(result, kept, edges):
    assert isinstance(result, CurationResult)
    assert result.kept_vertices.tolist() == kept
    assert [tuple(r) for r in np.asarray(result.edges).tolist()] == edges
    assert np.all(np.diff(result.kept_vertices) > 0)
    if len(result.edges):
        assert np.all(result.edges[:, 0] < result.edges[:, 1])
    assert isinstance(result.summary, dict)


# ---------------------------------------------------------------- remove clusters


def test_remove_cluster_by_position_within_tolerance():
    points, edges = grid_graph()
    target = 7
    cur = Curation(remove_clusters=np.array([points[target] + [0.2, -0.15, 0.1]]))
    res = apply_curation(points, edges, cur)
    check(res, *brute_curate(points, edges, removed_vertices=[target]))
    assert target not in res.kept_vertices.tolist()
    assert len(res.kept_vertices) == len(points) - 1


def test_remove_several_clusters_reindexes_edges():
    points, edges = grid_graph(5, 4, 2)
    targets = [0, 9, 17, 33]
    rng = np.random.default_rng(0)
    positions = points[targets] + rng.uniform(-0.2, 0.2, size=(4, 3))
    res = apply_curation(points, edges, Curation(remove_clusters=positions))
    check(res, *brute_curate(points, edges, removed_vertices=targets))
    # every kept edge maps back to an original edge between the same vertices
    original = {tuple(e) for e in edges.tolist()}
    for i, j in res.edges.tolist():
        a, b = res.kept_vertices[i], res.kept_vertices[j]
        assert (min(a, b), max(a, b)) in original


def test_remove_cluster_tolerance_boundary_inclusive():
    points, edges = grid_graph()
    at_tol = points[5] + [0.0, 0.0, 0.25]  # exactly 0.25 mm away
    res = apply_curation(points, edges, Curation(remove_clusters=np.array([at_tol]),
                                                 tolerance_mm=0.25))
    check(res, *brute_curate(points, edges, removed_vertices=[5]))


def test_remove_cluster_outside_tolerance_raises_naming_entry():
    points, edges = grid_graph(spacing=3.0)
    good = points[2] + 0.1
    bad = points[4] + np.array([0.0, 0.0, 0.8])  # 0.8 mm > 0.5 mm from the nearest vertex
    cur = Curation(remove_clusters=np.array([good, bad]), source="my_curation.yaml")
    with pytest.raises(InputError, match=r"my_curation\.yaml.*remove_clusters.*#1") as info:
        apply_curation(points, edges, cur)
    assert "0.8" in str(info.value)  # it reports the distance
    assert isinstance(info.value, ValueError)
    # the same entry with a larger tolerance matches
    ok = Curation(remove_clusters=np.array([good, bad]), tolerance_mm=1.0)
    check(apply_curation(points, edges, ok),
          *brute_curate(points, edges, removed_vertices=[2, 4]))


# ------------------------------------------------------------------- remove edges


@pytest.mark.parametrize("reverse", [False, True])
def test_remove_edge_by_endpoint_positions_either_order(reverse):
    points, edges = grid_graph()
    i, j = map(int, edges[5])
    ends = np.array([points[i] + 0.1, points[j] - 0.1])
    if reverse:
        ends = ends[::-1]
    res = apply_curation(points, edges, Curation(remove_edges=ends[None]))
    check(res, *brute_curate(points, edges, removed_edges=[(i, j)]))
    assert res.kept_vertices.tolist() == list(range(len(points)))
    assert len(res.edges) == len(edges) - 1


def test_remove_several_edges_and_a_cluster():
    points, edges = grid_graph()
    drop = [tuple(map(int, edges[k])) for k in (0, 3, 10)]
    ends = np.array([[points[a], points[b]] for a, b in drop])
    ends[1] = ends[1][::-1]
    res = apply_curation(points, edges, Curation(remove_edges=ends,
                                                 remove_clusters=points[[20]]))
    check(res, *brute_curate(points, edges, removed_vertices=[20], removed_edges=drop))


def test_non_existent_edge_raises():
    points, edges = grid_graph()
    # vertices 0 and the far corner are both matched but are not joined by an edge
    far = len(points) - 1
    assert (0, far) not in {tuple(e) for e in edges.tolist()}
    cur = Curation(remove_edges=np.array([[points[0], points[far]]]), source="cur.json")
    with pytest.raises(InputError, match=r"cur\.json.*remove_edges"):
        apply_curation(points, edges, cur)


def test_edge_endpoint_matching_nothing_raises():
    points, edges = grid_graph(spacing=2.0)
    i, j = map(int, edges[0])
    cur = Curation(remove_edges=np.array([[points[i], points[j] + [0, 0, 0.9]]]))
    with pytest.raises(InputError, match="remove_edges"):
        apply_curation(points, edges, cur)


# ---------------------------------------------------------------------------- crop


def test_crop_box():
    points, edges = grid_graph()
    box = np.array([[0.5, -1.0, -1.0], [2.5, 5.0, 5.0]])  # keeps x in {1, 2}
    res = apply_curation(points, edges, Curation(crop_box=box))
    inside = lambda p: bool(np.all(p >= box[0]) and np.all(p <= box[1]))  # noqa: E731
    check(res, *brute_curate(points, edges, keep_fn=inside))
    assert set(points[res.kept_vertices, 0].tolist()) == {1.0, 2.0}


def test_crop_box_boundary_inclusive():
    points, edges = grid_graph()
    box = np.array([[1.0, 0.0, 0.0], [3.0, 2.0, 1.0]])  # drops x = 0 only
    res = apply_curation(points, edges, Curation(crop_box=box))
    check(res, *brute_curate(points, edges, keep_fn=lambda p: p[0] >= 1.0))


def test_crop_planes():
    points, edges = grid_graph()
    planes = np.array([
        [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]],    # keep x >= 1 (x = 1 on the plane is kept)
        [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]],   # keep y <= 1
    ])
    res = apply_curation(points, edges, Curation(crop_planes=planes))
    keep_fn = lambda p: p[0] >= 1.0 and p[1] <= 1.0  # noqa: E731
    check(res, *brute_curate(points, edges, keep_fn=keep_fn))


def test_crop_oblique_plane_brute_force():
    points, edges = grid_graph(5, 5, 3)
    point, normal = np.array([2.0, 2.0, 1.0]), np.array([1.0, -2.0, 0.5])
    res = apply_curation(points, edges, Curation(crop_planes=np.array([[point, normal]])))
    keep_fn = lambda p: sum((p[c] - point[c]) * normal[c] for c in range(3)) >= 0  # noqa: E731
    check(res, *brute_curate(points, edges, keep_fn=keep_fn))


def test_crop_box_and_planes_with_removals():
    points, edges = grid_graph(5, 4, 2)
    box = np.array([[0.0, 0.0, 0.0], [3.0, 3.0, 1.0]])  # drops x = 4
    planes = np.array([[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[0, 0.5, 0], [0, 1.0, 0]]])
    i, j = 0, 1
    assert (i, j) in {tuple(e) for e in edges.tolist()}
    cur = Curation(crop_box=box, crop_planes=planes, remove_clusters=points[[10]],
                   remove_edges=np.array([[points[j], points[i]]]))
    res = apply_curation(points, edges, cur)
    keep_fn = lambda p: p[0] <= 3.0 and p[1] >= 0.5  # noqa: E731
    check(res, *brute_curate(points, edges, removed_vertices=[10], removed_edges=[(i, j)],
                             keep_fn=keep_fn))


def test_crop_that_removes_nothing_raises():
    points, edges = grid_graph()
    with pytest.raises(InputError, match="crop"):
        apply_curation(points, edges, Curation(crop_box=np.array([[-1, -1, -1], [10, 10, 10]])))
    planes = np.array([[[-5.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    with pytest.raises(InputError, match="crop"):
        apply_curation(points, edges, Curation(crop_planes=planes))


def test_empty_curation_keeps_everything():
    points, edges = grid_graph()
    res = apply_curation(points, edges, Curation())
    check(res, list(range(len(points))), [tuple(e) for e in edges.tolist()])


def test_curation_removing_everything_raises():
    points, edges = grid_graph(2, 1, 1)  # two vertices, one edge
    with pytest.raises(InputError):
        apply_curation(points, edges, Curation(remove_clusters=points))
    with pytest.raises(InputError):
        apply_curation(points, edges, Curation(remove_edges=points[None]))
