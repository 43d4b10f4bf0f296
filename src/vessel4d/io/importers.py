"""Importers that turn reconstruction exports into ``trajectories`` data.

Every importer returns a plain ``dict[str, numpy.ndarray]`` whose keys and dtypes
are those of the :data:`~vessel4d.io.formats.TRAJECTORIES` spec (``positions``
float32 mm, ``colors`` float32 RGB in [0, 1], ``time_s`` float64 s and, where the
source has them, ``opacity``, ``scales`` and ``valid``), ready to be passed to
``vessel4d.io.write_artifact(path, "trajectories", data, ...)``.

Supported sources (:data:`SOURCE_FORMATS`):

``"trajectories-h5"``
    An existing ``trajectories`` artifact (:func:`import_trajectories_h5`).
``"ply-4dgs"``
    A folder of per-frame PLY files as written by the reference 4DGaussians
    implementation (:func:`import_ply_folder`); its frame times and scale may come
    from the record of the ``vessel4d export-dnerf`` it was trained on
    (:func:`read_export_record`).
``"npy-xyzrgb"``
    A NumPy ``.npy`` array of shape (T, N, 6) holding XYZRGB
    (:func:`import_npy_xyzrgb`).

Every problem with the input raises :class:`~vessel4d.errors.InputError` with a
message naming the file, the problem and what was expected. User files are never
unpickled.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from pathlib import Path

import numpy as np
import plyfile
import yaml

from vessel4d.errors import InputError
from vessel4d.io.artifact import read_artifact

__all__ = [
    "EXPORT_RECORD",
    "SOURCE_FORMATS",
    "export_record_path",
    "import_npy_xyzrgb",
    "import_ply_folder",
    "import_trajectories_h5",
    "load_trajectories",
    "read_export_record",
]

#: Values accepted by :func:`load_trajectories` for ``source_format``.
SOURCE_FORMATS = ("trajectories-h5", "ply-4dgs", "npy-xyzrgb")

#: File name of the record ``vessel4d export-dnerf`` writes into its export folder.
EXPORT_RECORD = "vessel4d_export.yaml"

#: Zeroth-order real spherical harmonic, Y_0^0 = 1 / (2 sqrt(pi)).
SH_C0 = 0.28209479177387814

_XYZ = ("x", "y", "z")
_F_DC = ("f_dc_0", "f_dc_1", "f_dc_2")
_SCALE = ("scale_0", "scale_1", "scale_2")
#: Vertex properties read from frame 0 (positions, colour, opacity, scales).
_PLY_FIRST_FRAME_PROPS = _XYZ + _F_DC + ("opacity",) + _SCALE
#: Vertex properties read from every later frame (positions and scales).
_PLY_FRAME_PROPS = _XYZ + _SCALE
_INT_RE = re.compile(r"\d+")


# --------------------------------------------------------------------------- checks


def _check_mm_per_unit(mm_per_unit, source) -> float:
    try:
        value = float(mm_per_unit)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(mm_per_unit, bool) or not math.isfinite(value) or value <= 0:
        raise InputError(
            f"{source}: mm_per_unit must be a finite number > 0 "
            f"(millimetres per source unit), got {mm_per_unit!r}"
        )
    return value


def _resolve_time(n_frames: int, fps, time_s, source) -> np.ndarray:
    """Frame times (T,) float64 s from exactly one of ``fps`` and ``time_s``."""
    if (fps is None) == (time_s is None):
        raise InputError(
            f"{source}: give exactly one of fps (frames per second, > 0) or time_s "
            f"({n_frames} strictly increasing frame times in s); got "
            f"{'both' if fps is not None else 'neither'}"
        )
    if fps is not None:
        try:
            rate = float(fps)
        except (TypeError, ValueError):
            rate = math.nan
        if isinstance(fps, bool) or not math.isfinite(rate) or rate <= 0:
            raise InputError(f"{source}: fps must be a finite number > 0, got {fps!r}")
        return np.arange(n_frames, dtype=np.float64) / rate
    try:
        times = np.asarray(time_s, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(
            f"{source}: time_s must be {n_frames} numbers (frame times in s), "
            f"got {time_s!r}"
        ) from None
    if times.shape != (n_frames,):
        raise InputError(
            f"{source}: time_s has shape {times.shape}, expected ({n_frames},): "
            f"one time per frame"
        )
    if not np.isfinite(times).all():
        raise InputError(f"{source}: time_s contains NaN or inf; expected finite times in s")
    if n_frames > 1 and not (np.diff(times) > 0).all():
        first = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise InputError(
            f"{source}: time_s must be strictly increasing, but time_s[{first + 1}] = "
            f"{float(times[first + 1])!r} <= time_s[{first}] = {float(times[first])!r}"
        )
    return np.ascontiguousarray(times)


def _check_frame_count(n_frames: int, source) -> None:
    if n_frames < 2:
        raise InputError(
            f"{source}: found {n_frames} frame(s), expected at least 2 frames "
            f"for a 4D reconstruction"
        )


def _first_nonfinite(array: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first NaN/inf of ``array`` in C order, or None."""
    bad = ~np.isfinite(array)
    if not bad.any():
        return None
    return tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), array.shape))


