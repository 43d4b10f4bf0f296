"""The viser side shared by both editors: the graph at t = 0, its colouring and saving.

:class:`GraphView` draws the uncurated graph's clusters as points and its edges as
line segments, coloured by nothing, by displacement magnitude or by |sigma_e| at a
frame chosen with a slider (``metrics.h5``, when the workflow has made it), and
runs the post-save dry run of Snakemake in the background.
:class:`~vessel4d.editor.curate_ui.CurationEditor` and
:class:`~vessel4d.editor.rois_ui.RoiEditor` add their controls on top.

The server binds to 127.0.0.1 by default: the editor writes files in the user's
workflow checkout, so it is not for the network; reach it over SSH with
``ssh -L 8080:localhost:8080 workstation`` (docs/editor.md).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import viser
from scipy.spatial import cKDTree

from vessel4d.editor.dryrun import DryRun, dry_run
from vessel4d.editor.model import EditError
from vessel4d.editor.trial_data import FrameValues, Graph, colour_map, vertex_and_edge_values

COLOUR_CHOICES = ("none", "displacement", "|stress|")
_QUANTITY = {"displacement": "displacement", "|stress|": "stress"}
_UNIT = {"displacement": "mm", "|stress|": "MPa"}
PLAIN_VERTEX = np.array([40, 90, 160], dtype=np.uint8)      # no colouring: steel blue
PLAIN_EDGE = np.array([120, 150, 190], dtype=np.uint8)


def _viridis_legend(vmax: float, unit: str) -> str:
    return (f"<div style='display:flex;align-items:center;gap:6px;font-size:0.85em'>0"
            "<div style='flex:1;height:10px;background:linear-gradient(to right,"
            "#440154,#3b528b,#21918c,#5ec962,#fde725)'></div>"
            f"{vmax:.3g} {unit}</div>")


class GraphView:
    """A viser server showing one trial's t = 0 graph.

    Parameters
    ----------
    graph : Graph
        The uncurated graph (``graph.h5``).
    values : FrameValues or None
        Per-frame metric values mapped onto the graph; None: no colouring.
    title : str
        Markdown shown at the top of the panel.
    workdir, configfile : Path
        Where the post-save ``snakemake -n`` runs and the config it reads.
    host, port : optional
        Address to bind (127.0.0.1: this machine only).
    dry_run_timeout_s : float, optional
    """

    def __init__(self, graph: Graph, values: FrameValues | None, *, title: str,
                 workdir: Path, configfile: str, host: str = "127.0.0.1", port: int = 8080,
                 dry_run_timeout_s: float = 180.0):
        self.graph = graph
        self.values = values
        self.workdir = Path(workdir)
        self.configfile = configfile
        self.dry_run_timeout_s = dry_run_timeout_s
        self.lock = threading.RLock()
        self.last_dry_run: DryRun | None = None
        self._dry_run_done = threading.Event()
        self._dry_run_generation = 0
        self._nodes: dict[str, object] = {}
        distance = cKDTree(graph.positions).query(graph.positions, k=2)[0][:, 1]
        self.spacing_mm = float(np.median(distance)) if len(distance) else 1.0

        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        # A docked panel never covers the scene (clicks land on the graph, not the panel).
        self.server.gui.configure_theme(control_width="large", show_share_button=False,
                                        show_logo=False)
        self.server.gui.main_panel.dock_right()
        self._set_initial_camera()
        self.server.gui.add_markdown(title)
        self._add_display_controls()

    # ------------------------------------------------------------------ basics

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def stop(self) -> None:
        self.server.stop()

    def relative(self, path: Path) -> str:
        """``path`` relative to the workflow directory (as the sheet and docs name files)."""
        try:
            return Path(os.path.relpath(path, self.workdir)).as_posix()
        except ValueError:
            return str(path)

    def message(self, text: str) -> None:
        """Show ``text`` in the status panel (subclasses add their counts)."""
        raise NotImplementedError

    def action_button(self, label: str, action, *, color=None, hint=None):
        """A button that runs ``action()`` under the lock, reports and redraws.

        ``action`` returns False when it changed nothing; an :class:`EditError` it
        raises is shown as the reason the edit was not done.
        """
        button = self.server.gui.add_button(label, color=color, hint=hint)
        button.on_click(lambda _event: self._run_action(label, action))
        return button

    def action_group(self, label: str, actions: dict, *, hint=None):
        """One row of buttons ``{text: action}``, each run as :meth:`action_button`'s."""
        group = self.server.gui.add_button_group(label, tuple(actions), hint=hint)
        group.on_click(lambda event: self._run_action(event.target.value,
                                                      actions[event.target.value]))
        return group

    def _run_action(self, label: str, action) -> None:
        with self.lock:
            try:
                changed = action()
            except EditError as exc:
                self.message(f"**{label}: not done.** {exc}")
                return
            self.message(f"{label}: {'nothing to do' if changed is False else 'done'}.")
            self.redraw()

    def _set_initial_camera(self) -> None:
        """Look at the graph from the side of its long axis, slightly from above (+z up)."""
        points = self.graph.positions
        centre = points.mean(axis=0)
        axes = np.linalg.svd(points - centre, full_matrices=False)[2]
        long_axis = axes[0] * np.sign(axes[0][np.argmax(np.abs(axes[0]))])  # e.g. +x, not -x
        side = np.cross(long_axis, [0.0, 0.0, 1.0])
        if np.linalg.norm(side) < 1e-6:
            side = np.array([0.0, -1.0, 0.0])
        side /= np.linalg.norm(side)
        direction = np.cos(np.radians(25)) * side + np.sin(np.radians(25)) * np.array([0, 0, 1])
        extent = float(np.ptp((points - centre) @ long_axis)) or 1.0
        # Fit the length across a 1.5-aspect canvas (viser's vertical fov: 75 deg), 20 % margin.
        distance = 0.6 * extent / np.tan(np.radians(37.5)) / 1.5 + float(
            np.ptp(points, axis=0).max()) * 0.1
        self.server.initial_camera.look_at = tuple(centre)
        self.server.initial_camera.position = tuple(centre + distance * direction)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    def _add_display_controls(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Display"):
            choices = COLOUR_CHOICES if self.values is not None else ("none",)
            self.colour_by = gui.add_dropdown(
                "Colour by", choices, initial_value="none",
                hint="Colour clusters/edges by a metric at the frame below (metrics.h5, "
                     f"{self.values.variant if self.values else 'not found'} tracks)")
            frames = self.values.n_frames if self.values is not None else 1
            self.frame = gui.add_slider("Frame", 0, max(frames - 1, 1), 1, 0,
                                        disabled=self.values is None)
            self.frame_text = gui.add_markdown(self._frame_caption())
            self.legend = gui.add_html("")
            self.point_size = gui.add_number("Point size (mm)", round(0.4 * self.spacing_mm, 3),
                                             min=1e-3, step=0.01)
            self.add_display_options()
        for handle in (self.colour_by, self.frame, self.point_size):
            handle.on_update(lambda _: self.redraw())

    def add_display_options(self) -> None:
        """More controls in the Display folder (subclasses)."""

    def _frame_caption(self) -> str:
        if self.values is None:
            return "_No metrics.h5 yet: run the workflow to colour by displacement/stress._"
        frame = int(self.frame.value)
        return f"Frame {frame} of {self.values.n_frames - 1}: t = {self.values.time_s[frame]:.3f} s"

    # ----------------------------------------------------------------- colours

    def base_colours(self) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 of every vertex (K, 3) and edge (E, 3) under the current colouring."""
        n_vertices, n_edges = len(self.graph.positions), len(self.graph.edges)
        choice = self.colour_by.value
        if self.values is None or choice == "none":
            self.legend.content = ""
            return np.tile(PLAIN_VERTEX, (n_vertices, 1)), np.tile(PLAIN_EDGE, (n_edges, 1))
        frame = min(int(self.frame.value), self.values.n_frames - 1)
        v, e, vmax = vertex_and_edge_values(self.values, frame, _QUANTITY[choice],
                                            self.graph.edges)
        self.legend.content = _viridis_legend(vmax, _UNIT[choice]) + (
            "<div style='font-size:0.8em;color:#666'>grey: no value (not in the curated "
            "graph)</div>")
        return colour_map(v, vmax), colour_map(e, vmax)

    # ------------------------------------------------------------------ drawing

    def set_points(self, name: str, index: np.ndarray, colours: np.ndarray, *,
                   scale: float = 1.0) -> None:
        """(Re)draw the vertices ``index`` as one point cloud (removed when empty)."""
        old = self._nodes.pop(name, None)
        if old is not None:
            old.remove()
        if len(index) == 0:
            return
        self._nodes[name] = self.server.scene.add_point_cloud(
            name, self.graph.positions[index].astype(np.float32), colours,
            point_size=float(self.point_size.value) * scale, point_shape="circle",
            precision="float32", point_shading="flat")

    def set_edges(self, name: str, index: np.ndarray, colours: np.ndarray, *,
                  thickness_px: float = 2.0) -> None:
        """(Re)draw the edges ``index`` as line segments (removed when empty)."""
        old = self._nodes.pop(name, None)
        if old is not None:
            old.remove()
        if len(index) == 0:
            return
        segments = self.graph.positions[self.graph.edges[index]].astype(np.float32)
        colours = np.repeat(np.asarray(colours, dtype=np.uint8).reshape(-1, 1, 3), 2, axis=1) \
            if np.ndim(colours) == 2 else colours
        self._nodes[name] = self.server.scene.add_line_segments(
            name, segments, colours, thickness=thickness_px, thickness_units="screen")

    def redraw(self) -> None:
        """Redraw the scene from the editing state (subclasses)."""
        raise NotImplementedError

    # ---------------------------------------------------------------- dry run

    def saved(self, path: Path, command: str) -> None:
        """Report a written file (panel and terminal) and ask Snakemake what it reruns."""
        with self.lock:
            self.message(f"**Saved** `{self.relative(path)}`.")
            self.dry_run_text.content = "_Asking `snakemake -n` what the next run will do..._"
        print(f"vessel4d {command}: wrote {path}", flush=True)
        self.start_dry_run()

    def start_dry_run(self) -> None:
        """Run ``snakemake -n`` in the background and show its result when it is done."""
        with self.lock:
            self._dry_run_generation += 1
            generation = self._dry_run_generation
            self._dry_run_done.clear()

        def work():
            result = dry_run(self.workdir, self.configfile, timeout_s=self.dry_run_timeout_s)
            with self.lock:
                if generation != self._dry_run_generation:
                    return                       # a later save started another dry run
                self.last_dry_run = result
                self.show_dry_run(result)
                self._dry_run_done.set()

        threading.Thread(target=work, name="snakemake-dry-run", daemon=True).start()

    def show_dry_run(self, result: DryRun) -> None:
        """Put the dry run's job table in the panel and on stdout."""
        self.dry_run_text.content = dry_run_markdown(result)
        print(("Next snakemake run:\n" if result.ok else "") + result.text, flush=True)

    def wait_for_dry_run(self, timeout_s: float | None = None) -> DryRun | None:
        """The latest post-save dry run once it has finished, else None after ``timeout_s``."""
        return self.last_dry_run if self._dry_run_done.wait(timeout_s) else None


def dry_run_markdown(result: DryRun) -> str:
    heading = "**Next `snakemake` run will execute:**" if result.ok else \
        "**Could not ask Snakemake what will re-run:**"
    return f"{heading}\n\n```\n{result.text}\n```"
