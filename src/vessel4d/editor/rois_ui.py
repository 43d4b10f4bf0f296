"""``vessel4d rois``: the ROI editor's controls on top of :class:`GraphView`.

Mouse, *Click* = ``new sphere``: a click on a cluster places a new ROI sphere centred
on that cluster's rest position. *Click* = ``pick vertices``: a click on a cluster
adds it to, or removes it from, the selected vertex-set ROI (a new vertex-set ROI
when none is selected). Always: Shift+drag adds the clusters in a box to the
selected vertex-set ROI (or starts one), Ctrl+Shift+drag removes them; Shift+click
selects the ROI under the cursor. The selected ROI's fields are edited in the panel
and applied with one button (one undo step), docs/editor.md. Everything that decides
what a gesture does lives in :class:`~vessel4d.editor.roi_model.RoiModel`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import vessel4d
from vessel4d.editor.model import EditError
from vessel4d.editor.roi_model import RoiModel
from vessel4d.editor.server import GraphView
from vessel4d.editor.trial_data import load_frame_values, load_graph
from vessel4d.io.regions import read_rois, write_rois

NONE = "(none)"
SPHERE_CLICK, VERTEX_CLICK = "new sphere", "pick vertices"
DECIMALS = 4            # positions in the file: 1e-4 mm, far below any matching tolerance
SELECTED = (230, 20, 20)
# Matplotlib's tab10 without its red (the selection colour), cycled over the ROIs.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


class RoiEditor(GraphView):
    """ROI editor of one trial.

    Parameters
    ----------
    trial : str
    graph_path, metrics_path : Path
        ``graph.h5`` (must exist) and ``metrics.h5`` (optional, for colouring).
    rois_path : Path
        The ROI file the workflow reads now (read at start when it exists).
    target_path : Path
        Where Save writes (the sheet's ROI file, else ``resources/rois/<trial>.yaml``).
    workdir : Path
    configfile : str
    host, port : optional
    """

    def __init__(self, trial: str, *, graph_path: Path, metrics_path: Path, rois_path: Path,
                 target_path: Path, workdir: Path, configfile: str, host: str = "127.0.0.1",
                 port: int = 8080):
        graph = load_graph(graph_path)
        rois = read_rois(rois_path) if Path(rois_path).is_file() else []
        # A vertex set's radius is only its display sphere's: not a radius anyone chose.
        radii = [roi.radius_mm for roi in rois if not roi.is_vertex_set]
        radius = float(np.median(radii)) if radii else 3.0
        self.model = RoiModel(rois, rest_positions=graph.positions, default_radius_mm=radius)
        self.trial = trial
        self.rois_path, self.target_path = Path(rois_path), Path(target_path)
        self._syncing = False
        super().__init__(graph, load_frame_values(metrics_path, graph),
                         title=f"### vessel4d rois · `{trial}`", workdir=workdir,
                         configfile=configfile, host=host, port=port)
        self._add_controls()
        scene = self.server.scene
        scene.on_click()(self._on_click)
        scene.on_click(modifier="shift")(self._on_shift_click)
        scene.on_rect_select(modifier="shift")(lambda event: self._on_box(event, mode="add"))
        scene.on_rect_select(modifier="cmd/ctrl+shift")(
            lambda event: self._on_box(event, mode="remove"))
        started = self.relative(self.rois_path) if rois else "no ROI file"
        unmatched = [roi.name for k, roi in enumerate(rois) if len(self.model.unmatched(k))]
        note = (f" Vertex-set ROIs with positions that match no cluster of this graph: "
                f"{', '.join(unmatched)}." if unmatched else "")
        self.message(f"Started from {started} ({len(rois)} ROIs).{note}")
        self.redraw()

    # ------------------------------------------------------------------ controls

    def _add_controls(self) -> None:
        gui = self.server.gui
        gui.add_markdown("Click a cluster: new ROI sphere there, or (*pick vertices*) add or "
                         "remove it in the selected vertex set · Shift+drag: add the "
                         "clusters in a box to it · Ctrl+Shift+drag: remove them · "
                         "Shift+click: select the ROI under the cursor")
        self.click_mode = gui.add_dropdown(
            "Click", (SPHERE_CLICK, VERTEX_CLICK), initial_value=SPHERE_CLICK,
            hint="new sphere: a click places a sphere ROI; pick vertices: a click toggles "
                 "a cluster in the selected vertex-set ROI (a new one if none is selected)")
        self.new_radius = gui.add_number("New ROI radius (mm)", self.model.default_radius_mm,
                                         min=1e-3, step=0.1)
        self.pick_radius = gui.add_number("Pick radius (mm)", round(self.spacing_mm / 2, 3),
                                          min=1e-3, step=0.05,
                                          hint="How far from the click ray a cluster may be")
        with gui.add_folder("Selected ROI"):
            self.choice = gui.add_dropdown("ROI", self._choices(), initial_value=NONE)
            self.kind = gui.add_markdown("")
            self.name = gui.add_text("Name", "")
            self.label = gui.add_text("Label", "")
            self.radius = gui.add_number("Radius (mm)", 1.0, min=1e-3, step=0.1)
            self.centre = gui.add_vector3("Centre (mm)", (0.0, 0.0, 0.0), step=0.1)
            self.tolerance = gui.add_number(
                "Tolerance (mm)", 0.5, min=1e-3, step=0.05,
                hint="Vertex sets: max distance from a listed position to its cluster")
            self.action_button("Apply changes", self._apply_fields)
            self.action_group("Convert", {"To vertex set": self._to_vertex_set,
                                          "To sphere": self._to_sphere},
                              hint="To vertex set: the clusters inside the sphere; to "
                                   "sphere: the sphere drawn around the vertex set")
            self.action_button("Delete ROI", self._delete, color="red")
        self.choice.on_update(lambda _: self._on_choice())
        self.action_group("History", {"Undo": self.model.undo, "Redo": self.model.redo})
        self.save_button = gui.add_button(
            "Save", color="green", hint=f"Write {self.relative(self.target_path)}")
        self.save_button.on_click(lambda _: self.save())
        self.status = gui.add_markdown("")
        self.dry_run_text = gui.add_markdown("")

    def _choices(self) -> tuple[str, ...]:
        return (NONE,) + tuple(roi.name for roi in self.model.rois)

    def _selected(self) -> int:
        if self.model.selected is None:
            raise EditError("no ROI selected")
        return self.model.selected

    def _apply_fields(self) -> bool:
        index = self._selected()
        fields = dict(name=self.name.value.strip(), label=self.label.value)
        if self.model.rois[index].is_vertex_set:
            # Centre and radius follow the vertices (the fields are disabled).
            fields["tolerance_mm"] = float(self.tolerance.value)
        else:
            fields.update(radius_mm=float(self.radius.value), center_mm=self.centre.value)
        return self.model.update(index, **fields)

    def _to_vertex_set(self) -> bool:
        return self.model.to_vertex_set(self._selected(), tolerance_mm=float(self.tolerance.value))

    def _to_sphere(self) -> bool:
        return self.model.to_sphere(self._selected())

    def _delete(self) -> bool:
        return self.model.delete(self._selected())

    def _on_choice(self) -> None:
        if self._syncing:
            return
        with self.lock:
            names = [roi.name for roi in self.model.rois]
            value = self.choice.value
            self.model.select(names.index(value) if value in names else None)
            self.redraw()

    def message(self, text: str) -> None:
        rois = self.model.rois
        sets = sum(roi.is_vertex_set for roi in rois)
        self.status.content = f"{text}\n\n{len(rois)} ROIs ({sets} vertex sets)."

    # --------------------------------------------------------------------- mouse

    def _on_click(self, event) -> None:
        with self.lock:
            vertex = self.model.pick_vertex(event.ray_origin, event.ray_direction,
                                            radius_mm=float(self.pick_radius.value))
            if vertex is None:
                self.message("No cluster under the cursor: nothing done.")
                return
            try:
                if self.click_mode.value == VERTEX_CLICK:
                    self.model.edit_selected_vertices([vertex], mode="toggle")
                    index = self.model.selected
                    inside = vertex in self.model.members(index)
                    what = (f"Cluster {vertex} {'added to' if inside else 'removed from'} "
                            f"{self.model.rois[index].name}.")
                else:
                    index = self.model.add(self.graph.positions[vertex],
                                           radius_mm=float(self.new_radius.value))
                    what = f"New ROI {self.model.rois[index].name} at cluster {vertex}."
            except EditError as exc:
                self.message(f"**Click: not done.** {exc}")
                return
            self.message(what)
            self.redraw()

    def _on_shift_click(self, event) -> None:
        with self.lock:
            hit = self.model.roi_at(event.ray_origin, event.ray_direction,
                                    radius_mm=float(self.pick_radius.value))
            self.model.select(hit)
            name = self.model.rois[hit].name if hit is not None else "nothing"
            self.message(f"Selected {name}.")
            self.redraw()

    def _on_box(self, event, *, mode: str) -> None:
        camera = event.client.camera
        with self.lock:
            inside = self.model.box_vertices(event.screen_min, event.screen_max,
                                             position=camera.position, wxyz=camera.wxyz,
                                             fov_rad=camera.fov, aspect=camera.aspect)
            try:
                changed = self.model.edit_selected_vertices(inside, mode=mode)
            except EditError as exc:
                self.message(f"**Box: not done.** {exc}")
                return
            if changed:
                verb = "added to" if mode == "add" else "removed from"
                self.message(f"Box: {len(inside)} clusters {verb} "
                             f"{self.model.rois[self.model.selected].name}.")
            else:
                self.message(f"Box: {len(inside)} clusters; nothing changed.")
            self.redraw()

    # -------------------------------------------------------------------- drawing

    def redraw(self) -> None:
        with self.lock:
            vertex_rgb, edge_rgb = self.base_colours()
            for name in [n for n in self._nodes if n.startswith("/rois/")]:
                self._nodes.pop(name).remove()
            scene = self.server.scene
            in_sets = np.zeros(len(self.graph.positions), dtype=bool)
            for k, roi in enumerate(self.model.rois):
                selected = k == self.model.selected
                colour = SELECTED if selected else PALETTE[k % len(PALETTE)]
                if roi.is_vertex_set:
                    # Drawn as its clusters, larger and in its colour: its display sphere
                    # would hide which clusters it holds.
                    members = self.model.members(k)
                    in_sets[members] = True
                    self.set_points(f"/rois/{k}_vertices", members,
                                    np.array(colour, dtype=np.uint8), scale=1.6)
                else:
                    self._nodes[f"/rois/{k}"] = scene.add_icosphere(
                        f"/rois/{k}", radius=roi.radius_mm, color=colour,
                        position=roi.center_mm, opacity=0.4 if selected else 0.25,
                        cast_shadow=False, receive_shadow=False)
                self._nodes[f"/rois/{k}_label"] = scene.add_label(
                    f"/rois/{k}_label", roi.name, position=roi.center_mm,
                    anchor="center-center")
            plain = np.flatnonzero(~in_sets)
            self.set_points("/graph/clusters", plain, vertex_rgb[plain])
            self.set_edges("/graph/edges", np.arange(len(self.graph.edges)), edge_rgb)
            self._sync_fields()
            self.frame_text.content = self._frame_caption()

    def _sync_fields(self) -> None:
        """Show the selected ROI in the panel (without firing the dropdown callback)."""
        self._syncing = True
        try:
            self.choice.options = self._choices()
            selected = self.model.selected
            if selected is None:
                self.choice.value = NONE
                self.kind.content = ""
                return
            roi = self.model.rois[selected]
            self.choice.value = roi.name
            self.name.value, self.label.value = roi.name, roi.label
            self.radius.value = roi.radius_mm
            self.centre.value = tuple(roi.center_mm)
            self.tolerance.value = roi.tolerance_mm
            self.radius.disabled = self.centre.disabled = roi.is_vertex_set
            self.tolerance.disabled = not roi.is_vertex_set
            members = len(self.model.members(selected))
            if roi.is_vertex_set:
                far = len(self.model.unmatched(selected))
                self.kind.content = (
                    f"Vertex set: {members} clusters from {len(roi.vertices_mm)} positions"
                    + (f", **{far} match no cluster**" if far else "")
                    + " (centre and radius follow them)")
            else:
                self.kind.content = f"Sphere: {members} clusters inside"
        finally:
            self._syncing = False

    # ----------------------------------------------------------------------- save

    def save(self) -> bool:
        """Write the ROI file (atomically) and start the dry run; False if refused."""
        with self.lock:
            rois = self.model.to_rois(decimals=DECIMALS)
            if not rois:
                self.message("**Not saved.** An ROI file needs at least one ROI.")
                return False
            try:
                self.model.verify(rois)          # what the workflow will read back
            except EditError as exc:
                self.message(f"**Not saved.** {exc}")
                return False
            header = (f"ROIs of trial {self.trial}, written by `vessel4d rois` "
                      f"(vessel4d {vessel4d.__version__}); see docs/editor.md.\n"
                      "On the t = 0 graph, in mm: spheres (center_mm, radius_mm) and vertex "
                      "sets (vertices_mm:\nrest positions of clusters, each matched to the "
                      "nearest cluster within tolerance_mm).")
            write_rois(self.target_path, rois, header=header, decimals=DECIMALS)
        self.saved(self.target_path, "rois")
        return True


def open_roi_editor(trial: str, *, workdir=".", configfile="config/config.yaml",
                    host: str = "127.0.0.1", port: int = 8080) -> RoiEditor:
    """Start the ROI editor of ``trial`` in a workflow checkout (returns once serving).

    Raises
    ------
    InputError
        Missing config, sheet row or ``graph.h5``; an unreadable ROI file.
    """
    from vessel4d.study import trial_files

    files = trial_files(trial, workdir=workdir, configfile=configfile)
    return RoiEditor(trial, graph_path=files.artifact("graph.h5"),
                     metrics_path=files.artifact("metrics.h5"), rois_path=files.rois,
                     target_path=files.rois_target, workdir=files.workdir,
                     configfile=str(configfile), host=host, port=port)
