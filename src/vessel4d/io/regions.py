"""ROI definition files and curation files (small, reviewable YAML).

ROI file (``resources/rois/*.yaml``)::

    rois:
      - name: R1                 # short name, used in tables
        label: M1 mid segment    # human label, used in figures
        center_mm: [0.0, 0.0, 0.0]
        radius_mm: 3.0
      - name: B1                 # or a hand-picked vertex set (the paper's benchtop ROIs):
        vertices_mm:             # rest positions (t = 0) of graph vertices, matched to the
          - [1.2, 3.4, 5.6]      # nearest vertex like a curation file's entries
          - [1.9, 3.1, 5.2]
        tolerance_mm: 0.5        # optional: max distance from a position to its vertex

Curation file (``resources/curation/<trial>.yaml``), every key optional::

    tolerance_mm: 0.5            # max distance from a listed position to its vertex
    remove_clusters:             # rest positions (t = 0) of clusters to delete
      - [1.2, 3.4, 5.6]
    remove_edges:                # endpoint rest positions of edges to delete
      - [[0.0, 1.0, 2.0], [0.5, 1.5, 2.5]]
    crop:
      box: {min: [-10, -5, -5], max: [10, 5, 5]}
      planes:                    # keep the side the normal points to
        - {point: [12, 0, 0], normal: [-1, 0, 0]}
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from vessel4d.errors import InputError
from vessel4d.graph.curation import Curation

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_ROI_KEYS = {"name", "label", "center_mm", "radius_mm", "vertices_mm", "tolerance_mm"}


@dataclass(frozen=True)
class Roi:
    """A region of interest on the t = 0 graph (mm): a sphere, or a set of vertices.

    A vertex-set ROI (``vertices_mm`` not empty) holds the rest positions of its
    vertices, each matched to the nearest graph vertex within ``tolerance_mm``; its
    ``center_mm`` and ``radius_mm`` are then the positions' centroid and the radius of
    the sphere about it that holds them (at least ``tolerance_mm``), for display only.
    """

    name: str
    label: str
    center_mm: tuple[float, float, float]
    radius_mm: float
    vertices_mm: tuple[tuple[float, float, float], ...] = ()
    tolerance_mm: float = 0.5

    @property
    def is_vertex_set(self) -> bool:
        """Whether membership is by listed vertices rather than by the sphere."""
        return bool(self.vertices_mm)


def vertex_set_roi(name: str, vertices_mm, *, label: str | None = None,
                   tolerance_mm: float = 0.5) -> Roi:
    """A vertex-set :class:`Roi` with its display centre and radius."""
    positions = np.asarray(vertices_mm, dtype=np.float64).reshape(-1, 3)
    center = positions.mean(axis=0)
    radius = max(float(np.linalg.norm(positions - center, axis=1).max()), tolerance_mm)
    return Roi(name, label or name, tuple(center.tolist()), radius,
               tuple(tuple(row) for row in positions.tolist()), float(tolerance_mm))


def _positive_number(value, path: Path, field: str):
    # bool is an int in Python: `radius_mm: true` must not count as 1 mm.
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise InputError(f"{path}: {field} must be a positive finite number (mm), got {value!r}")
    return float(value)


def _load_yaml(path: Path, what: str):
    if not path.is_file():
        raise InputError(f"{path}: {what} file not found")
    try:
        with open(path, encoding="utf-8") as fh:
            return yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({exc})") from None


def _vector(value, path: Path, field: str, length: int = 3) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = None
    if array is None or array.shape != (length,) or not np.isfinite(array).all():
        raise InputError(f"{path}: {field} must be a list of {length} finite numbers (mm), "
                         f"got {value!r}")
    return array


def read_rois(path: str | os.PathLike) -> list[Roi]:
    """Read an ROI file.

    Returns
    -------
    list of Roi
        In file order.

    Raises
    ------
    InputError
        Missing file, bad YAML, missing or malformed fields, duplicate names.
    """
    path = Path(path)
    doc = _load_yaml(path, "ROI")
    if not isinstance(doc, dict) or not isinstance(doc.get("rois"), list) or not doc["rois"]:
        raise InputError(f"{path}: expected a top-level 'rois' list with at least one ROI")
    rois, seen = [], set()
    for k, entry in enumerate(doc["rois"]):
        where = f"rois[{k}]"
        if not isinstance(entry, dict):
            raise InputError(f"{path}: {where} must be a mapping with name and either "
                             f"center_mm + radius_mm or vertices_mm")
        if "name" not in entry:
            raise InputError(f"{path}: {where} is missing name")
        unknown = sorted(set(entry) - _ROI_KEYS)
        if unknown:
            raise InputError(f"{path}: {where} has unknown keys {unknown} (expected some of "
                             f"{sorted(_ROI_KEYS)})")
        name = str(entry["name"])
        if not _NAME.fullmatch(name):
            raise InputError(f"{path}: {where}.name {name!r} must be letters, digits, '_', '.', '-'")
        if name in seen:
            raise InputError(f"{path}: ROI name {name!r} appears twice")
        seen.add(name)
        label = str(entry.get("label", name))
        if "vertices_mm" in entry:
            sphere = [key for key in ("center_mm", "radius_mm") if key in entry]
            if sphere:
                raise InputError(f"{path}: {where} ({name}) has vertices_mm and "
                                 f"{', '.join(sphere)}: give a sphere or a vertex set, not both")
            listed = entry["vertices_mm"]
            if not isinstance(listed, list) or not listed:
                raise InputError(f"{path}: {where}.vertices_mm must be a non-empty list of "
                                 f"[x, y, z] rest positions (mm), got {listed!r}")
            positions = [_vector(v, path, f"{where}.vertices_mm[{i}]")
                         for i, v in enumerate(listed)]
            tolerance = _positive_number(entry.get("tolerance_mm", 0.5), path,
                                         f"{where}.tolerance_mm")
            rois.append(vertex_set_roi(name, positions, label=label, tolerance_mm=tolerance))
            continue
        missing = [key for key in ("center_mm", "radius_mm") if key not in entry]
        if missing:
            raise InputError(f"{path}: {where} is missing {', '.join(missing)} (or give "
                             f"vertices_mm)")
        if "tolerance_mm" in entry:
            raise InputError(f"{path}: {where}.tolerance_mm applies to vertices_mm only")
        center = _vector(entry["center_mm"], path, f"{where}.center_mm")
        radius = _positive_number(entry["radius_mm"], path, f"{where}.radius_mm")
        rois.append(Roi(name, label, tuple(center.tolist()), radius))
    return rois


_CURATION_KEYS = {"tolerance_mm", "remove_clusters", "remove_edges", "crop"}


def read_curation(path: str | os.PathLike) -> Curation:
    """Read a position-keyed curation file into a :class:`~vessel4d.graph.Curation`.

    Raises
    ------
    InputError
        Missing file, bad YAML, unknown keys, malformed positions.
    """
    path = Path(path)
    doc = _load_yaml(path, "curation")
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a mapping with keys {sorted(_CURATION_KEYS)}")
    unknown = sorted(set(doc) - _CURATION_KEYS)
    if unknown:
        raise InputError(f"{path}: unknown keys {unknown}; allowed: {sorted(_CURATION_KEYS)}")
    tolerance = doc.get("tolerance_mm", 0.5)
    if not isinstance(tolerance, (int, float)) or not tolerance > 0:
        raise InputError(f"{path}: tolerance_mm must be a positive number, got {tolerance!r}")
    clusters = [_vector(p, path, f"remove_clusters[{k}]")
                for k, p in enumerate(doc.get("remove_clusters") or [])]
    edges = []
    for k, pair in enumerate(doc.get("remove_edges") or []):
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise InputError(f"{path}: remove_edges[{k}] must be a pair of positions [[x,y,z],[x,y,z]]")
        edges.append([_vector(p, path, f"remove_edges[{k}][{e}]") for e, p in enumerate(pair)])
    crop = doc.get("crop") or {}
    if not isinstance(crop, dict) or set(crop) - {"box", "planes"}:
        raise InputError(f"{path}: crop must be a mapping with 'box' and/or 'planes'")
    box = None
    if "box" in crop:
        b = crop["box"]
        if not isinstance(b, dict) or set(b) != {"min", "max"}:
            raise InputError(f"{path}: crop.box must have exactly 'min' and 'max'")
        box = np.stack([_vector(b["min"], path, "crop.box.min"), _vector(b["max"], path, "crop.box.max")])
        if np.any(box[0] >= box[1]):
            raise InputError(f"{path}: crop.box.min must be below crop.box.max on every axis")
    planes = []
    for k, plane in enumerate(crop.get("planes") or []):
        if not isinstance(plane, dict) or set(plane) != {"point", "normal"}:
            raise InputError(f"{path}: crop.planes[{k}] must have exactly 'point' and 'normal'")
        normal = _vector(plane["normal"], path, f"crop.planes[{k}].normal")
        if not np.linalg.norm(normal) > 0:
            raise InputError(f"{path}: crop.planes[{k}].normal must be non-zero")
        planes.append([_vector(plane["point"], path, f"crop.planes[{k}].point"), normal])
    return Curation(
        remove_clusters=np.asarray(clusters, dtype=np.float64).reshape(-1, 3),
        remove_edges=np.asarray(edges, dtype=np.float64).reshape(-1, 2, 3),
        crop_box=box,
        crop_planes=np.asarray(planes, dtype=np.float64).reshape(-1, 2, 3),
        tolerance_mm=float(tolerance),
        source=str(path),
    )


def _rounded(array: np.ndarray, decimals: int):
    """Nested lists of plain floats (-0.0 -> 0.0), each innermost triple a :class:`_Flow`."""
    values = (np.round(np.asarray(array, dtype=np.float64), decimals) + 0.0).tolist()

    def flow(item):
        if item and isinstance(item[0], list):
            return [flow(x) for x in item]
        return _Flow(item)

    return flow(values)


class _Flow(list):
    """A list YAML writes on one line (a position, an edge's endpoint pair)."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _Flow, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data,
                                                           flow_style=True))


