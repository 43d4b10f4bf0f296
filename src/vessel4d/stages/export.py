"""ParaView export of a trial's tracked graph and t = 0 cluster cloud."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vessel4d.errors import InputError
from vessel4d.io import read_artifact
from vessel4d.stages.common import PathLike, VARIANTS, _primitives_at_t0


def export_paraview(tracks: PathLike, metrics_path: PathLike, trajectories: PathLike,
                    clusters: PathLike, out_dir: PathLike, out_ply: PathLike, *,
                    variant: str = "scf") -> None:
    """The tracked graph as a ParaView time series, and the t = 0 cluster cloud as PLY.

    Parameters
    ----------
    tracks, metrics_path : path-like
        The trial's ``tracks`` and ``metrics`` artifacts (same locked graph).
    trajectories, clusters : path-like
        The primitives and their t = 0 clustering (the PLY: kept primitives at t = 0,
        their colour and cluster id, -1 for DBSCAN noise).
    out_dir : path-like
        Folder of ``graph.pvd`` + ``graph_NN.vtp`` (:func:`vessel4d.io.vtk.write_vtk_series`):
        points = tracked vertices (mm); lines = edges; point data ``displacement_mm``
        (x(t) - x(0), vector) and ``displacement_magnitude_mm``; cell data ``stretch``,
        ``stress_mpa`` (signed sigma_e) and ``abs_stress_mpa``. Inside it, ``surface/``:
        ``surface.pvd`` + ``surface_NN.vtp``, the locked surface triangles on the same
        points with cell data ``max_principal_strain`` (E1), ``min_principal_strain``
        (E2) and ``area_ratio``.
    out_ply : path-like
        The cluster cloud.
    variant : {"scf", "raw"}
        Which tracks.
    """
    from vessel4d.io.vtk import write_point_cloud_ply, write_vtk_series

    if variant not in VARIANTS:
        raise InputError(f"export_paraview: variant must be one of {VARIANTS}, got {variant!r}")
    tr = read_artifact(tracks, "tracks")
    m = read_artifact(metrics_path, "metrics")
    vertices = tr[f"{variant}/vertices"]
    if not np.array_equal(tr["edges"], m["edges"]) or vertices.shape[1] != len(m["rest_positions"]):
        raise InputError(f"{metrics_path}: its graph is not the one of {tracks} "
                         f"(rerun the metrics stage)")
    if not np.array_equal(tr["faces"], m["faces"]):
        raise InputError(f"{metrics_path}: its surface triangles are not those of {tracks} "
                         f"(rerun the metrics stage)")
    stress = m[f"{variant}/edge_stress_mpa"]
    point_data = {"displacement_mm": vertices - vertices[:1],
                  "displacement_magnitude_mm": m[f"{variant}/vertex_displacement_mm"]}
    write_vtk_series(
        out_dir, tr["time_s"], vertices, tr["edges"], point_data=point_data,
        cell_data={"stretch": m[f"{variant}/edge_stretch"], "stress_mpa": stress,
                   "abs_stress_mpa": np.abs(stress)},
    )
    principal = m[f"{variant}/principal_strains"]
    write_vtk_series(
        Path(out_dir) / "surface", tr["time_s"], vertices, tr["faces"], point_data=point_data,
        cell_data={"max_principal_strain": principal[..., 0],
                   "min_principal_strain": principal[..., 1],
                   "area_ratio": m[f"{variant}/area_ratio"]},
        prefix="surface",
    )
    t0 = _primitives_at_t0(trajectories)
    cl = read_artifact(clusters, "clusters")
    keep = cl["keep"].astype(bool)
    write_point_cloud_ply(out_ply, t0["positions"][keep],
                          colors=np.clip(t0["colors"][keep], 0.0, 1.0),
                          scalars={"cluster": cl["labels"][keep].astype(np.float32)})
