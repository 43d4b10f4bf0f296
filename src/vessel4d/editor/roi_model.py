"""Editing state of the ROI editor: an ordered list of ROIs with undo/redo.

An ROI is a sphere (``center_mm``, ``radius_mm``) or a vertex set (``vertices_mm``:
rest positions of hand-picked graph vertices, each matched to the nearest vertex
within ``tolerance_mm``), as :func:`~vessel4d.io.regions.read_rois` reads them.
Every edit replaces the immutable tuple of :class:`~vessel4d.io.regions.Roi`; undo
and redo walk the list of tuples. The selected ROI is not part of the history.

Vertex sets are edited by graph vertex INDEX (what a click or a box names) and stored
by rest POSITION (what the file holds), like the curation model: positions already
listed keep their place and their digits, removed vertices drop the positions that
name them, added vertices append their rest position. A vertex-set ROI's
``center_mm``/``radius_mm`` follow its vertices; :meth:`RoiModel.update` refuses to
change them, and only the explicit :meth:`RoiModel.to_sphere` and
:meth:`RoiModel.to_vertex_set` change an ROI's kind.
"""

from __future__ import annotations

import math
import numbers
import re

import numpy as np
from scipy.spatial import cKDTree

from vessel4d.editor.model import EditError
from vessel4d.editor.picking import in_rectangle, pick_sphere, pick_vertex, project
from vessel4d.io.regions import Roi, vertex_set_roi
from vessel4d.metrics import sphere_roi
from vessel4d.metrics import vertex_set_roi as vertex_set_members

# The names read_rois accepts (short names used in tables and file names).
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
# How far a vertex set's centre/radius passed to update() may be from the ones its
# vertices give and still count as "unchanged" (the panel echoes them back), mm.
_SAME_MM = 1e-9
_MODES = ("toggle", "add", "remove")


def _positions(vertices_mm) -> np.ndarray:
    """(N, 3) float array of positions; EditError when it is not one."""
    try:
        array = np.asarray(vertices_mm, dtype=np.float64)
    except (TypeError, ValueError):
        raise EditError(f"vertex positions must be [x, y, z] triples (mm), got "
                        f"{vertices_mm!r}") from None
    if array.ndim not in (1, 2) or array.shape[-1] != 3:
        raise EditError(f"vertex positions must be [x, y, z] triples (mm), got shape "
                        f"{array.shape}")
    return array.reshape(-1, 3)