def _dump_yaml(path: str | os.PathLike, doc: dict, header: str) -> None:
    from vessel4d.io.artifact import atomic_path

    text = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100)
    comment = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines())
    with atomic_path(path) as tmp:
        tmp.write_text(comment + text, encoding="utf-8")


def curation_document(curation: Curation, *, decimals: int = 4) -> dict:
    """The YAML mapping of a curation (the inverse of :func:`read_curation`)."""
    doc: dict = {"tolerance_mm": float(curation.tolerance_mm)}
    if len(curation.remove_clusters):
        doc["remove_clusters"] = _rounded(curation.remove_clusters, decimals)
    if len(curation.remove_edges):
        doc["remove_edges"] = [_Flow(pair) for pair in _rounded(curation.remove_edges, decimals)]
    crop: dict = {}
    if curation.crop_box is not None:
        box = _rounded(curation.crop_box, decimals)
        crop["box"] = {"min": box[0], "max": box[1]}
    if len(curation.crop_planes):
        crop["planes"] = [{"point": p, "normal": n}
                          for p, n in _rounded(curation.crop_planes, decimals)]
    if crop:
        doc["crop"] = crop
    return doc


def write_curation(path: str | os.PathLike, curation: Curation, *, header: str = "",
                   decimals: int = 4) -> None:
    """Write a curation file atomically; :func:`read_curation` reads it back.

    Parameters
    ----------
    path : path-like
        Destination (``.yaml``).
    curation : Curation
        Positions in mm.
    header : str, optional
        Text written as ``#`` comment lines above the YAML (provenance, counts).
    decimals : int, optional
        Positions are rounded to this many decimals (1e-4 mm), far below any
        matching tolerance, so the file stays short and diffs stay readable.
    """
    _dump_yaml(path, curation_document(curation, decimals=decimals), header)


