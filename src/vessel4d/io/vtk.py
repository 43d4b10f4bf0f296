"""ParaView exports: a VTK time series of the tracked edge graph and a PLY cloud.

:func:`write_vtk_series` writes one folder::

    out_dir/
        graph.pvd          VTK Collection: one <DataSet> per frame, timestep = time_s
        graph_000.vtp      VTK XML PolyData of frame 0
        graph_001.vtp      ...
        ...

Frame numbers are zero-padded to the width of the frame count (``len(str(T))``
digits), so the files sort in frame order. Every ``.vtp`` holds the K tracked
vertices of one frame as points (Float64, millimetres, world frame), the E locked
edges as two-point lines (Int64 ``connectivity`` and ``offsets``, the same in every
frame), the per-vertex arrays as ``PointData`` and the per-edge arrays as
``CellData``, under the names given (e.g. ``displacement_mm`` as a 3-component
vector x(t) - x(0), ``displacement_magnitude_mm``, ``stretch``, ``abs_stress_mpa``),
plus a one-value ``FieldData`` array ``TimeValue`` (the frame's time in seconds), so
that a single ``.vtp`` opened on its own still knows its time.

:func:`write_point_cloud_ply` writes the t = 0 cluster cloud (or any point set) as
a binary little-endian PLY file with optional RGB and extra float properties.

Opening the series in ParaView: *File > Open* the ``.pvd`` file and press *Apply*;
the time toolbar then steps through the frames at their ``time_s``. The edges are
one-pixel lines: add *Filters > Tube* (radius ~0.1 mm) to see them as tubes, and
*Filters > Glyph* (sphere) for the vertices. Colour by any point array (vertex
displacement) or cell array (edge stretch, stress) from the colouring menu; for a
vector array choose *Magnitude* or one component. The PLY file opens directly with
*File > Open* (colour by its ``red/green/blue`` with *Map Scalars* off, or by an
extra property).

Both writers are deterministic (identical input gives identical bytes: no
timestamps, no host names, arrays in sorted name order) and atomic: the series is
written into a temporary sibling folder that is moved onto ``out_dir`` with
:func:`os.replace` (an existing ``out_dir`` is first renamed aside and deleted
afterwards, so a reader sees the old series or the new one, never a mixture; the
only window is the instant between the two renames, when ``out_dir`` is absent);
the PLY file goes through :func:`~vessel4d.io.artifact.atomic_path`. A failed
export leaves neither a partial result nor a temporary folder. Neither writer needs
VTK or ParaView to be installed.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Mapping
from xml.sax.saxutils import quoteattr

import numpy as np
import plyfile

from vessel4d.errors import InputError
from vessel4d.io.artifact import atomic_path, current_umask

__all__ = ["write_point_cloud_ply", "write_vtk_series"]

#: numpy kind + item size -> VTK XML ``type`` name (values stored little-endian).
_VTK_TYPES = {
    "i1": "Int8", "u1": "UInt8", "i2": "Int16", "u2": "UInt16", "i4": "Int32",
    "u4": "UInt32", "i8": "Int64", "u8": "UInt64", "f4": "Float32", "f8": "Float64",
}
_PREFIX_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_PLY_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_PLY_RESERVED = ("x", "y", "z", "red", "green", "blue")


# --------------------------------------------------------------------------- VTK series


def write_vtk_series(
    out_dir: str | os.PathLike,
    time_s: np.ndarray,
    vertices: np.ndarray,
    edges: np.ndarray,
    *,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
    prefix: str = "graph",
) -> Path:
    """Write the tracked edge graph as a ParaView time series (``.pvd`` + ``.vtp``).

    Parameters
    ----------
    out_dir : path-like
        Folder to create. An existing folder of that name is replaced as a whole
        (its old files are not kept); on error it is left untouched and no partial
        or temporary folder remains.
    time_s : ndarray, shape (T,)
        Frame times in seconds, finite and strictly increasing; written as the
        ``timestep`` of each frame in the ``.pvd`` (shortest exact ``repr``).
    vertices : ndarray, shape (T, K, 3)
        Vertex positions per frame in millimetres (world frame), finite; written
        as Float64 points.
    edges : ndarray of int, shape (E, 2) or (F, 3)
        Vertex index pairs in [0, K), written as E two-point lines, or vertex index
        triples, written as F triangles (polys); Int64 connectivity and offsets, cell
        e being row e.
    point_data : dict of str to ndarray, optional
        Per-vertex arrays, each shaped (T, K) (scalar) or (T, K, 3) (vector),
        e.g. ``{"displacement_mm": x - x[0], "displacement_magnitude_mm": d}``.
        Floating arrays must be finite and are stored as Float64 (Float32 if given
        as float32); integer and boolean arrays are stored as integers (bool as
        UInt8). Units are those of the caller (name them in the array name).
    cell_data : dict of str to ndarray, optional
        Per-cell (edge or triangle) arrays, each shaped (T, E), e.g. ``{"stretch": lam,
        "abs_stress_mpa": np.abs(sigma)}``; same dtype rules as ``point_data``.
    prefix : str, default "graph"
        Base name of the files: ``<prefix>.pvd`` and ``<prefix>_<frame>.vtp``.
        Letters, digits, ``_``, ``.`` and ``-``, starting with a letter or digit.

    Returns
    -------
    Path
        The ``.pvd`` file inside ``out_dir``.

    Raises
    ------
    vessel4d.errors.InputError
        (a ``ValueError``) naming the array and the expected shape when an input
        has the wrong shape, dtype or non-finite values, when an edge index is out
        of range, when times are not strictly increasing, or when a name is
        invalid or ``out_dir`` is an existing file.

    Notes
    -----
    Encoding: every ``DataArray`` is ``format="binary"``: the raw little-endian
    values, preceded by a UInt64 byte count (``header_type="UInt64"``), as one
    base64 string inline in the XML, uncompressed -- exactly what
    ``vtkXMLPolyDataWriter`` writes in binary mode without a compressor. This is
    exact (the float64 bits themselves, no decimal round trip), about 1.33 bytes
    per data byte (10.7 characters per float64 against ~19 for a full-precision
    ``repr`` in ascii), still a single self-contained text file per frame (unlike
    ``appended`` raw data, which embeds non-UTF-8 bytes), and byte-deterministic
    because it depends on the values only. Arrays are written in sorted name
    order, so the bytes do not depend on the order of the dicts either.
    """
    out_dir = Path(out_dir)
    target = Path(os.path.abspath(out_dir))
    time_s, vertices, edges, point_arrays, cell_arrays = _check_series(
        time_s, vertices, edges, point_data or {}, cell_data or {}, prefix)
    if target.exists() and not target.is_dir():
        raise InputError(f"{out_dir}: exists and is not a folder; cannot write a VTK series there")

    n_frames = time_s.shape[0]
    width = len(str(n_frames))
    names = [f"{prefix}_{t:0{width}d}.vtp" for t in range(n_frames)]
    corners = edges.shape[1]
    connectivity = edges.astype("<i8").ravel()
    offsets = np.arange(corners, corners * edges.shape[0] + 1, corners, dtype="<i8")
    lines = (_data_array("connectivity", connectivity, 1)
             + _data_array("offsets", offsets, 1))

    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    try:
        # mkdtemp makes a 0700 folder; give it the permissions a plain mkdir would.
        os.chmod(tmp, 0o777 & ~current_umask())
        for t, name in enumerate(names):
            text = _polydata_xml(
                time_s[t], vertices[t], lines, edges.shape[0], corners,
                [(n, a[t]) for n, a in point_arrays],
                [(n, a[t]) for n, a in cell_arrays])
            # Non-ASCII array names become character references: the file stays ASCII.
            (tmp / name).write_bytes(text.encode("ascii", "xmlcharrefreplace"))
        (tmp / f"{prefix}.pvd").write_bytes(_pvd_xml(time_s, names).encode("ascii"))
        _replace_folder(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir / f"{prefix}.pvd"


def _replace_folder(src: Path, dest: Path) -> None:
    """Move folder ``src`` onto ``dest``, replacing an existing ``dest`` folder.

    ``os.replace`` cannot rename onto a non-empty folder, so an existing ``dest``
    is first moved aside to a hidden sibling (restored if the second move fails)
    and deleted afterwards.
    """
    if not (dest.exists() or dest.is_symlink()):
        os.replace(src, dest)
        return
    old = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".old"))
    aside = old / "previous"
    os.replace(dest, aside)
    try:
        os.replace(src, dest)
    except BaseException:
        os.replace(aside, dest)
        shutil.rmtree(old, ignore_errors=True)
        raise
    if aside.is_symlink():
        aside.unlink()
    shutil.rmtree(old, ignore_errors=True)


def _check_series(time_s, vertices, edges, point_data, cell_data, prefix):
    if not isinstance(prefix, str) or not _PREFIX_RE.fullmatch(prefix):
        raise InputError(
            f"prefix: {prefix!r} is not a valid file prefix (expected letters, digits, "
            "'_', '.' or '-', starting with a letter or digit)")
    time_s = _real_array("time_s", time_s, "(T,)")
    if time_s.ndim != 1 or time_s.shape[0] < 1:
        raise InputError(f"time_s: shape {time_s.shape}, expected (T,) with T >= 1 frames")
    _check_finite("time_s", time_s)
    if time_s.shape[0] > 1 and not np.all(np.diff(time_s) > 0):
        raise InputError("time_s: frame times must be strictly increasing")
    n_frames = time_s.shape[0]

    vertices = _real_array("vertices", vertices, "(T, K, 3)")
    if vertices.ndim != 3 or vertices.shape[0] != n_frames or vertices.shape[2] != 3 \
            or vertices.shape[1] < 1:
        raise InputError(
            f"vertices: shape {vertices.shape}, expected (T, K, 3) = ({n_frames}, K, 3) "
            "with K >= 1 vertices [mm]")
    _check_finite("vertices", vertices)
    n_vertices = vertices.shape[1]

    edges = np.asarray(edges)
    if edges.dtype.kind not in "iu":
        raise InputError(f"edges: dtype {edges.dtype}, expected an integer array of shape (E, 2)")
    if edges.ndim != 2 or edges.shape[1] not in (2, 3):
        raise InputError(f"edges: shape {edges.shape}, expected (E, 2) vertex index pairs "
                         "or (F, 3) triangles")
    if edges.size and (edges.min() < 0 or edges.max() >= n_vertices):
        raise InputError(
            f"edges: vertex indices must lie in [0, {n_vertices}) (K = {n_vertices} vertices), "
            f"got range [{edges.min()}, {edges.max()}]")
    n_edges = edges.shape[0]

    point_arrays = _check_attributes(
        "point_data", point_data, n_frames, n_vertices, "K", allow_vectors=True)
    cell_arrays = _check_attributes(
        "cell_data", cell_data, n_frames, n_edges, "E", allow_vectors=False)
    return (time_s.astype(np.float64), vertices.astype("<f8"), edges.astype(np.int64),
            point_arrays, cell_arrays)


def _check_attributes(kind, data, n_frames, n_items, letter, *, allow_vectors):
    if not isinstance(data, Mapping):
        raise InputError(
            f"{kind}: expected a dict of array name -> array, got {type(data).__name__}")
    expected = (f"(T, {letter}) or (T, {letter}, 3) = ({n_frames}, {n_items}[, 3])"
                if allow_vectors else f"(T, {letter}) = ({n_frames}, {n_items})")
    arrays = []
    for name in sorted(data, key=str):
        if not isinstance(name, str) or not name or not name.isprintable() or name != name.strip():
            raise InputError(
                f"{kind}: array name {name!r} is not a non-empty printable string "
                "without leading or trailing spaces")
        label = f"{kind}[{name!r}]"
        array = np.asarray(data[name])
        if array.dtype == np.bool_:
            array = array.astype(np.uint8)
        elif array.dtype == np.float16:
            array = array.astype(np.float32)
        elif _type_key(array.dtype) not in _VTK_TYPES:
            raise InputError(f"{label}: dtype {array.dtype}, expected a real numeric or bool array")
        ok = (array.ndim == 2 or (allow_vectors and array.ndim == 3 and array.shape[2] == 3)) \
            and array.shape[:2] == (n_frames, n_items)
        if not ok:
            raise InputError(f"{label}: shape {array.shape}, expected {expected}")
        if array.dtype.kind == "f":
            _check_finite(label, array)
        arrays.append((name, array.astype(array.dtype.newbyteorder("<"))))
    return arrays


def _real_array(label, value, expected):
    array = np.asarray(value)
    if array.dtype == np.bool_ or array.dtype.kind not in "iuf":
        raise InputError(f"{label}: dtype {array.dtype}, expected a real array of shape {expected}")
    return array


def _check_finite(label, array):
    bad = ~np.isfinite(array)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(
            f"{label}: {int(bad.sum())} non-finite value(s) (first at index {index}); "
            "expected finite values")


def _type_key(dtype: np.dtype) -> str:
    return f"{dtype.kind}{dtype.itemsize}"


def _b64(array: np.ndarray) -> str:
    data = np.ascontiguousarray(array).tobytes()
    header = np.array([len(data)], dtype="<u8").tobytes()
    return base64.b64encode(header + data).decode("ascii")


def _data_array(name: str, array: np.ndarray, n_components: int, indent: str = "        ",
                n_tuples: int | None = None) -> str:
    vtk_type = _VTK_TYPES[_type_key(array.dtype)]
    # Field data has no piece to take its length from: it needs NumberOfTuples.
    tuples = "" if n_tuples is None else f' NumberOfTuples="{n_tuples}"'
    return (f'{indent}<DataArray type="{vtk_type}" Name={quoteattr(name)} '
            f'NumberOfComponents="{n_components}"{tuples} format="binary">\n'
            f"{indent}  {_b64(array)}\n"
            f"{indent}</DataArray>\n")


def _attribute_block(tag: str, arrays) -> str:
    if not arrays:
        return f"      <{tag}>\n      </{tag}>\n"
    body = "".join(
        _data_array(name, a, 1 if a.ndim == 1 else a.shape[1]) for name, a in arrays)
    return f"      <{tag}>\n{body}      </{tag}>\n"


def _polydata_xml(time_value, points, cells, n_cells, corners, point_arrays,
                  cell_arrays) -> str:
    n_lines, n_polys = (n_cells, 0) if corners == 2 else (0, n_cells)
    tag = "Lines" if corners == 2 else "Polys"
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
        "  <PolyData>\n"
        "    <FieldData>\n"
        + _data_array("TimeValue", np.array([time_value], dtype="<f8"), 1, "      ", 1)
        + "    </FieldData>\n"
        f'    <Piece NumberOfPoints="{points.shape[0]}" NumberOfVerts="0" '
        f'NumberOfLines="{n_lines}" NumberOfStrips="0" NumberOfPolys="{n_polys}">\n'
        + _attribute_block("PointData", point_arrays)
        + _attribute_block("CellData", cell_arrays)
        + "      <Points>\n"
        + _data_array("Points", points, 3)
        + "      </Points>\n"
        f"      <{tag}>\n"
        + cells
        + f"      </{tag}>\n"
        "    </Piece>\n"
        "  </PolyData>\n"
        "</VTKFile>\n"
    )


def _pvd_xml(time_s: np.ndarray, names: list[str]) -> str:
    datasets = "".join(
        f'    <DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(name)}/>\n'
        for t, name in zip(time_s, names))
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="Collection" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n'
        "  <Collection>\n"
        f"{datasets}"
        "  </Collection>\n"
        "</VTKFile>\n"
    )


# --------------------------------------------------------------------------- PLY cloud


def write_point_cloud_ply(
    path: str | os.PathLike,
    points: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    scalars: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write a point cloud (e.g. the t = 0 cluster primitives) as binary PLY.

    Parameters
    ----------
    path : path-like
        Destination ``.ply`` file; written atomically (a temporary file in the same
        folder moved into place), its folder created if needed.
    points : ndarray, shape (N, 3)
        Point positions in millimetres, finite. Written as ``double`` x, y, z,
        or as ``float`` when ``points`` is float32.
    colors : ndarray, shape (N, 3), optional
        RGB in [0, 1]; written as ``uchar`` red, green, blue = round(255 c).
    scalars : dict of str to ndarray, optional
        Extra per-point properties, each shaped (N,) and finite (e.g. cluster
        label, opacity, radius in mm), written in sorted name order as ``double``
        (``float`` for float32 input). Names are PLY identifiers (letters, digits
        and ``_``) other than x, y, z, red, green, blue.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    vessel4d.errors.InputError
        Naming the array and the expected shape or range.

    Notes
    -----
    One ``vertex`` element, binary little-endian, no comments or obj_info lines:
    identical input gives identical bytes.
    """
    points = _real_array("points", points, "(N, 3)")
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points: shape {points.shape}, expected (N, 3) [mm]")
    _check_finite("points", points)
    n_points = points.shape[0]
    xyz_type = "<f4" if points.dtype == np.float32 else "<f8"
    fields = [(axis, xyz_type) for axis in "xyz"]
    columns = [points[:, i] for i in range(3)]

    if colors is not None:
        colors = _real_array("colors", colors, "(N, 3)")
        if colors.shape != (n_points, 3):
            raise InputError(f"colors: shape {colors.shape}, expected (N, 3) = ({n_points}, 3)")
        _check_finite("colors", colors)
        if colors.size and (colors.min() < 0 or colors.max() > 1):
            raise InputError(
                f"colors: values in [{colors.min()}, {colors.max()}], expected RGB in [0, 1]")
        rgb = np.rint(colors.astype(np.float64) * 255.0).astype(np.uint8)
        fields += [(c, "u1") for c in ("red", "green", "blue")]
        columns += [rgb[:, i] for i in range(3)]

    scalars = scalars or {}
    if not isinstance(scalars, Mapping):
        raise InputError(f"scalars: expected a dict of name -> array, got {type(scalars).__name__}")
    for name in sorted(scalars, key=str):
        if not isinstance(name, str) or not _PLY_NAME_RE.fullmatch(name) \
                or name in _PLY_RESERVED:
            raise InputError(
                f"scalars: property name {name!r} is not a PLY identifier (letters, digits, '_') "
                f"or clashes with {', '.join(_PLY_RESERVED)}")
        label = f"scalars[{name!r}]"
        value = _real_array(label, scalars[name], "(N,)")
        if value.shape != (n_points,):
            raise InputError(f"{label}: shape {value.shape}, expected (N,) = ({n_points},)")
        _check_finite(label, value)
        fields.append((name, "<f4" if value.dtype == np.float32 else "<f8"))
        columns.append(value)

    vertex = np.empty(n_points, dtype=fields)
    for (name, _), column in zip(fields, columns):
        vertex[name] = column
    element = plyfile.PlyElement.describe(vertex, "vertex")
    ply = plyfile.PlyData([element], text=False, byte_order="<")
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            ply.write(fh)
    return path
