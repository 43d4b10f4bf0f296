"""What the editors show of a trial: the t = 0 graph, per-frame metric values and suggestions.

``metrics.h5`` holds values for the CURATED graph (its own vertex order); they are
mapped onto the uncurated ``graph.h5`` vertices by rest position (a vertex keeps its
exact float64 position through curation), and onto edges by their mapped endpoints.
Vertices and edges without a value (removed by the current curation) are NaN.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from vessel4d.errors import InputError
from vessel4d.graph.curation import Curation

GREY = np.array([150, 150, 150], dtype=np.uint8)


@dataclass(frozen=True)
class Graph:
    """The uncurated t = 0 graph.

    Attributes
    ----------
    positions : ndarray, shape (K, 3)
        Rest positions (mm).
    edges : ndarray of int64, shape (E, 2)
        Vertex index pairs (i < j).
    path : Path
        The ``graph.h5`` it was read from.
    """

    positions: np.ndarray
    edges: np.ndarray
    path: Path


@dataclass(frozen=True)
class FrameValues:
    """Metric values per frame on the uncurated graph (NaN: no value).

    Attributes
    ----------
    time_s : ndarray, shape (T,)
    displacement_mm : ndarray, shape (T, K)
        Displacement magnitude per vertex.
    stress_abs_mpa : ndarray, shape (T, E)
        |sigma_e| per edge.
    variant : str
        The tracks variant read (``scf`` or ``raw``).
    """

    time_s: np.ndarray
    displacement_mm: np.ndarray
    stress_abs_mpa: np.ndarray
    variant: str

    @property
    def n_frames(self) -> int:
        return len(self.time_s)


def load_graph(path: str | os.PathLike) -> Graph:
    """Read ``graph.h5`` (the uncurated graph).

    Raises
    ------
    InputError
        When the file is missing (it names the file and how to make it).
    """
    from vessel4d.io.artifact import open_artifact

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: graph not found; run snakemake (e.g. `snakemake --cores 2 "
                         f"{path}`) first, then start the editor again")
    with open_artifact(path, "graph") as art:
        positions = np.asarray(art["rest_positions"][()], dtype=np.float64)
        edges = np.asarray(art["edges"][()], dtype=np.int64)
    return Graph(positions, np.sort(edges, axis=1), path)


def load_frame_values(path: str | os.PathLike, graph: Graph, *, variant: str = "scf",
                      tolerance_mm: float = 1e-6) -> FrameValues | None:
    """Per-frame displacement and |stress| of ``metrics.h5`` on the graph's vertices/edges.

    Parameters
    ----------
    path : path-like
        ``metrics.h5``; None is returned when it does not exist (not run yet).
    graph : Graph
    variant : {"scf", "raw"}, optional
    tolerance_mm : float, optional
        Largest distance between a metrics vertex and the graph vertex it is mapped to.
    """
    from vessel4d.io.artifact import open_artifact

    path = Path(path)
    if not path.is_file():
        return None
    with open_artifact(path, "metrics") as art:
        time_s = np.asarray(art["time_s"][()], dtype=np.float64)
        rest = np.asarray(art["rest_positions"][()], dtype=np.float64)
        metric_edges = np.asarray(art["edges"][()], dtype=np.int64)
        displacement = np.asarray(art[f"{variant}/vertex_displacement_mm"][()], dtype=float)
        stress = np.abs(np.asarray(art[f"{variant}/edge_stress_mpa"][()], dtype=float))
    n_vertices, n_edges = len(graph.positions), len(graph.edges)
    distance, nearest = cKDTree(graph.positions).query(rest)
    matched = distance <= tolerance_mm
    vertex_values = np.full((len(time_s), n_vertices), np.nan)
    vertex_values[:, nearest[matched]] = displacement[:, matched]

    edge_values = np.full((len(time_s), n_edges), np.nan)
    mapped = np.where(matched, nearest, -1)[metric_edges]
    both = np.all(mapped >= 0, axis=1)
    ends = np.sort(mapped[both], axis=1)
    index = {(int(a), int(b)): e for e, (a, b) in enumerate(graph.edges.tolist())}
    rows = [index.get((int(a), int(b)), -1) for a, b in ends.tolist()]
    rows = np.asarray(rows, dtype=np.int64)
    found = rows >= 0
    edge_values[:, rows[found]] = stress[:, np.flatnonzero(both)[found]]
    return FrameValues(time_s, vertex_values, edge_values, variant)


def load_suggestions(path: str | os.PathLike) -> Curation | None:
    """The suggested curation (same YAML as a curation file), or None when absent."""
    from vessel4d.io.regions import read_curation

    path = Path(path)
    return read_curation(path) if path.is_file() else None


def vertex_and_edge_values(values: FrameValues, frame: int, quantity: str, edges: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, float]:
    """Values to colour vertices and edges by at ``frame``, and the colour-scale maximum.

    ``displacement``: vertices by their value, edges by the mean of their endpoints.
    ``stress``: edges by |sigma_e|, vertices by the mean over their edges with a value.
    The maximum is over all frames, so colours compare across the time slider.

    Returns
    -------
    vertex_values : ndarray, shape (K,)
    edge_values : ndarray, shape (E,)
    vmax : float
    """
    if quantity == "displacement":
        v = values.displacement_mm[frame]
        e = v[edges].mean(axis=1)
        vmax = np.nanmax(values.displacement_mm) if np.isfinite(values.displacement_mm).any() \
            else 0.0
    elif quantity == "stress":
        e = values.stress_abs_mpa[frame]
        n_vertices = values.displacement_mm.shape[1]
        ok = np.isfinite(e)
        total = np.zeros(n_vertices)
        count = np.zeros(n_vertices)
        for column in (0, 1):
            np.add.at(total, edges[ok, column], e[ok])
            np.add.at(count, edges[ok, column], 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            v = np.where(count > 0, total / count, np.nan)
        vmax = np.nanmax(values.stress_abs_mpa) if np.isfinite(values.stress_abs_mpa).any() \
            else 0.0
    else:
        raise ValueError(f"quantity must be displacement or stress, got {quantity!r}")
    return v, e, float(vmax)


def colour_map(values: np.ndarray, vmax: float, *, cmap: str = "viridis") -> np.ndarray:
    """RGB uint8 (N, 3) of ``values`` on ``[0, vmax]``; NaN values grey."""
    from matplotlib import colormaps

    values = np.asarray(values, dtype=np.float64)
    scaled = np.clip(np.nan_to_num(values / vmax if vmax > 0 else values * 0.0), 0, 1)
    rgb = (colormaps[cmap](scaled)[:, :3] * 255).round().astype(np.uint8)
    rgb[~np.isfinite(values)] = GREY
    return rgb
