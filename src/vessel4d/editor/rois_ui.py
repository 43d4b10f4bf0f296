"""``vessel4d rois``: the ROI editor's controls on top of :class:`GraphView`.

Mouse: a click on a cluster places a new ROI sphere centred on that cluster's rest
position; Shift+click selects the ROI sphere the click ray enters first. The
selected ROI's name, label, radius and centre are edited in the panel and applied
with one button (one undo step), docs/editor.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import vessel4d
from vessel4d.editor.model import EditError
from vessel4d.editor.picking import pick_sphere, pick_vertex
from vessel4d.editor.roi_model import RoiModel
from vessel4d.editor.server import GraphView
from vessel4d.editor.trial_data import load_frame_values, load_graph
from vessel4d.io.regions import read_rois, write_rois

NONE = "(none)"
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
        radius = float(np.median([roi.radius_mm for roi in rois])) if rois else 3.0
        self.model = RoiModel(rois, default_radius_mm=radius)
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
        started = self.relative(self.rois_path) if rois else "no ROI file"
        self.message(f"Started from {started} ({len(rois)} ROIs).")
        self.redraw()

    # ------------------------------------------------------------------ controls

    def _add_controls(self) -> None:
        gui = self.server.gui
        gui.add_markdown("Click a cluster: new ROI centred there · Shift+click a sphere: "
                         "select that ROI")
        self.new_radius = gui.add_number("New ROI radius (mm)", self.model.default_radius_mm,
                                         min=1e-3, step=0.1)
        with gui.add_folder("Selected ROI"):
            self.choice = gui.add_dropdown("ROI", self._choices(), initial_value=NONE)
            self.name = gui.add_text("Name", "")
            self.label = gui.add_text("Label", "")
            self.radius = gui.add_number("Radius (mm)", 1.0, min=1e-3, step=0.1)
            self.centre = gui.add_vector3("Centre (mm)", (0.0, 0.0, 0.0), step=0.1)
            self.action_button("Apply changes", self._apply_fields)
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

    def _apply_fields(self) -> bool:
        if self.model.selected is None:
            raise EditError("no ROI selected")
        return self.model.update(self.model.selected, name=self.name.value.strip(),
                                 label=self.label.value, radius_mm=float(self.radius.value),
                                 center_mm=self.centre.value)

    def _delete(self) -> bool:
        if self.model.selected is None:
            raise EditError("no ROI selected")
        return self.model.delete(self.model.selected)

    def _on_choice(self) -> None:
        if self._syncing:
            return
        with self.lock:
            names = [roi.name for roi in self.model.rois]
            value = self.choice.value
            self.model.select(names.index(value) if value in names else None)
            self.redraw()

    def message(self, text: str) -> None:
        self.status.content = f"{text}\n\n{len(self.model.rois)} ROIs."

    # --------------------------------------------------------------------- mouse

    def _on_click(self, event) -> None:
        with self.lock:
            vertex = pick_vertex(self.graph.positions, event.ray_origin, event.ray_direction,
                                 radius_mm=self.spacing_mm / 2)
            if vertex is None:
                self.message("No cluster under the cursor: no ROI placed.")
                return
            try:
                index = self.model.add(self.graph.positions[vertex],
                                       radius_mm=float(self.new_radius.value))
            except EditError as exc:
                self.message(f"**New ROI: not done.** {exc}")
                return
            self.message(f"New ROI {self.model.rois[index].name} at cluster {vertex}.")
            self.redraw()

    def _on_shift_click(self, event) -> None:
        with self.lock:
            rois = self.model.rois
            hit = pick_sphere([r.center_mm for r in rois], [r.radius_mm for r in rois],
                              event.ray_origin, event.ray_direction)
            self.model.select(hit)
            self.message("Selected " + (rois[hit].name if hit is not None else "nothing") + ".")
            self.redraw()

    # -------------------------------------------------------------------- drawing

    def redraw(self) -> None:
        with self.lock:
            vertex_rgb, edge_rgb = self.base_colours()
            everything_v = np.arange(len(self.graph.positions))
            self.set_points("/graph/clusters", everything_v, vertex_rgb)
            self.set_edges("/graph/edges", np.arange(len(self.graph.edges)), edge_rgb)
            for name in [n for n in self._nodes if n.startswith("/rois/")]:
                self._nodes.pop(name).remove()
            scene = self.server.scene
            for k, roi in enumerate(self.model.rois):
                selected = k == self.model.selected
                colour = SELECTED if selected else PALETTE[k % len(PALETTE)]
                self._nodes[f"/rois/{k}"] = scene.add_icosphere(
                    f"/rois/{k}", radius=roi.radius_mm, color=colour, position=roi.center_mm,
                    opacity=0.4 if selected else 0.25, cast_shadow=False, receive_shadow=False)
                self._nodes[f"/rois/{k}_label"] = scene.add_label(
                    f"/rois/{k}_label", roi.name, position=roi.center_mm,
                    anchor="center-center")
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
                return
            roi = self.model.rois[selected]
            self.choice.value = roi.name
            self.name.value, self.label.value = roi.name, roi.label
            self.radius.value = roi.radius_mm
            self.centre.value = tuple(roi.center_mm)
        finally:
            self._syncing = False

    # ----------------------------------------------------------------------- save

    def save(self) -> bool:
        """Write the ROI file (atomically) and start the dry run; False if refused."""
        with self.lock:
            rois = self.model.to_rois()
            if not rois:
                self.message("**Not saved.** An ROI file needs at least one ROI.")
                return False
            header = (f"ROIs of trial {self.trial}, written by `vessel4d rois` "
                      f"(vessel4d {vessel4d.__version__}); see docs/editor.md.\n"
                      "Spheres on the t = 0 graph: centre and radius in mm.")
            write_rois(self.target_path, rois, header=header)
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