def write_roi_entries(path: str | os.PathLike, rois: list[dict], *, header: str) -> None:
    """Write ROI entries (``name``, ``label``, ``center_mm``, ``radius_mm`` dicts, already
    rounded) atomically as an ROI file in PyYAML's plain block layout, after a one-line
    ``# header``; :func:`read_rois` reads it back. The synthetic phantom's generated ROIs.
    """
    from vessel4d.io.artifact import atomic_path

    text = f"# {header}\n" + yaml.safe_dump({"rois": rois}, sort_keys=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_rois(path: str | os.PathLike, rois: list[Roi], *, header: str = "",
               decimals: int = 4) -> None:
    """Write an ROI file atomically; :func:`read_rois` reads it back.

    Raises
    ------
    InputError
        No ROI, a malformed name, duplicate names or a non-positive radius (the
        file would not read back).
    """
    if not rois:
        raise InputError(f"{path}: an ROI file needs at least one ROI")
    names = [roi.name for roi in rois]
    for name in names:
        if not _NAME.fullmatch(name):
            raise InputError(f"{path}: ROI name {name!r} must be letters, digits, '_', '.', '-'")
    if len(set(names)) != len(names):
        raise InputError(f"{path}: ROI names must be unique, got {names}")
    entries = []
    for roi in rois:
        if not (math.isfinite(roi.radius_mm) and roi.radius_mm > 0):
            raise InputError(f"{path}: ROI {roi.name}: radius_mm must be positive, "
                             f"got {roi.radius_mm!r}")
        if roi.is_vertex_set:
            entries.append({"name": roi.name, "label": roi.label,
                            "vertices_mm": [_rounded(v, decimals) for v in roi.vertices_mm],
                            "tolerance_mm": round(float(roi.tolerance_mm), decimals)})
            continue
        entries.append({"name": roi.name, "label": roi.label,
                        "center_mm": _rounded(roi.center_mm, decimals),
                        "radius_mm": round(float(roi.radius_mm), decimals)})
    _dump_yaml(path, {"rois": entries}, header)
