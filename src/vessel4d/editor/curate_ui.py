"""``vessel4d curate``: the curation editor's controls on top of :class:`GraphView`.

Mouse: a click selects the cluster under the cursor (the nearest to the camera of
those within the pick radius of the click ray), else the nearest edge within the
pick radius, else clears the selection; Shift+click toggles a cluster or edge in or
out of the selection; Shift+drag draws a box and adds the clusters inside it (as
projected by the browser's camera). Everything else is a button (docs/editor.md).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

import vessel4d
from vessel4d.editor.model import CurationModel, EditError
from vessel4d.editor.picking import in_rectangle, pick_edge, pick_vertex, project
from vessel4d.editor.server import GraphView
from vessel4d.editor.trial_data import load_frame_values, load_graph, load_suggestions
from vessel4d.errors import InputError
from vessel4d.io.artifact import sha256_path
from vessel4d.io.regions import read_curation, write_curation

SELECTED = np.array([230, 20, 20], dtype=np.uint8)         # red: not in viridis
SUGGESTED = np.array([255, 140, 0], dtype=np.uint8)        # orange
REMOVED = np.array([205, 205, 205], dtype=np.uint8)        # pale grey
DECIMALS = 4            # positions in the file: 1e-4 mm, far below any matching tolerance


class CurationEditor(GraphView):
    """Curation editor of one trial.

    Parameters
    ----------
    trial : str
    graph_path, metrics_path, suggestions_path : Path
        ``results/trials/<trial>/graph.h5`` (must exist), ``metrics.h5`` and
        ``curation_suggested.yaml`` (both optional).
    curation_path : Path
        The curation file the workflow reads for the trial: read at start when it
        exists, written by Save.
    workdir : Path
        The workflow directory (the post-save dry run runs there).
    configfile : str
        The study config, relative to ``workdir``.
    host, port : optional
    """

    def __init__(self, trial: str, *, graph_path: Path, metrics_path: Path,
                 suggestions_path: Path, curation_path: Path, workdir: Path,
                 configfile: str, host: str = "127.0.0.1", port: int = 8080):
        graph = load_graph(graph_path)
        initial = read_curation(curation_path) if Path(curation_path).is_file() else None
        suggested, note = load_suggestions(suggestions_path), ""
        try:
            self.model = CurationModel(graph.positions, graph.edges, initial=initial,
                                       suggested=suggested)
        except InputError as exc:
            if suggested is None:
                raise
            # Stale suggestions (another reconstruction) must not lock the user out.
            note = f" Suggestions ignored: {exc}"
            print(f"vessel4d curate: suggestions ignored: {exc}", flush=True)
            suggested = None
            self.model = CurationModel(graph.positions, graph.edges, initial=initial)
        self.trial = trial
        self.curation_path = Path(curation_path)
        self.suggestions_path = Path(suggestions_path)
        values = load_frame_values(metrics_path, graph)
        super().__init__(graph, values, title=f"### vessel4d curate · `{trial}`",
                         workdir=workdir, configfile=configfile, host=host, port=port)
        self._add_controls(has_suggestions=suggested is not None)
        scene = self.server.scene
        scene.on_click()(lambda event: self._on_click(event, toggle=False))
        scene.on_click(modifier="shift")(lambda event: self._on_click(event, toggle=True))
        scene.on_rect_select(modifier="shift")(self._on_box)
        started = "existing curation " + self.relative(self.curation_path) \
            if initial is not None else "no curation file yet"
        self.message(f"Started from {started}.{note}")
        self.redraw()

    # ------------------------------------------------------------------ controls

    def add_display_options(self) -> None:
        self.show_removed = self.server.gui.add_checkbox(
            "Show removed", True, hint="Draw removed clusters and edges in pale grey")
        self.show_removed.on_update(lambda _: self.redraw())

    def _add_controls(self, *, has_suggestions: bool) -> None:
        gui = self.server.gui
        gui.add_markdown("Click: select a cluster (else an edge) · Shift+click: toggle · "
                         "Shift+drag: add the clusters in a box")
        with gui.add_folder("Selection"):
            self.pick_radius = gui.add_number("Pick radius (mm)", round(self.spacing_mm / 2, 3),
                                              min=1e-3, step=0.05)
            self.action_button("Delete selected", self.model.delete_selected, color="red",
                               hint="Remove the selected clusters (with their edges) and edges")
            self.action_group("Selected", {"Restore selected": self.model.restore_selected,
                                           "Clear selection": self.model.clear_selection},
                              hint="Restore: un-delete the selected clusters/edges (cropped "
                                   "ones stay cropped)")
        if has_suggestions:
            with gui.add_folder("Suggestions"):
                gui.add_markdown(f"From `{self.relative(self.suggestions_path)}`, "
                                 "drawn in orange.")
                model = self.model
                self.action_group("All", {"Accept all": model.accept_suggestions,
                                          "Reject all": model.reject_suggestions})
                self.action_group("Selected", {
                    "Accept selected": lambda: model.accept_suggestions(selected_only=True),
                    "Reject selected": lambda: model.reject_suggestions(selected_only=True)},
                    hint="Only the selected suggested clusters/edges (crops: All only)")
        lo, hi = self.graph.positions.min(axis=0), self.graph.positions.max(axis=0)
        with gui.add_folder("Crop", expand_by_default=False):
            self.box_min = gui.add_vector3("Box min (mm)", tuple(np.round(lo, 2)), step=0.1)
            self.box_max = gui.add_vector3("Box max (mm)", tuple(np.round(hi, 2)), step=0.1)
            self.preview_box = gui.add_checkbox("Preview box", False,
                                                hint="Draw the box above as a wireframe")
            self.action_group("Box", {
                "Apply box crop": lambda: self.model.set_crop_box(self.box_min.value,
                                                                  self.box_max.value),
                "Clear box crop": self.model.clear_crop_box},
                hint="Apply: remove the clusters outside the box (replaces an earlier box)")
            centre = tuple(np.round((lo + hi) / 2, 2))
            self.plane_point = gui.add_vector3("Plane point (mm)", centre, step=0.1)
            self.plane_normal = gui.add_vector3("Plane normal", (1.0, 0.0, 0.0), step=0.1)
            self.action_group("Plane", {
                "Add plane crop": lambda: self.model.add_crop_plane(self.plane_point.value,
                                                                    self.plane_normal.value),
                "Clear plane crops": self.model.clear_crop_planes},
                hint="Add: keep the side of the plane the normal points to")
        for handle in (self.box_min, self.box_max, self.preview_box):
            handle.on_update(lambda _: self._draw_box_preview())
        self.action_group("History", {"Undo": self.model.undo, "Redo": self.model.redo},
                          hint="Every edit, including accepting/rejecting suggestions")
        self.save_button = gui.add_button("Save", color="green",
                                          hint=f"Write {self.relative(self.curation_path)}")
        self.save_button.on_click(lambda _: self.save())
        self.status = gui.add_markdown("")
        self.dry_run_text = gui.add_markdown("")

    def message(self, text: str) -> None:
        """Show ``text`` with the current counts in the status panel."""
        s = self.model.summary()
        self.status.content = (
            f"{text}\n\n"
            f"Clusters: {s['vertices'] - s['vertices_removed']} of {s['vertices']} kept "
            f"({s['clusters_deleted']} deleted, {s['vertices_cropped']} cropped) · "
            f"edges: {s['edges'] - s['edges_removed']} of {s['edges']} kept "
            f"({s['edges_deleted']} deleted)  \n"
            f"Selected: {s['selected_vertices']} clusters, {s['selected_edges']} edges · "
            f"suggested: {s['suggested_vertices']} clusters, {s['suggested_edges']} edges")

    # --------------------------------------------------------------------- mouse

    def _on_click(self, event, *, toggle: bool) -> None:
        with self.lock:
            radius = float(self.pick_radius.value)
            vertex = pick_vertex(self.graph.positions, event.ray_origin, event.ray_direction,
                                 radius_mm=radius)
            edge = None if vertex is not None else pick_edge(
                self.graph.positions, self.graph.edges, event.ray_origin, event.ray_direction,
                radius_mm=radius)
            vertices = [] if vertex is None else [vertex]
            edges = [] if edge is None else [edge]
            if toggle:
                self.model.select(vertices=vertices, edges=edges, mode="toggle")
            else:
                self.model.select(vertices=vertices, edges=edges, mode="replace")
            what = f"cluster {vertex}" if vertex is not None else (
                f"edge {edge}" if edge is not None else "nothing")
            self.message(f"Clicked {what}.")
            self.redraw()

    def _on_box(self, event) -> None:
        camera = event.client.camera
        with self.lock:
            uv, depth = project(self.graph.positions, position=camera.position,
                                wxyz=camera.wxyz, fov_rad=camera.fov, aspect=camera.aspect)
            inside = np.flatnonzero(in_rectangle(uv, depth, event.screen_min, event.screen_max))
            self.model.select(vertices=inside, mode="add")
            self.message(f"Box added {len(inside)} clusters to the selection.")
            self.redraw()

    # -------------------------------------------------------------------- drawing

    def _draw_box_preview(self) -> None:
        with self.lock:
            old = self._nodes.pop("/crop/preview", None)
            if old is not None:
                old.remove()
            lo, hi = np.asarray(self.box_min.value), np.asarray(self.box_max.value)
            if not self.preview_box.value or np.any(hi <= lo):
                return
            self._nodes["/crop/preview"] = self.server.scene.add_box(
                "/crop/preview", color=(230, 20, 20), dimensions=tuple(hi - lo),
                wireframe=True, position=tuple((lo + hi) / 2), cast_shadow=False,
                receive_shadow=False)

    def redraw(self) -> None:
        with self.lock:
            model = self.model
            vertex_rgb, edge_rgb = self.base_colours()
            removed_v, removed_e = model.vertex_removed_mask(), model.edge_removed_mask()
            suggested_v, suggested_e = model.suggested_vertex_mask(), model.suggested_edge_mask()
            selected_v = np.zeros(len(removed_v), dtype=bool)
            selected_v[list(model.selected_vertices)] = True
            selected_e = np.zeros(len(removed_e), dtype=bool)
            selected_e[list(model.selected_edges)] = True
            show_removed = bool(self.show_removed.value)

            plain_v = ~removed_v & ~suggested_v & ~selected_v
            self.set_points("/graph/clusters", np.flatnonzero(plain_v), vertex_rgb[plain_v])
            gone_v = np.flatnonzero(removed_v & ~selected_v) if show_removed else []
            self.set_points("/graph/removed_clusters", gone_v, REMOVED, scale=0.6)
            self.set_points("/graph/suggested_clusters",
                            np.flatnonzero(suggested_v & ~selected_v), SUGGESTED, scale=1.4)
            self.set_points("/graph/selected_clusters", np.flatnonzero(selected_v), SELECTED,
                            scale=1.3)
            plain_e = ~removed_e & ~suggested_e & ~selected_e
            self.set_edges("/graph/edges", np.flatnonzero(plain_e), edge_rgb[plain_e])
            gone_e = np.flatnonzero(removed_e & ~selected_e) if show_removed else []
            self.set_edges("/graph/removed_edges", gone_e, np.tile(REMOVED, (len(gone_e), 1)),
                           thickness_px=1.0)
            sugg = np.flatnonzero(suggested_e & ~selected_e)
            self.set_edges("/graph/suggested_edges", sugg, np.tile(SUGGESTED, (len(sugg), 1)),
                           thickness_px=6.0)
            sel = np.flatnonzero(selected_e)
            self.set_edges("/graph/selected_edges", sel, np.tile(SELECTED, (len(sel), 1)),
                           thickness_px=6.0)
            self.frame_text.content = self._frame_caption()

    # ----------------------------------------------------------------------- save

    def save(self) -> bool:
        """Write the curation file (atomically) and start the dry run; False if refused."""
        with self.lock:
            curation = self.model.to_curation(source=str(self.curation_path))
            rounded = replace(
                curation, remove_clusters=np.round(curation.remove_clusters, DECIMALS),
                remove_edges=np.round(curation.remove_edges, DECIMALS),
                crop_box=None if curation.crop_box is None else np.round(curation.crop_box,
                                                                         DECIMALS),
                crop_planes=np.round(curation.crop_planes, DECIMALS))
            try:
                self.model.verify(rounded)          # what the workflow will read back
            except EditError as exc:
                self.message(f"**Not saved.** {exc}")
                return False
            s = self.model.summary()
            graph_name = self.relative(self.graph.path)
            header = (
                f"Curation of trial {self.trial}, written by `vessel4d curate` "
                f"(vessel4d {vessel4d.__version__}); see docs/editor.md.\n"
                f"Graph: {graph_name} ({s['vertices']} clusters, {s['edges']} edges), "
                f"sha256 {sha256_path(self.graph.path)}.\n"
                f"Keeps {s['vertices'] - s['vertices_removed']} clusters and "
                f"{s['edges'] - s['edges_removed']} edges: {s['clusters_deleted']} clusters "
                f"and {s['edges_deleted']} edges deleted, {s['vertices_cropped']} clusters "
                "cropped.\nPositions are rest positions at t = 0 in mm.")
            write_curation(self.curation_path, curation, header=header, decimals=DECIMALS)
        self.saved(self.curation_path, "curate")
        return True


def open_curation_editor(trial: str, *, workdir=".", configfile="config/config.yaml",
                         host: str = "127.0.0.1", port: int = 8080) -> CurationEditor:
    """Start the curation editor of ``trial`` in a workflow checkout (returns once serving).

    Raises
    ------
    InputError
        Missing config, sheet row or ``graph.h5``; a curation or suggestion file that
        does not apply to the graph.
    """
    from vessel4d.study import trial_files

    files = trial_files(trial, workdir=workdir, configfile=configfile)
    return CurationEditor(
        trial, graph_path=files.artifact("graph.h5"), metrics_path=files.artifact("metrics.h5"),
        suggestions_path=files.artifact("curation_suggested.yaml"),
        curation_path=files.curation, workdir=files.workdir, configfile=str(configfile),
        host=host, port=port)
