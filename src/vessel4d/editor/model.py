"""Editing state of the curation editor: what is removed, suggested and selected.

The model works on vertex and edge INDICES of the uncurated t = 0 graph and turns
them into a position-keyed :class:`~vessel4d.graph.Curation` only when saving, so
``apply_curation(rest, edges, model.to_curation())`` removes exactly what the model
shows as removed (:meth:`CurationModel.verify` checks this before every save).

Every edit (delete, restore, crop, accepting or rejecting suggestions) replaces one
immutable :class:`CurationState`; undo and redo walk the list of states. The
selection is not part of the history: undoing a deletion does not re-select.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from vessel4d.errors import InputError
from vessel4d.graph.curation import Curation, apply_curation

Box = tuple[tuple[float, float, float], tuple[float, float, float]]
Plane = tuple[tuple[float, float, float], tuple[float, float, float]]


class EditError(ValueError):
    """An edit the model refuses (the message says why; the state is unchanged)."""


@dataclass(frozen=True)
class CurationState:
    """One point in the edit history.

    Attributes
    ----------
    removed_vertices, removed_edges : frozenset of int
        Vertices (clusters) and edges removed explicitly (indices into the
        uncurated graph).
    crop_box : Box or None
        ``((xmin, ymin, zmin), (xmax, ymax, zmax))`` in mm; vertices outside go.
    crop_planes : tuple of Plane
        ``(point, normal)`` in mm; vertices with ``(x - point) . normal < 0`` go.
    pending_vertices, pending_edges : frozenset of int
        Suggested removals not yet accepted or rejected.
    pending_crop_box : Box or None
    pending_crop_planes : tuple of Plane
        Suggested crops not yet accepted or rejected (accepted or rejected as a whole).
    """

    removed_vertices: frozenset = frozenset()
    removed_edges: frozenset = frozenset()
    crop_box: Box | None = None
    crop_planes: tuple = ()
    pending_vertices: frozenset = frozenset()
    pending_edges: frozenset = frozenset()
    pending_crop_box: Box | None = None
    pending_crop_planes: tuple = ()


def _as_box(box) -> Box:
    array = np.asarray(box, dtype=np.float64).reshape(2, 3)
    return (tuple(array[0].tolist()), tuple(array[1].tolist()))


def _as_plane(point, normal) -> Plane:
    return (tuple(np.asarray(point, float).reshape(3).tolist()),
            tuple(np.asarray(normal, float).reshape(3).tolist()))


def _inside(points: np.ndarray, box: Box | None, planes) -> np.ndarray:
    """(K,) bool: inside the box (if any) and on the kept side of every plane."""
    inside = np.ones(len(points), dtype=bool)
    if box is not None:
        lo, hi = np.asarray(box[0]), np.asarray(box[1])
        inside &= np.all((points >= lo) & (points <= hi), axis=1)
    for point, normal in planes:
        inside &= (points - np.asarray(point)) @ np.asarray(normal) >= 0
    return inside


@dataclass
class _History:
    states: list = field(default_factory=list)
    index: int = 0


class CurationModel:
    """Editable curation of a t = 0 graph.

    Parameters
    ----------
    rest_positions : ndarray, shape (K, 3)
        Vertex positions at t = 0 (mm) of the UNCURATED graph (``graph.h5``).
    edges : ndarray of int, shape (E, 2)
        Edge list of that graph.
    initial : Curation, optional
        The existing curation file; the editor starts from (and can undo nothing
        before) it.
    suggested : Curation, optional
        Automatic suggestions; the parts not already in ``initial`` are pending.
    tolerance_mm : float, optional
        Written as the curation's ``tolerance_mm``; default: ``initial``'s, else 0.5.

    Raises
    ------
    InputError
        When ``initial`` or ``suggested`` names a vertex or edge the graph does not
        have (the message names the file, as :func:`~vessel4d.graph.apply_curation`).
    """

    def __init__(self, rest_positions, edges, *, initial: Curation | None = None,
                 suggested: Curation | None = None, tolerance_mm: float | None = None):
        self.positions = np.asarray(rest_positions, dtype=np.float64).reshape(-1, 3)
        self.edges = np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1)
        if len(self.positions) == 0 or len(self.edges) == 0:
            raise InputError("the graph has no vertex or no edge: nothing to curate")
        self._tree = cKDTree(self.positions)
        self._edge_index = {(int(a), int(b)): e for e, (a, b) in enumerate(self.edges.tolist())}
        if tolerance_mm is None:
            tolerance_mm = initial.tolerance_mm if initial is not None else 0.5
        self.tolerance_mm = float(tolerance_mm)
        start = self._state_of(initial) if initial is not None else CurationState()
        if suggested is not None:
            wanted = self._state_of(suggested)
            start = replace(
                start,
                pending_vertices=wanted.removed_vertices - start.removed_vertices,
                pending_edges=wanted.removed_edges - start.removed_edges,
                pending_crop_box=(wanted.crop_box if wanted.crop_box != start.crop_box
                                  else None),
                pending_crop_planes=tuple(p for p in wanted.crop_planes
                                          if p not in start.crop_planes))
        self._history = _History([start], 0)
        self.selected_vertices: frozenset = frozenset()
        self.selected_edges: frozenset = frozenset()

    # ------------------------------------------------------------------ loading

    def _state_of(self, curation: Curation) -> CurationState:
        """Indices named by a position-keyed curation (validated as the workflow would)."""
        apply_curation(self.positions, self.edges, curation)   # raises with the file's name
        clusters = np.asarray(curation.remove_clusters, float).reshape(-1, 3)
        ends = np.asarray(curation.remove_edges, float).reshape(-1, 2, 3)
        vertices = self._tree.query(clusters)[1] if len(clusters) else []
        edges = set()
        if len(ends):
            a, b = self._tree.query(ends[:, 0])[1], self._tree.query(ends[:, 1])[1]
            edges = {self._edge_index[(min(i, j), max(i, j))]
                     for i, j in zip(a.tolist(), b.tolist())}
        box = None if curation.crop_box is None else _as_box(curation.crop_box)
        planes = tuple(_as_plane(p, n)
                       for p, n in np.asarray(curation.crop_planes, float).reshape(-1, 2, 3))
        return CurationState(frozenset(int(v) for v in vertices), frozenset(edges), box, planes)

    # -------------------------------------------------------------------- state

    @property
    def state(self) -> CurationState:
        """The current state (immutable)."""
        return self._history.states[self._history.index]

    @property
    def can_undo(self) -> bool:
        return self._history.index > 0

    @property
    def can_redo(self) -> bool:
        return self._history.index < len(self._history.states) - 1

    def cropped_mask(self, state: CurationState | None = None) -> np.ndarray:
        """(K,) bool: vertices removed by the crop box or planes."""
        state = state or self.state
        return ~_inside(self.positions, state.crop_box, state.crop_planes)

    def vertex_removed_mask(self, state: CurationState | None = None) -> np.ndarray:
        """(K,) bool: vertices the curation removes (deleted or cropped)."""
        state = state or self.state
        removed = self.cropped_mask(state)
        removed[list(state.removed_vertices)] = True
        return removed

    def edge_removed_mask(self, state: CurationState | None = None) -> np.ndarray:
        """(E,) bool: edges removed explicitly or with one of their vertices."""
        state = state or self.state
        vertex_gone = self.vertex_removed_mask(state)
        removed = vertex_gone[self.edges[:, 0]] | vertex_gone[self.edges[:, 1]]
        removed[list(state.removed_edges)] = True
        return removed

    def suggested_vertex_mask(self) -> np.ndarray:
        """(K,) bool: vertices a pending suggestion would remove that are still kept."""
        state = self.state
        suggested = ~_inside(self.positions, state.pending_crop_box, state.pending_crop_planes)
        suggested[list(state.pending_vertices)] = True
        return suggested & ~self.vertex_removed_mask()

    def suggested_edge_mask(self) -> np.ndarray:
        """(E,) bool: still-kept edges a pending suggestion names explicitly."""
        suggested = np.zeros(len(self.edges), dtype=bool)
        suggested[list(self.state.pending_edges)] = True
        return suggested & ~self.edge_removed_mask()

    @property
    def has_pending(self) -> bool:
        s = self.state
        return bool(s.pending_vertices or s.pending_edges or s.pending_crop_box is not None
                    or s.pending_crop_planes)

    def summary(self) -> dict:
        """Counts of the current state (for the status panel)."""
        state = self.state
        cropped = self.cropped_mask()
        return {
            "vertices": len(self.positions), "edges": len(self.edges),
            "vertices_removed": int(self.vertex_removed_mask().sum()),
            "clusters_deleted": len(state.removed_vertices),
            "vertices_cropped": int(cropped.sum()),
            "edges_removed": int(self.edge_removed_mask().sum()),
            "edges_deleted": len(state.removed_edges),
            "suggested_vertices": int(self.suggested_vertex_mask().sum()),
            "suggested_edges": int(self.suggested_edge_mask().sum()),
            "selected_vertices": len(self.selected_vertices),
            "selected_edges": len(self.selected_edges),
        }

    # ---------------------------------------------------------------- selection

    def select(self, *, vertices=(), edges=(), mode: str = "replace") -> None:
        """Change the selection (not an edit: not in the undo history).

        Parameters
        ----------
        vertices, edges : iterable of int
            Indices into the uncurated graph.
        mode : {"replace", "add", "toggle"}
            Replace the selection, add to it, or flip each given item in or out.
        """
        v = frozenset(int(i) for i in vertices)
        e = frozenset(int(i) for i in edges)
        if any(i < 0 or i >= len(self.positions) for i in v) or any(
                i < 0 or i >= len(self.edges) for i in e):
            raise EditError("selection names a vertex or edge the graph does not have")
        if mode == "replace":
            self.selected_vertices, self.selected_edges = v, e
        elif mode == "add":
            self.selected_vertices |= v
            self.selected_edges |= e
        elif mode == "toggle":
            self.selected_vertices ^= v
            self.selected_edges ^= e
        else:
            raise ValueError(f"mode must be replace, add or toggle, got {mode!r}")

    def clear_selection(self) -> None:
        self.selected_vertices, self.selected_edges = frozenset(), frozenset()

    # -------------------------------------------------------------------- edits

    def _commit(self, new: CurationState) -> bool:
        if new == self.state:
            return False
        kept = ~self.vertex_removed_mask(new)
        if not kept.any():
            raise EditError("this edit would remove every vertex")
        if self.edge_removed_mask(new).all():
            raise EditError("this edit would remove every edge")
        history = self._history
        del history.states[history.index + 1:]        # a new edit drops the redo branch
        history.states.append(new)
        history.index += 1
        return True

    def delete_selected(self) -> bool:
        """Remove the selected clusters and edges; returns whether anything changed."""
        state = self.state
        changed = self._commit(replace(
            state, removed_vertices=state.removed_vertices | self.selected_vertices,
            removed_edges=state.removed_edges | self.selected_edges))
        self.clear_selection()
        return changed

    def restore_selected(self) -> bool:
        """Un-delete the selected clusters and edges (cropped vertices stay cropped)."""
        state = self.state
        changed = self._commit(replace(
            state, removed_vertices=state.removed_vertices - self.selected_vertices,
            removed_edges=state.removed_edges - self.selected_edges))
        self.clear_selection()
        return changed

    def _check_crop_removes(self, box, planes, what: str) -> None:
        if _inside(self.positions, box, planes).all():
            raise EditError(f"{what} removes no vertex (check its coordinates; mm)")

    def set_crop_box(self, lower, upper) -> bool:
        """Crop to the box ``[lower, upper]`` (mm), replacing any earlier box."""
        box = _as_box([lower, upper])
        if not all(lo < hi for lo, hi in zip(*box)):
            raise EditError(f"crop box min {list(box[0])} must be below max {list(box[1])} "
                            "on every axis")
        self._check_crop_removes(box, (), "this crop box")
        return self._commit(replace(self.state, crop_box=box))

    def clear_crop_box(self) -> bool:
        return self._commit(replace(self.state, crop_box=None))

    def add_crop_plane(self, point, normal) -> bool:
        """Keep the half-space ``(x - point) . normal >= 0`` (mm)."""
        plane = _as_plane(point, normal)
        if not np.linalg.norm(plane[1]) > 0 or not np.isfinite(plane).all():
            raise EditError("crop plane normal must be a non-zero, finite vector")
        if plane in self.state.crop_planes:
            return False
        self._check_crop_removes(None, (plane,), "this crop plane")
        return self._commit(replace(self.state, crop_planes=self.state.crop_planes + (plane,)))

    def clear_crop_planes(self) -> bool:
        return self._commit(replace(self.state, crop_planes=()))

    def accept_suggestions(self, *, selected_only: bool = False) -> bool:
        """Turn pending suggestions into removals.

        Parameters
        ----------
        selected_only : bool, optional
            Accept only the suggested clusters and edges that are selected;
            suggested crops are accepted only as a whole (``selected_only=False``).
        """
        s = self.state
        vertices, edges = s.pending_vertices, s.pending_edges
        if selected_only:
            vertices, edges = vertices & self.selected_vertices, edges & self.selected_edges
            return self._commit(replace(
                s, removed_vertices=s.removed_vertices | vertices,
                removed_edges=s.removed_edges | edges,
                pending_vertices=s.pending_vertices - vertices,
                pending_edges=s.pending_edges - edges))
        box = s.crop_box
        if s.pending_crop_box is not None:
            # One box in a curation file: two boxes apply as their intersection.
            box = s.pending_crop_box if box is None else _as_box(
                [np.maximum(box[0], s.pending_crop_box[0]),
                 np.minimum(box[1], s.pending_crop_box[1])])
            if not all(lo < hi for lo, hi in zip(*box)):
                raise EditError("the suggested crop box does not overlap the current one")
        return self._commit(CurationState(
            s.removed_vertices | vertices, s.removed_edges | edges, box,
            s.crop_planes + s.pending_crop_planes))

    def reject_suggestions(self, *, selected_only: bool = False) -> bool:
        """Drop pending suggestions (only the selected clusters/edges if ``selected_only``)."""
        s = self.state
        if selected_only:
            return self._commit(replace(
                s, pending_vertices=s.pending_vertices - self.selected_vertices,
                pending_edges=s.pending_edges - self.selected_edges))
        return self._commit(replace(s, pending_vertices=frozenset(), pending_edges=frozenset(),
                                    pending_crop_box=None, pending_crop_planes=()))

    def undo(self) -> bool:
        if not self.can_undo:
            return False
        self._history.index -= 1
        return True

    def redo(self) -> bool:
        if not self.can_redo:
            return False
        self._history.index += 1
        return True

    # ------------------------------------------------------------------- output

    def to_curation(self, *, source: str = "curation editor") -> Curation:
        """The position-keyed curation of the current state (mm)."""
        s = self.state
        vertices = sorted(s.removed_vertices)
        edges = self.edges[sorted(s.removed_edges)]
        return Curation(
            remove_clusters=self.positions[vertices].reshape(-1, 3),
            remove_edges=self.positions[edges].reshape(-1, 2, 3),
            crop_box=None if s.crop_box is None else np.asarray(s.crop_box, dtype=np.float64),
            crop_planes=np.asarray(s.crop_planes, dtype=np.float64).reshape(-1, 2, 3),
            tolerance_mm=self.tolerance_mm, source=source)

    def verify(self, curation: Curation) -> None:
        """Check that ``curation`` removes exactly what the model shows as removed.

        Raises
        ------
        EditError
            When applying it keeps other vertices or edges (for example two vertices
            closer than the rounding of the written positions).
        """
        try:
            result = apply_curation(self.positions, self.edges, curation)
        except InputError as exc:
            raise EditError(f"the curation would not apply: {exc}") from None
        kept = np.flatnonzero(~self.vertex_removed_mask())
        shown = {tuple(e) for e in self.edges[~self.edge_removed_mask()].tolist()}
        applied = {tuple(e) for e in result.kept_vertices[result.edges].tolist()}
        if not np.array_equal(result.kept_vertices, kept) or applied != shown:
            raise EditError("the written positions would not name the same vertices and "
                            "edges (vertices closer together than the file's rounding)")