class RoiModel:
    """Editable list of ROIs: spheres and vertex sets.

    Parameters
    ----------
    rois : sequence of Roi, optional
        The ROI file the workflow reads now (start state; undo stops there). Vertex
        sets whose positions match no vertex of ``rest_positions`` are kept as they
        are (:meth:`unmatched` names those positions).
    rest_positions : ndarray, shape (K, 3), optional
        Vertex positions at t = 0 (mm) of the graph the editor shows. Needed for
        everything that names graph vertices (:meth:`members`, the vertex-set edits,
        picking, box selection); the sphere edits work without it.
    default_radius_mm : float, optional
        Radius of a newly placed sphere ROI (mm).

    Raises
    ------
    ValueError
        ``default_radius_mm`` not positive, or ``rest_positions`` not (K, 3).
    """

    def __init__(self, rois=(), *, rest_positions=None, default_radius_mm: float = 3.0):
        if not default_radius_mm > 0:
            raise ValueError("default_radius_mm must be positive")
        self.default_radius_mm = float(default_radius_mm)
        self.positions: np.ndarray | None = None
        self._tree = None
        if rest_positions is not None:
            positions = np.asarray(rest_positions, dtype=np.float64)
            if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
                raise ValueError(f"rest_positions must be (K, 3) with K > 0, got "
                                 f"{positions.shape}")
            self.positions = positions
            self._tree = cKDTree(positions)
        self._states: list[tuple[Roi, ...]] = [tuple(rois)]
        self._index = 0
        self.selected: int | None = None

    # -------------------------------------------------------------------- state

    @property
    def rois(self) -> tuple[Roi, ...]:
        """The current ROIs, in file order."""
        return self._states[self._index]

    @property
    def can_undo(self) -> bool:
        return self._index > 0

    @property
    def can_redo(self) -> bool:
        return self._index < len(self._states) - 1

    def _commit(self, rois: tuple[Roi, ...]) -> bool:
        if rois == self.rois:
            return False
        del self._states[self._index + 1:]        # a new edit drops the redo branch
        self._states.append(rois)
        self._index += 1
        return True

    def _replace(self, index: int, roi: Roi) -> bool:
        self._check(roi, index)
        return self._commit(self.rois[:index] + (roi,) + self.rois[index + 1:])

    def _fix_selection(self) -> None:
        if self.selected is not None and self.selected >= len(self.rois):
            self.selected = len(self.rois) - 1 if self.rois else None

    def _roi(self, index: int) -> Roi:
        if not 0 <= index < len(self.rois):
            raise EditError(f"no ROI #{index}")
        return self.rois[index]

    def _check(self, roi: Roi, index: int | None) -> None:
        if not _NAME.match(roi.name):
            raise EditError(f"ROI name {roi.name!r} must start with a letter or digit and use "
                            "only letters, digits, '_', '.', '-'")
        if any(other.name == roi.name for k, other in enumerate(self.rois) if k != index):
            raise EditError(f"ROI name {roi.name!r} is already used")
        if roi.is_vertex_set:
            positions = np.asarray(roi.vertices_mm, dtype=np.float64)
            if positions.ndim != 2 or positions.shape[1] != 3:
                raise EditError(f"ROI {roi.name}: vertices_mm must be [x, y, z] triples")
            if not np.isfinite(positions).all():
                raise EditError(f"ROI {roi.name}: vertex positions must be finite (mm)")
            self._check_tolerance(roi.tolerance_mm)
        if not (math.isfinite(roi.radius_mm) and roi.radius_mm > 0):
            raise EditError(f"ROI radius must be a positive number of mm, got {roi.radius_mm!r}")
        if not np.isfinite(roi.center_mm).all():
            raise EditError(f"ROI centre must be finite, got {roi.center_mm!r}")

    def next_name(self) -> str:
        """The first unused name ``R1``, ``R2``, ..."""
        used = {roi.name for roi in self.rois}
        n = 1
        while f"R{n}" in used:
            n += 1
        return f"R{n}"

    # ------------------------------------------------------------------ graph

    def _graph(self) -> np.ndarray:
        if self.positions is None:
            raise EditError("this needs the graph's rest positions (RoiModel(rest_positions=...))")
        return self.positions

    def _vertex_indices(self, vertices) -> np.ndarray:
        """Unique graph vertex indices in the given order (EditError for unknown ones)."""
        points = self._graph()
        indices = np.asarray(vertices).reshape(-1)
        if indices.size and not np.issubdtype(indices.dtype, np.integer):
            raise EditError(f"vertices must be graph vertex indices, got {vertices!r}")
        indices = indices.astype(np.int64)
        unknown = indices[(indices < 0) | (indices >= len(points))]
        if unknown.size:
            raise EditError(f"the graph has no vertex {unknown.tolist()} (it has {len(points)})")
        # np.unique sorts; keep the caller's order so added positions append in it.
        return indices[np.sort(np.unique(indices, return_index=True)[1])]

    def _nearest(self, roi: Roi) -> tuple[np.ndarray, np.ndarray]:
        """Nearest vertex (M,) of each listed position and its distance (M,) in mm."""
        self._graph()
        distance, nearest = self._tree.query(np.asarray(roi.vertices_mm, dtype=np.float64))
        return np.asarray(nearest, dtype=np.int64), np.asarray(distance, dtype=np.float64)

    def members(self, index: int) -> np.ndarray:
        """Graph vertices of ROI ``index`` as the workflow counts them at t = 0.

        A sphere holds the vertices within its radius of its centre
        (:func:`vessel4d.metrics.sphere_roi`); a vertex set the nearest vertex of each
        listed position that lies within ``tolerance_mm`` of it (as the ``metrics``
        stage matches them).

        Returns
        -------
        ndarray of int64, shape (M,)
            Ascending, unique indices into ``rest_positions``.
        """
        roi = self._roi(index)
        if not roi.is_vertex_set:
            return sphere_roi(self._graph(), roi.center_mm, roi.radius_mm)
        # The metrics stage's own matching, so the editor shows what the workflow counts.
        return vertex_set_members(self._graph(), roi.vertices_mm,
                                  tolerance_mm=roi.tolerance_mm)[0]

    def unmatched(self, index: int) -> np.ndarray:
        """Indices into ``vertices_mm`` of ROI ``index`` that match no graph vertex
        within ``tolerance_mm`` (the ``metrics`` stage refuses those), shape (U,)."""
        roi = self._roi(index)
        if not roi.is_vertex_set:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(self._nearest(roi)[1] > roi.tolerance_mm)

    def _far_from_graph(self, positions: np.ndarray, tolerance_mm: float) -> None:
        if self.positions is None or len(positions) == 0:
            return
        distance = self._tree.query(positions)[0]
        far = np.flatnonzero(distance > tolerance_mm)
        if far.size:
            k = int(far[0])
            raise EditError(f"vertex position {positions[k].tolist()} is {distance[k]:.3g} mm "
                            f"from the nearest graph vertex (tolerance {tolerance_mm} mm)")

    # ------------------------------------------------------------------ picking

    def pick_vertex(self, origin, direction, *, radius_mm: float) -> int | None:
        """The graph vertex a click ray names (:func:`~vessel4d.editor.picking.pick_vertex`).

        Parameters
        ----------
        origin, direction : array_like, shape (3,)
            The click ray in world coordinates (mm).
        radius_mm : float
            How far from the ray a vertex may be.

        Returns
        -------
        int or None
            Of the vertices within ``radius_mm`` of the ray and in front of the camera,
            the one nearest the camera; None when there is none.
        """
        return pick_vertex(self._graph(), origin, direction, radius_mm=radius_mm)

    def box_vertices(self, screen_min, screen_max, *, position, wxyz, fov_rad: float,
                     aspect: float) -> np.ndarray:
        """Graph vertices whose rest position projects inside a screen rectangle.

        The same projection as the curation editor's box (viser's camera,
        :func:`~vessel4d.editor.picking.project` and
        :func:`~vessel4d.editor.picking.in_rectangle`): vertices hidden behind others
        count too; vertices behind the camera do not.

        Parameters
        ----------
        screen_min, screen_max : array_like, shape (2,)
            The rectangle's corners in normalised screen coordinates, ``(0, 0)``
            upper-left to ``(1, 1)`` lower-right.
        position, wxyz : array_like
            Camera centre (3,) in mm and camera-to-world rotation quaternion (4,).
        fov_rad : float
            Vertical field of view (rad).
        aspect : float
            Canvas width / height.

        Returns
        -------
        ndarray of int64, shape (M,)
            Ascending indices into ``rest_positions``.
        """
        uv, depth = project(self._graph(), position=position, wxyz=wxyz, fov_rad=fov_rad,
                            aspect=aspect)
        return np.flatnonzero(in_rectangle(uv, depth, screen_min, screen_max)).astype(np.int64)

    def roi_at(self, origin, direction, *, radius_mm: float) -> int | None:
        """The ROI a click ray names, or None.

        A vertex-set ROI is named by one of its vertices under the cursor (the vertex
        :meth:`pick_vertex` returns; the first such ROI in file order), else a sphere
        ROI by the ray entering it (the first entered; vertex sets' display spheres do
        not count, they are not drawn).
        """
        rois = self.rois
        if self.positions is not None and any(roi.is_vertex_set for roi in rois):
            vertex = self.pick_vertex(origin, direction, radius_mm=radius_mm)
            if vertex is not None:
                for k, roi in enumerate(rois):
                    if roi.is_vertex_set and vertex in self.members(k):
                        return k
        spheres = [k for k, roi in enumerate(rois) if not roi.is_vertex_set]
        hit = pick_sphere([rois[k].center_mm for k in spheres],
                          [rois[k].radius_mm for k in spheres], origin, direction)
        return None if hit is None else spheres[hit]

    # ------------------------------------------------------------------ edits

    def add(self, center_mm, *, radius_mm: float | None = None, name: str | None = None,
            label: str | None = None) -> int:
        """Append a sphere ROI centred at ``center_mm`` (mm, shape (3,)); select it,
        return its index."""
        name = name or self.next_name()
        center = tuple(float(c) for c in np.asarray(center_mm, float).reshape(3))
        roi = Roi(name, label if label is not None else name, center,
                  float(radius_mm if radius_mm is not None else self.default_radius_mm))
        self._check(roi, None)
        self._commit(self.rois + (roi,))
        self.selected = len(self.rois) - 1
        return self.selected

    def add_vertex_set(self, vertices_mm, *, name: str | None = None, label: str | None = None,
                       tolerance_mm: float = 0.5) -> int:
        """Append a vertex-set ROI; select it, return its index.

        Parameters
        ----------
        vertices_mm : array_like, shape (N, 3)
            Rest positions (t = 0, mm) of its vertices, N >= 1; repeated rows are
            kept once. With ``rest_positions`` each must lie within ``tolerance_mm``
            of a graph vertex (use ``model.positions[indices]`` for picked vertices).
        name, label : str, optional
            Default: the first unused ``R<n>``, and the name.
        tolerance_mm : float, optional
            Max distance from a listed position to its vertex (mm), written with it.

        Raises
        ------
        EditError
            No position, non-finite ones, a position away from the graph, a bad
            tolerance or name.
        """
        positions = _positions(vertices_mm)
        if len(positions) == 0:
            raise EditError("a vertex-set ROI needs at least one vertex")
        if not np.isfinite(positions).all():
            raise EditError("vertex positions must be finite (mm)")
        positions = positions[np.sort(np.unique(positions, axis=0, return_index=True)[1])]
        self._check_tolerance(tolerance_mm)
        self._far_from_graph(positions, float(tolerance_mm))
        name = name or self.next_name()
        roi = vertex_set_roi(name, positions, label=label if label is not None else name,
                             tolerance_mm=float(tolerance_mm))
        self._check(roi, None)
        self._commit(self.rois + (roi,))
        self.selected = len(self.rois) - 1
        return self.selected

    @staticmethod
    def _check_tolerance(tolerance_mm) -> None:
        # bool is a number in Python: `tolerance_mm: true` must not count as 1 mm.
        if isinstance(tolerance_mm, bool) or not isinstance(tolerance_mm, numbers.Real) \
                or not (math.isfinite(tolerance_mm) and tolerance_mm > 0):
            raise EditError(f"ROI tolerance must be a positive number of mm, got "
                            f"{tolerance_mm!r}")

    def _vertex_set(self, index: int) -> Roi:
        roi = self._roi(index)
        if not roi.is_vertex_set:
            raise EditError(f"ROI {roi.name} is a sphere: convert it to a vertex set first")
        return roi

    def _set_vertices(self, index: int, add, remove) -> bool:
        """Drop the listed positions that name a vertex in ``remove`` (indices), then
        append the rest positions of the vertices in ``add`` not yet named."""
        roi = self._vertex_set(index)
        nearest, distance = self._nearest(roi)
        named = nearest[distance <= roi.tolerance_mm]
        keep = ~(np.isin(nearest, remove) & (distance <= roi.tolerance_mm))
        new = [v for v in add if v not in named]
        if not keep.any() and not new:
            raise EditError(f"this would leave ROI {roi.name} with no vertex (delete the ROI "
                            "instead)")
        positions = np.concatenate([np.asarray(roi.vertices_mm, dtype=np.float64)[keep],
                                    self.positions[np.asarray(new, dtype=np.int64)]])
        return self._replace(index, vertex_set_roi(roi.name, positions, label=roi.label,
                                                   tolerance_mm=roi.tolerance_mm))

    def add_vertices(self, index: int, vertices) -> bool:
        """Add graph vertices (indices, shape (N,)) to vertex-set ROI ``index``; returns
        whether anything changed (members already in it are left alone)."""
        return self._set_vertices(index, self._vertex_indices(vertices), [])

    def remove_vertices(self, index: int, vertices) -> bool:
        """Remove graph vertices (indices, shape (N,)) from vertex-set ROI ``index``:
        every listed position that names one of them goes. Refused when nothing would
        be left."""
        return self._set_vertices(index, [], self._vertex_indices(vertices))

    def toggle_vertices(self, index: int, vertices) -> bool:
        """Flip each graph vertex (indices, shape (N,)) in or out of vertex-set ROI
        ``index``, as one edit."""
        self._vertex_set(index)
        vertices = self._vertex_indices(vertices)
        inside = np.isin(vertices, self.members(index))
        return self._set_vertices(index, vertices[~inside], vertices[inside])

    def edit_selected_vertices(self, vertices, *, mode: str = "toggle") -> bool:
        """What a click or box does in the editor: edit the selected vertex-set ROI.

        Parameters
        ----------
        vertices : array_like of int, shape (N,)
            Graph vertex indices.
        mode : {"toggle", "add", "remove"}
            Flip each vertex in or out, add them, or remove them.

        Returns
        -------
        bool
            Whether anything changed. When no ROI or a sphere is selected, "toggle"
            and "add" start a new vertex-set ROI of ``vertices`` (and select it);
            "remove" is refused.
        """
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
        vertices = self._vertex_indices(vertices)
        if len(vertices) == 0:
            return False
        selected = self.selected
        if selected is None or not self.rois[selected].is_vertex_set:
            if mode == "remove":
                raise EditError("select a vertex-set ROI to remove vertices from")
            self.add_vertex_set(self.positions[vertices])
            return True
        edit = {"toggle": self.toggle_vertices, "add": self.add_vertices,
                "remove": self.remove_vertices}[mode]
        return edit(selected, vertices)

    def update(self, index: int, *, name: str | None = None, label: str | None = None,
               radius_mm: float | None = None, center_mm=None,
               tolerance_mm: float | None = None) -> bool:
        """Change fields of ROI ``index``; returns whether anything changed.

        ``radius_mm`` and ``center_mm`` apply to spheres; ``tolerance_mm`` to vertex
        sets. A vertex set's centre and radius follow its vertices: passing other
        values than its current ones raises :class:`EditError` (it never silently
        becomes a sphere; :meth:`to_sphere` does that on purpose).
        """
        old = self._roi(index)
        new_name = old.name if name is None else str(name)
        new_label = old.label if label is None else str(label)
        if old.is_vertex_set:
            moved = center_mm is not None and not np.allclose(
                np.asarray(center_mm, float).reshape(3), old.center_mm, rtol=0, atol=_SAME_MM)
            resized = radius_mm is not None and not math.isclose(
                float(radius_mm), old.radius_mm, rel_tol=0, abs_tol=_SAME_MM)
            if moved or resized:
                raise EditError(f"ROI {old.name} is a vertex set: its centre and radius follow "
                                "its vertices (edit the vertices, or convert it to a sphere)")
            tolerance = old.tolerance_mm
            if tolerance_mm is not None:
                self._check_tolerance(tolerance_mm)
                tolerance = float(tolerance_mm)
            new = vertex_set_roi(new_name, old.vertices_mm, label=new_label,
                                 tolerance_mm=tolerance)
            return self._replace(index, new)
        if tolerance_mm is not None:
            raise EditError(f"ROI {old.name} is a sphere: tolerance applies to vertex sets only")
        center = old.center_mm if center_mm is None else tuple(
            float(c) for c in np.asarray(center_mm, float).reshape(3))
        new = Roi(new_name, new_label, center,
                  old.radius_mm if radius_mm is None else float(radius_mm))
        return self._replace(index, new)

    def to_vertex_set(self, index: int, *, tolerance_mm: float = 0.5) -> bool:
        """Turn sphere ROI ``index`` into the vertex set of the graph vertices inside it
        (:meth:`members`), keeping name and label; one edit."""
        roi = self._roi(index)
        if roi.is_vertex_set:
            return False
        self._check_tolerance(tolerance_mm)
        inside = self.members(index)
        if len(inside) == 0:
            raise EditError(f"ROI {roi.name} holds no graph vertex: nothing to make a vertex "
                            "set of")
        return self._replace(index, vertex_set_roi(roi.name, self.positions[inside],
                                                   label=roi.label,
                                                   tolerance_mm=float(tolerance_mm)))

    def to_sphere(self, index: int) -> bool:
        """Turn vertex-set ROI ``index`` into its display sphere (centroid of its
        positions, radius holding them all; it may hold more vertices); one edit."""
        roi = self._roi(index)
        if not roi.is_vertex_set:
            return False
        return self._replace(index, Roi(roi.name, roi.label, roi.center_mm, roi.radius_mm))

    def delete(self, index: int) -> bool:
        """Remove ROI ``index`` (the selection moves to its neighbour)."""
        self._roi(index)
        changed = self._commit(self.rois[:index] + self.rois[index + 1:])
        self._fix_selection()
        return changed

    def select(self, index: int | None) -> None:
        if index is not None and not 0 <= index < len(self.rois):
            raise EditError(f"no ROI #{index}")
        self.selected = index

    def undo(self) -> bool:
        if not self.can_undo:
            return False
        self._index -= 1
        self._fix_selection()
        return True

    def redo(self) -> bool:
        if not self.can_redo:
            return False
        self._index += 1
        self._fix_selection()
        return True

    # ------------------------------------------------------------------- output

    def to_rois(self, *, decimals: int | None = None) -> list[Roi]:
        """The ROIs to write (``write_rois`` needs at least one).

        Parameters
        ----------
        decimals : int, optional
            Round positions, centres, radii and tolerances to this many decimals
            (mm) the way ``write_rois`` writes them, so the result equals what
            ``read_rois`` reads back from the file; None: as edited.
        """
        if decimals is None:
            return list(self.rois)
        rounded = []
        for roi in self.rois:
            # write_rois rounds arrays with numpy and scalars with round(); so do we.
            if roi.is_vertex_set:
                rounded.append(vertex_set_roi(
                    roi.name, np.round(roi.vertices_mm, decimals) + 0.0, label=roi.label,
                    tolerance_mm=round(float(roi.tolerance_mm), decimals)))
            else:
                center = tuple((np.round(roi.center_mm, decimals) + 0.0).tolist())
                rounded.append(Roi(roi.name, roi.label, center,
                                   round(float(roi.radius_mm), decimals)))
        return rounded

    def verify(self, rois) -> None:
        """Check that ``rois`` (e.g. ``to_rois(decimals=4)``) name the same graph vertices
        as the model's ROIs, ROI by ROI.

        Raises
        ------
        EditError
            When a vertex set would name other vertices (positions closer together
            than the file's rounding), or the lists differ in length or names.
        """
        rois = list(rois)
        if [r.name for r in rois] != [r.name for r in self.rois]:
            raise EditError("the ROIs to write are not the model's ROIs")
        check = RoiModel(rois, rest_positions=self._graph())
        for k, roi in enumerate(self.rois):
            if roi.is_vertex_set and not np.array_equal(check.members(k), self.members(k)):
                raise EditError(f"ROI {roi.name}: the written positions would not name the "
                                "same vertices (vertices closer together than the file's "
                                "rounding)")