# ------------------------------------------------------------------------------ PLY


def _frame_number(path: Path) -> int:
    numbers = _INT_RE.findall(path.stem)
    if not numbers:
        raise InputError(
            f"{path}: PLY file name has no frame number; expected the last integer "
            f"in the stem to give the frame, e.g. 'time_00012.ply' or 'frame_3.ply'"
        )
    return int(numbers[-1])


def _ordered_ply_files(folder: Path) -> list[Path]:
    if not folder.exists():
        raise InputError(f"{folder}: folder not found (expected a folder of per-frame .ply files)")
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder (expected a folder of per-frame .ply files)")
    files = [p for p in folder.iterdir() if p.suffix.lower() == ".ply" and p.is_file()]
    if not files:
        raise InputError(f"{folder}: no .ply files found (expected one PLY file per frame)")
    by_frame: dict[int, Path] = {}
    for path in sorted(files):
        number = _frame_number(path)
        if number in by_frame:
            raise InputError(
                f"{path}: frame number {number} is also used by {by_frame[number].name}; "
                f"expected one .ply file per frame number"
            )
        by_frame[number] = path
    return [by_frame[k] for k in sorted(by_frame)]


def _read_vertices(path: Path, required: tuple[str, ...]) -> np.ndarray:
    """The vertex element of ``path`` as a structured array (lazy for binary files)."""
    try:
        ply = plyfile.PlyData.read(str(path))
    except (plyfile.PlyParseError, ValueError, OSError, EOFError, IndexError,
            TypeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable PLY file ({exc})") from None
    try:
        vertices = ply["vertex"].data
    except KeyError:
        names = [el.name for el in ply.elements]
        raise InputError(
            f"{path}: PLY file has no 'vertex' element (elements: {names}); expected "
            f"the Gaussian primitives as a 'vertex' element"
        ) from None
    present = set(vertices.dtype.names or ())
    missing = [name for name in required if name not in present]
    if missing:
        raise InputError(
            f"{path}: PLY vertex element is missing properties {missing}; expected "
            f"{list(required)} (4DGaussians export: x y z, f_dc_0..2, opacity as a "
            f"logit, scale_0..2 as log scales)"
        )
    return vertices


def _columns(vertices: np.ndarray, names: tuple[str, ...], path: Path) -> np.ndarray:
    """Stack the named scalar properties into an (N, len(names)) float64 array."""
    out = np.empty((len(vertices), len(names)), dtype=np.float64)
    for j, name in enumerate(names):
        try:
            out[:, j] = vertices[name]
        except (TypeError, ValueError):
            raise InputError(
                f"{path}: PLY vertex property {name!r} is not a scalar number "
                f"(type {vertices.dtype[name]}); expected a float property"
            ) from None
    bad = _first_nonfinite(out)
    if bad is not None:
        raise InputError(
            f"{path}: PLY vertex property {names[bad[1]]!r} of vertex {bad[0]} is "
            f"{out[bad]!r}; expected finite values (no NaN or inf)"
        )
    return out


def _to_float32(values: np.ndarray, what: str, path, *, missing=None) -> np.ndarray:
    """float32 copy; refuses values that overflow it (``missing``: (T, N) entries that
    may be non-finite, checked by the caller)."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = values.astype(np.float32)
    finite = np.isfinite(out)
    if missing is not None:
        finite |= missing[..., None]
    if not finite.all():
        raise InputError(
            f"{path}: {what} overflows float32 after unit conversion; expected "
            f"values below {float(np.finfo(np.float32).max):.3g}"
        )
    return out


def import_ply_folder(
    folder: str | os.PathLike,
    *,
    mm_per_unit: float | None = None,
    fps: float | None = None,
    time_s=None,
    export_record: str | os.PathLike | None = None,
) -> dict[str, np.ndarray]:
    """Import a folder of per-frame 4DGaussians PLY files.

    Every ``*.ply`` file of ``folder`` (not its sub-folders) is one frame; frames
    are ordered by the last integer in the file stem, numerically
    (``time_2.ply`` before ``time_10.ply``). Each file holds a ``vertex`` element
    with the properties ``x y z``, ``f_dc_0..2`` (degree-0 SH colour),
    ``opacity`` (logit) and ``scale_0..2`` (log of the 1-sigma axes), binary or
    ascii. Other properties (``nx ny nz``, ``f_rest_*``, ``rot_0..3``) are ignored.
    Colour and opacity are taken from the first frame; only positions and scales
    are read from later frames.

    The reference's ``export_perframe_3DGS.py`` writes
    ``<model_path>/gaussian_pertimestamp/time_<index:05d>.ply``, one file per *test
    camera* (``index`` counts the test frames), each the Gaussians at that camera's
    time. With one test view that is one file per frame; with two, every time
    appears twice. Two frames with identical positions of every primitive are
    therefore refused (a deformation field gives different times different
    positions), and with ``export_record`` the file count must equal the export's
    frame count.

    Parameters
    ----------
    folder : path-like
        Folder of per-frame ``.ply`` files.
    mm_per_unit : float, optional, keyword-only
        Millimetres per reconstruction unit (finite, > 0); positions and scales
        are multiplied by it. Default: the export record's
        ``import_with.mm_per_unit``, or 1 without a record.
    fps : float, optional, keyword-only
        Frame rate in frames per second (> 0); frame ``k`` is at ``k / fps`` s.
    time_s : array-like of shape (T,), optional, keyword-only
        Explicit frame times in s (finite, strictly increasing). Exactly one of
        ``fps``, ``time_s`` and ``export_record`` must be given.
    export_record : path-like, optional, keyword-only
        The ``vessel4d_export.yaml`` of the ``export-dnerf`` folder the model was
        trained on (or that folder): the frame times are its ``frames.time_s``.

    Returns
    -------
    dict of str to numpy.ndarray
        ``positions`` (T, N, 3) float32 mm: ``xyz * mm_per_unit``;
        ``colors`` (N, 3) float32: ``clip(0.5 + SH_C0 * f_dc, 0, 1)`` of frame 0;
        ``opacity`` (N,) float32: ``sigmoid(opacity)`` of frame 0;
        ``scales`` (T, N, 3) float32 mm: ``exp(scale_*) * mm_per_unit``;
        ``time_s`` (T,) float64 s.

    Raises
    ------
    InputError
        Missing folder, no ``.ply`` files, a stem without a frame number,
        duplicate frame numbers, an unreadable file, missing vertex properties,
        a primitive count that differs between frames, NaN/inf values, fewer
        than 2 frames, no primitives, two frames with identical positions, a
        file count other than the export record's frame count, a bad record, or
        bad ``mm_per_unit``/``fps``/``time_s``.
    """
    folder = Path(folder)
    files = _ordered_ply_files(folder)
    scale_mm = None if mm_per_unit is None else _check_mm_per_unit(mm_per_unit, folder)
    if export_record is not None:
        record = read_export_record(export_record)
        if fps is not None or time_s is not None:
            raise InputError(f"{folder}: give the frame times once: export_record "
                             f"({record['path']}) or fps/time_s, not both")
        if scale_mm is None:
            scale_mm = record["mm_per_unit"]
        elif not math.isclose(scale_mm, record["mm_per_unit"], rel_tol=1e-9):
            raise InputError(f"{folder}: mm_per_unit {mm_per_unit!r} differs from the "
                             f"{record['mm_per_unit']!r} mm per unit the export "
                             f"{record['path']} was written in; leave mm_per_unit out")
        _check_against_record(files, record, folder)
    scale_mm = 1.0 if scale_mm is None else scale_mm
    _check_frame_count(len(files), folder)
    if export_record is None:
        times = _resolve_time(len(files), fps, time_s, folder)
    else:
        times = _resolve_time(len(files), None, record["time_s"], f"{record['path']}: frames")

    first = files[0]
    vertices = _read_vertices(first, _PLY_FIRST_FRAME_PROPS)
    n_prim = len(vertices)
    if n_prim == 0:
        raise InputError(f"{first}: PLY vertex element is empty; expected at least 1 primitive")
    f_dc = _columns(vertices, _F_DC, first)
    logit = _columns(vertices, ("opacity",), first)[:, 0]
    colors = np.clip(0.5 + SH_C0 * f_dc, 0.0, 1.0).astype(np.float32)
    with np.errstate(over="ignore"):
        opacity = (1.0 / (1.0 + np.exp(-logit))).astype(np.float32)

    n_frames = len(files)
    positions = np.empty((n_frames, n_prim, 3), dtype=np.float32)
    scales = np.empty((n_frames, n_prim, 3), dtype=np.float32)
    seen: dict[bytes, int] = {}  # digest of a frame's positions -> its index
    for k, path in enumerate(files):
        if k:
            vertices = _read_vertices(path, _PLY_FRAME_PROPS)
            if len(vertices) != n_prim:
                raise InputError(
                    f"{path}: PLY file has {len(vertices)} primitives, but the first "
                    f"frame {first.name} has {n_prim}; expected the same primitives "
                    f"in every frame"
                )
        positions[k] = _to_float32(_columns(vertices, _XYZ, path) * scale_mm,
                                   "positions (x y z)", path)
        _refuse_repeated_frame(positions, k, seen, files)
        with np.errstate(over="ignore"):
            sigma = np.exp(_columns(vertices, _SCALE, path)) * scale_mm
        scales[k] = _to_float32(sigma, "scales (exp(scale_0..2))", path)
        del vertices
    return {
        "positions": positions,
        "colors": colors,
        "opacity": opacity,
        "scales": scales,
        "time_s": times,
    }


def export_record_path(path: str | os.PathLike, *, root: str | os.PathLike = ".") -> Path:
    """``path``, or the :data:`EXPORT_RECORD` inside it when it is a folder (``path``
    relative to ``root``, which only the folder test uses)."""
    path = Path(path)
    return path / EXPORT_RECORD if (Path(root) / path).is_dir() else path


def read_export_record(path: str | os.PathLike) -> dict:
    """Frame times, scale and views of a ``vessel4d export-dnerf`` record.

    Parameters
    ----------
    path : path-like
        ``vessel4d_export.yaml``, or the export folder that holds it.

    Returns
    -------
    dict
        ``path`` (Path of the YAML file), ``time_s`` (T,) float64 s (the
        exported frames' times), ``mm_per_unit`` (float, mm per exported unit),
        ``test_views`` (list of str, the held-out views, in the order the
        reference enumerates its test cameras).

    Raises
    ------
    InputError
        A missing or unreadable file, or a field missing or of the wrong kind.
    """
    path = export_record_path(path)
    if not path.is_file():
        raise InputError(f"{path}: export record not found (expected the "
                         f"{EXPORT_RECORD} that vessel4d export-dnerf writes)")
    try:
        record = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable YAML export record ({exc})") from None
    if not isinstance(record, dict):
        raise InputError(f"{path}: expected a mapping (an export record), got "
                         f"{type(record).__name__}")
    frames = record.get("frames")
    times = frames.get("time_s") if isinstance(frames, dict) else None
    if not isinstance(times, list) or not times or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in times):
        raise InputError(f"{path}: field frames.time_s must be a list of frame times "
                         f"(s), got {times!r}")
    scale = (record.get("import_with") or {}).get("mm_per_unit",
                                                  record.get("scale_mm_per_unit"))
    views = record.get("views")
    if not isinstance(views, list) or not all(
            isinstance(v, dict) and {"name", "split"} <= set(v) for v in views):
        raise InputError(f"{path}: field views must be a list of {{name, split}} "
                         f"entries, got {views!r}")
    return {
        "path": path,
        "time_s": np.asarray(times, dtype=np.float64),
        "mm_per_unit": _check_mm_per_unit(scale, f"{path}: import_with"),
        "test_views": [str(v["name"]) for v in views if v["split"] == "test"],
    }


def _check_against_record(files: list[Path], record: dict, folder: Path) -> None:
    n_frames, n_files = len(record["time_s"]), len(files)
    if n_files == n_frames:
        return
    tests = record["test_views"]
    if n_files > n_frames:
        why = (f"the reference's export_perframe_3DGS.py writes one PLY per test "
               f"camera, and the export holds {len(tests)} test view(s) {tests} x "
               f"{n_frames} frames" if n_files == len(tests) * n_frames > n_frames else
               "extra files in the folder?")
        raise InputError(f"{folder}: {n_files} PLY files, but the export "
                         f"{record['path']} has {n_frames} frames ({why}); export with "
                         f"one test view (vessel4d export-dnerf --test-views <one view>) "
                         f"and train again, or import a folder of the first "
                         f"{n_frames} files")
    raise InputError(f"{folder}: {n_files} PLY files, but the export {record['path']} "
                     f"has {n_frames} frames; expected one PLY per frame (was "
                     f"export_perframe_3DGS.py run to the end?)")


def _refuse_repeated_frame(positions: np.ndarray, k: int, seen: dict[bytes, int],
                           files: list[Path]) -> None:
    """Refuse frame ``k`` when its positions equal an earlier frame's, bit for bit."""
    # A digest, not the bytes, keys the frames: a copy of every frame would double
    # the memory of a paper-scale import.
    key = hashlib.blake2b(positions[k].tobytes(), digest_size=16).digest()
    earlier = seen.setdefault(key, k)
    if earlier != k and np.array_equal(positions[earlier], positions[k]):
        raise InputError(
            f"{files[k]}: every primitive is where it is in {files[earlier].name}; a "
            f"4D reconstruction gives two frames two states, so this is one time "
            f"exported twice (the reference's export_perframe_3DGS.py writes one PLY "
            f"per test camera: export with one test view, or import the record's "
            f"frames with export_record)")


# ------------------------------------------------------------------------------ npy


def import_npy_xyzrgb(
    path: str | os.PathLike,
    *,
    mm_per_unit: float = 1.0,
    fps: float | None = None,
    time_s=None,
) -> dict[str, np.ndarray]:
    """Import a (T, N, 6) XYZRGB NumPy array.

    The file is read with ``np.load(path, allow_pickle=False)`` (memory-mapped),
    so object arrays and pickles are refused, never unpickled.

    Parameters
    ----------
    path : path-like
        ``.npy`` file holding a float (or integer) array of shape (T, N, 6): XYZ
        in reconstruction units, then RGB in [0, 1].
    mm_per_unit : float, keyword-only
        Millimetres per reconstruction unit (finite, > 0).
    fps : float, optional, keyword-only
        Frame rate in frames per second (> 0); frame ``k`` is at ``k / fps`` s.
    time_s : array-like of shape (T,), optional, keyword-only
        Explicit frame times in s (finite, strictly increasing). Exactly one of
        ``fps`` and ``time_s`` must be given.

    Returns
    -------
    dict of str to numpy.ndarray
        ``positions`` (T, N, 3) float32 mm: ``XYZ * mm_per_unit``;
        ``colors`` (N, 3) float32: RGB of frame 0;
        ``time_s`` (T,) float64 s. No ``opacity`` or ``scales``.

    Raises
    ------
    InputError
        Missing or unreadable file, a pickled/object array or ``.npz`` archive,
        wrong shape or dtype, NaN/inf values (naming the frame), RGB outside
        [0, 1], fewer than 2 frames, no primitives, or bad
        ``mm_per_unit``/``fps``/``time_s``.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found (expected a (T, N, 6) XYZRGB .npy array)")
    scale_mm = _check_mm_per_unit(mm_per_unit, path)
    try:
        array = np.load(path, allow_pickle=False, mmap_mode="r")
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(
            f"{path}: not a readable .npy array ({exc}); expected a numeric "
            f"(T, N, 6) XYZRGB array saved with numpy.save (object arrays and "
            f"pickles are refused, never unpickled)"
        ) from None
    if not isinstance(array, np.ndarray):  # an .npz archive
        close = getattr(array, "close", None)
        if close is not None:
            close()
        raise InputError(
            f"{path}: is an .npz archive, expected a single .npy array of shape "
            f"(T, N, 6) XYZRGB"
        )
    if array.dtype.kind not in "fiu":
        raise InputError(
            f"{path}: array dtype is {array.dtype}, expected a float (or integer) "
            f"(T, N, 6) XYZRGB array"
        )
    if array.ndim != 3 or array.shape[-1] != 6:
        raise InputError(
            f"{path}: array has shape {array.shape}, expected (T, N, 6) XYZRGB "
            f"(frames, primitives, x y z r g b)"
        )
    n_frames, n_prim = array.shape[:2]
    _check_frame_count(n_frames, path)
    if n_prim == 0:
        raise InputError(f"{path}: array has shape {array.shape}, expected at least 1 primitive")
    times = _resolve_time(n_frames, fps, time_s, path)

    xyz = np.asarray(array[:, :, :3], dtype=np.float64) * scale_mm
    rgb = np.asarray(array[0, :, 3:], dtype=np.float64)
    del array
    bad_xyz = ~np.isfinite(xyz)
    bad_first = np.concatenate([bad_xyz[0], ~np.isfinite(rgb)], axis=1)  # (N, 6)
    if bad_first.any() or bad_xyz.any():
        if bad_first.any():
            frame = 0
            prim, column = np.unravel_index(int(np.argmax(bad_first)), bad_first.shape)
        else:
            frame, prim, column = np.unravel_index(int(np.argmax(bad_xyz)), bad_xyz.shape)
        raise InputError(
            f"{path}: NaN or inf at frame {int(frame)}, primitive {int(prim)}, column "
            f"{int(column)} ({'xyzrgb'[int(column)]}) - the first non-finite value; "
            f"expected finite XYZRGB values"
        )
    del bad_xyz, bad_first
    if rgb.min() < 0.0 or rgb.max() > 1.0:
        raise InputError(
            f"{path}: RGB values outside [0, 1] (range {rgb.min():g} .. {rgb.max():g}); "
            f"expected RGB in [0, 1] - colours stored as 0-255 must be divided by 255"
        )
    return {
        "positions": _to_float32(xyz, "positions (XYZ)", path),
        "colors": rgb.astype(np.float32),
        "time_s": times,
    }


# ------------------------------------------------------------------------------- h5


def import_trajectories_h5(
    path: str | os.PathLike,
    *,
    mm_per_unit: float = 1.0,
) -> dict[str, np.ndarray]:
    """Import an existing ``trajectories`` artifact, rescaling its lengths.

    Parameters
    ----------
    path : path-like
        A ``trajectories`` HDF5 artifact (read with
        :func:`vessel4d.io.read_artifact`).
    mm_per_unit : float, keyword-only
        Factor applied to ``positions`` and ``scales`` (finite, > 0); 1 keeps
        the file's millimetres.

    Returns
    -------
    dict of str to numpy.ndarray
        The file's datasets with the spec dtypes: ``positions`` (T, N, 3) float32
        mm, ``colors`` (N, 3) float32, ``time_s`` (T,) float64 s (from the file)
        and, where present, ``opacity`` (N,) float32, ``scales`` (N, 3) or
        (T, N, 3) float32 mm and ``valid`` (T, N) bool.

    Raises
    ------
    InputError
        Missing, unreadable or invalid artifact, or bad ``mm_per_unit``.
    """
    path = Path(path)
    scale_mm = _check_mm_per_unit(mm_per_unit, path)
    artifact = read_artifact(path, "trajectories")
    data = artifact.data
    n_frames, n_points = np.shape(data["positions"])[:2]
    # The values every consumer relies on, not only the format: finite, increasing
    # times; colours and opacity in [0, 1]; no NaN except where `valid` marks a point
    # missing (the one way to say "missing").
    _resolve_time(n_frames, None, data["time_s"], f"{path}: dataset time_s")
    for name in ("colors", "opacity"):
        if name in data:
            _check_unit_interval(np.asarray(data[name], dtype=np.float64), name, path)
    valid = (np.asarray(data["valid"], dtype=bool) if "valid" in data
             else np.ones((n_frames, n_points), dtype=bool))
    out: dict[str, np.ndarray] = {}
    for name, values in data.items():
        dtype = np.dtype(artifact.format.dataset(name).dtype)
        values = np.asarray(values)
        if name in ("positions", "scales"):
            per_frame = values.ndim == 3
            _check_finite_where_valid(values, valid if per_frame else None, name, path)
            missing = (~np.isfinite(values)).any(axis=-1) if per_frame else None
            scaled = np.asarray(values, dtype=np.float64) * scale_mm
            out[name] = _to_float32(scaled, name, path, missing=missing)
        else:
            if values.dtype.kind == "f" and name != "time_s":
                per_frame = values.shape[:2] == (n_frames, n_points)
                _check_finite_where_valid(values, valid if per_frame else None, name, path)
            out[name] = np.ascontiguousarray(values, dtype=dtype)
    return out


def _check_unit_interval(values: np.ndarray, name: str, path) -> None:
    finite = values[np.isfinite(values)]
    if finite.size and (finite.min() < 0.0 or finite.max() > 1.0):
        hint = (" - colours stored as 0-255 must be divided by 255"
                if name == "colors" and finite.max() <= 255 else "")
        raise InputError(f"{path}: dataset {name} has values outside [0, 1] (range "
                         f"{finite.min():g} .. {finite.max():g}); expected values in [0, 1]"
                         f"{hint}")


def _check_finite_where_valid(values: np.ndarray, valid, name: str, path) -> None:
    """NaN or inf only where ``valid`` (T, N) marks the point missing; else an error
    naming the first bad frame and point (or point, for static datasets)."""
    bad = ~np.isfinite(values)
    if bad.ndim > (2 if valid is not None else 1):
        bad = bad.reshape(*bad.shape[:2 if valid is not None else 1], -1).any(axis=-1)
    if valid is not None:
        bad &= valid
    if bad.any():
        where = np.unravel_index(int(np.argmax(bad)), bad.shape)
        at = (f"frame {int(where[0])}, point {int(where[1])}" if valid is not None
              and bad.ndim == 2 else f"point {int(where[0])}")
        raise InputError(f"{path}: dataset {name} is NaN or inf at {at} ({int(bad.sum())} "
                         f"entries), where the point is not marked missing; mark missing "
                         f"points with valid = False, or give finite values")


# ------------------------------------------------------------------------- dispatch


def load_trajectories(
    source: str | os.PathLike,
    source_format: str,
    *,
    mm_per_unit: float | None = None,
    fps: float | None = None,
    export_record: str | os.PathLike | None = None,
) -> dict[str, np.ndarray]:
    """Import trajectories from ``source`` in the format ``source_format``.

    Parameters
    ----------
    source : path-like
        File (``trajectories-h5``, ``npy-xyzrgb``) or folder (``ply-4dgs``).
    source_format : str
        One of :data:`SOURCE_FORMATS`.
    mm_per_unit : float, optional, keyword-only
        Millimetres per source unit (finite, > 0). Default 1, or for ``ply-4dgs``
        with ``export_record`` the record's.
    fps : float, optional, keyword-only
        Frame rate (> 0) giving ``time_s = arange(T) / fps``; required for
        ``npy-xyzrgb`` and for ``ply-4dgs`` without ``export_record``, ignored for
        ``trajectories-h5`` (whose file carries its own ``time_s``).
    export_record : path-like, optional, keyword-only
        ``ply-4dgs`` only: the ``export-dnerf`` record whose frame times (and scale)
        the PLYs have (:func:`import_ply_folder`).

    Returns
    -------
    dict of str to numpy.ndarray
        Trajectories data as returned by the format's importer.

    Raises
    ------
    InputError
        Unknown ``source_format``, an export record for another format, or any
        problem found by the importer.
    """
    if export_record is not None and source_format != "ply-4dgs":
        raise InputError(f"{source}: an export record gives the frame times of ply-4dgs "
                         f"imports only, not of {source_format!r}")
    if source_format == "ply-4dgs":
        return import_ply_folder(source, mm_per_unit=mm_per_unit, fps=fps,
                                 export_record=export_record)
    scale = 1.0 if mm_per_unit is None else mm_per_unit
    if source_format == "trajectories-h5":
        return import_trajectories_h5(source, mm_per_unit=scale)
    if source_format == "npy-xyzrgb":
        return import_npy_xyzrgb(source, mm_per_unit=scale, fps=fps)
    raise InputError(
        f"{source}: unknown source_format {source_format!r}; expected one of "
        f"{list(SOURCE_FORMATS)}"
    )
