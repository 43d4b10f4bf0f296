"""Deterministic, atomic HDF5 artifacts and their one reader.

Every stage output is one HDF5 file with the root attributes ``vessel4d-format``,
``format-version``, ``vessel4d-version``, ``params`` (JSON) and ``inputs`` (JSON:
input name -> SHA-256 of the input's content), and datasets described by a
:class:`~vessel4d.io.formats.FormatSpec` (each carrying ``unit``, ``dims`` and
``doc`` attributes).

Identical content gives identical bytes: datasets and attributes are created in
sorted order, ``track_times=False``, chunk shapes are a pure function of the array
shape and gzip level and shuffle are fixed. Files are written under a temporary
name in the destination folder and moved into place with :func:`os.replace`, so a
failed stage never leaves a partial artifact.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping

import h5py
import numpy as np

import vessel4d
from vessel4d.errors import InputError
from vessel4d.io.formats import FIXED_DIM_SIZES, FormatSpec, get_format

_GZIP_LEVEL = 4
_CHUNK_BYTES = 1 << 20
_COMPRESS_ABOVE_BYTES = 1 << 14
_STR = h5py.string_dtype("utf-8")
_PER_ITEM_DIMS = {"view", "camera", "frame"}


_SNAKEMAKE_MARKER = ".snakemake_timestamp"


def sha256_path(path: str | os.PathLike) -> str:
    """SHA-256 hex digest of a file's content, or of a folder's files.

    A folder hashes the sorted relative names and contents of every regular file
    below it, so renaming or editing any file changes the digest. Symlinks are
    followed (outputs taken from Snakemake's between-workflow cache are links into
    it), and Snakemake's ``.snakemake_timestamp`` marker of folder outputs, which a
    cached copy may or may not carry, is not part of the content.
    """
    path = Path(path)
    digest = hashlib.sha256()
    if path.is_dir():
        files = (Path(folder, name) for folder, _, names in os.walk(path, followlinks=True)
                 for name in names if name != _SNAKEMAKE_MARKER)
        for file in sorted(files):
            digest.update(file.relative_to(path).as_posix().encode() + b"\0")
            _update_with_file(digest, file)
    else:
        _update_with_file(digest, path)
    return digest.hexdigest()


def _update_with_file(digest, path: Path) -> None:
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)


def current_umask() -> int:
    """The process umask (read by setting and restoring it)."""
    umask = os.umask(0)
    os.umask(umask)
    return umask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; move it into place on success.

    On any exception the temporary file is removed and ``path`` is left untouched
    (an earlier version of it, if any, survives).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp)
    # mkstemp creates 0600 files; give artifacts the permissions a plain open() would.
    os.chmod(tmp, 0o666 & ~current_umask())
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _chunk_shape(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...]:
    # Halve leading axes first, so frame-major arrays get one frame per chunk.
    chunk = list(shape)
    for axis in range(len(chunk)):
        while chunk[axis] > 1 and math.prod(chunk) * itemsize > _CHUNK_BYTES:
            chunk[axis] = math.ceil(chunk[axis] / 2)
    return tuple(max(c, 1) for c in chunk)


def _canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(value: Any):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot store {type(value).__name__} in artifact params")


def _check_against_spec(spec: FormatSpec, data: Mapping[str, np.ndarray]) -> dict[str, int]:
    sizes: dict[str, int] = dict(FIXED_DIM_SIZES)
    for name, array in sorted(data.items()):
        ds = spec.dataset(name)
        layout = next((dims for dims in ds.dims if len(dims) == array.ndim), None)
        if layout is None:
            raise ValueError(
                f"{spec.name}/{name}: array has {array.ndim} dims, expected one of {ds.dims}"
            )
        for dim, size in zip(layout, array.shape):
            if sizes.setdefault(dim, size) != size:
                raise ValueError(
                    f"{spec.name}/{name}: dimension {dim!r} has length {size}, "
                    f"but {sizes[dim]} elsewhere in the artifact"
                )
    missing = [d.name for d in spec.datasets if d.required and d.name not in data]
    if missing:
        raise ValueError(f"{spec.name}: required datasets missing: {missing}")
    return sizes


def _as_stored(array: Any, dtype: str) -> np.ndarray:
    if dtype == "str":
        return np.asarray([str(s) for s in np.asarray(array, dtype=object).ravel()],
                          dtype=object).reshape(np.shape(array))
    return np.ascontiguousarray(array, dtype=np.dtype(dtype))


def write_artifact(
    path: str | os.PathLike,
    format_name: str,
    data: Mapping[str, Any],
    *,
    params: Mapping[str, Any] | None = None,
    inputs: Mapping[str, str | os.PathLike] | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> Path:
    """Write one artifact atomically and deterministically.

    Parameters
    ----------
    path : path-like
        Destination ``.h5`` file; its folder is created if needed.
    format_name : str
        Name of a format in :data:`vessel4d.io.FORMATS`.
    data : mapping of str to array-like
        Dataset name (as in the format spec, ``/`` for groups) -> array. Arrays are
        cast to the spec's dtype; dims are checked for consistent lengths.
    params : mapping, optional
        Stage parameters, stored as canonical JSON in the ``params`` attribute.
    inputs : mapping of str to path-like, optional
        Input name -> file or folder; stored as name -> SHA-256 of its content.
    attrs : mapping, optional
        Extra root attributes listed in the spec (scalars or strings).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    spec = get_format(format_name)
    data = {name: _as_stored(value, spec.dataset(name).dtype) for name, value in data.items()}
    _check_against_spec(spec, data)
    root_attrs = _root_attrs(spec, params, inputs, attrs)
    path = Path(path)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as fh:
            for key in sorted(root_attrs):
                fh.attrs[key] = root_attrs[key]
            for name in sorted(data):
                _write_dataset(fh, spec.dataset(name), data[name])
    return path


def _root_attrs(spec: FormatSpec, params, inputs, attrs) -> dict[str, Any]:
    attrs = dict(attrs or {})
    unknown = sorted(set(attrs) - set(spec.attrs))
    if unknown:
        raise ValueError(f"{spec.name}: root attributes {unknown} are not in the format spec")
    root_attrs = {
        "format-version": spec.version,
        "inputs": _canonical_json({k: sha256_path(v) for k, v in (inputs or {}).items()}),
        "params": _canonical_json(dict(params or {})),
        "vessel4d-format": spec.name,
        "vessel4d-version": vessel4d.__version__,
    }
    for key, value in attrs.items():
        root_attrs[key] = value if isinstance(value, (str, int, float, bool, np.generic)) \
            else _canonical_json(value)
    return root_attrs


class ArtifactWriter:
    """Write an artifact whose large datasets are filled piece by piece.

    Use it for data that does not fit in memory (frames of every view). Small
    arrays are given whole in ``data``; large ones are declared by shape in
    ``streamed`` and filled through ``writer[name][index] = values``. Every dataset
    is created on entry, in sorted order, so identical content written in the same
    order gives identical bytes; the file appears at ``path`` only when the block
    exits without an exception.

    Parameters
    ----------
    path : path-like
    format_name : str
    data : mapping of str to array-like, optional
        Datasets written whole on entry.
    streamed : mapping of str to tuple of int
        Dataset name -> shape, created zero-filled (chunked per leading index and
        gzip-compressed) and written by the caller.
    params, inputs, attrs
        As in :func:`write_artifact`.

    Examples
    --------
    >>> with ArtifactWriter(out, "masks", data=small,                 # doctest: +SKIP
    ...                     streamed={"masks": (V, T, H, W)}) as w:
    ...     for t in range(T):
    ...         w["masks"][:, t] = masks_at(t)
    """

    def __init__(self, path, format_name: str, *, data: Mapping[str, Any] | None = None,
                 streamed: Mapping[str, tuple[int, ...]], params=None, inputs=None, attrs=None):
        self.path = Path(path)
        self.spec = get_format(format_name)
        self._data = {name: _as_stored(value, self.spec.dataset(name).dtype)
                      for name, value in (data or {}).items()}
        self._streamed = {name: tuple(int(n) for n in shape) for name, shape in streamed.items()}
        both = sorted(set(self._data) & set(self._streamed))
        if both:
            raise ValueError(f"{self.spec.name}: datasets {both} given both whole and streamed")
        placeholders = {
            name: np.broadcast_to(np.zeros((), dtype=np.dtype(self.spec.dataset(name).dtype)), shape)
            for name, shape in self._streamed.items()
        }
        _check_against_spec(self.spec, {**self._data, **placeholders})
        self._root_attrs = _root_attrs(self.spec, params, inputs, attrs)
        self._atomic = None
        self._fh = None

    def __enter__(self) -> "ArtifactWriter":
        self._atomic = atomic_path(self.path)
        tmp = self._atomic.__enter__()
        try:
            self._fh = h5py.File(tmp, "w")
            for key in sorted(self._root_attrs):
                self._fh.attrs[key] = self._root_attrs[key]
            for name in sorted({*self._data, *self._streamed}):
                ds_spec = self.spec.dataset(name)
                if name in self._data:
                    _write_dataset(self._fh, ds_spec, self._data[name])
                else:
                    _create_streamed(self._fh, ds_spec, self._streamed[name])
        except BaseException:
            self._close(*sys.exc_info())
            raise
        return self

    def __getitem__(self, name: str) -> h5py.Dataset:
        if name not in self._streamed:
            raise KeyError(f"{self.spec.name}: {name!r} is not a streamed dataset")
        return self._fh[name]

    def __exit__(self, exc_type, exc, tb):
        self._close(exc_type, exc, tb)
        return False

    def _close(self, exc_type, exc, tb) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        if self._atomic is not None:
            atomic, self._atomic = self._atomic, None
            atomic.__exit__(exc_type, exc, tb)


def _create_streamed(fh: h5py.File, ds_spec, shape: tuple[int, ...]) -> None:
    dtype = _STR if ds_spec.dtype == "str" else np.dtype(ds_spec.dtype)
    kwargs: dict[str, Any] = {"track_times": False, "fillvalue": 0}
    if math.prod(shape) and ds_spec.dtype != "str":
        # One chunk per view and frame: streamed data is written and read frame-wise.
        layout = next(dims for dims in ds_spec.dims if len(dims) == len(shape))
        per_item = tuple(1 if dim in _PER_ITEM_DIMS else n for dim, n in zip(layout, shape))
        kwargs.update(chunks=_chunk_shape(per_item, np.dtype(ds_spec.dtype).itemsize),
                      compression="gzip", compression_opts=_GZIP_LEVEL, shuffle=True)
    dset = fh.create_dataset(ds_spec.name, shape=shape, dtype=dtype, **kwargs)
    _set_dataset_attrs(dset, ds_spec, len(shape))


def _write_dataset(fh: h5py.File, ds_spec, array: np.ndarray) -> None:
    kwargs: dict[str, Any] = {"track_times": False}
    if ds_spec.dtype == "str":
        kwargs["dtype"] = _STR
    elif array.ndim and array.nbytes > _COMPRESS_ABOVE_BYTES:
        kwargs.update(
            chunks=_chunk_shape(array.shape, array.dtype.itemsize),
            compression="gzip",
            compression_opts=_GZIP_LEVEL,
            shuffle=True,
        )
    dset = fh.create_dataset(ds_spec.name, data=array, **kwargs)
    _set_dataset_attrs(dset, ds_spec, array.ndim)


def _set_dataset_attrs(dset: h5py.Dataset, ds_spec, ndim: int) -> None:
    layout = next(dims for dims in ds_spec.dims if len(dims) == ndim)
    dset.attrs["dims"] = np.asarray(layout, dtype=_STR)
    dset.attrs["doc"] = ds_spec.doc
    dset.attrs["unit"] = ds_spec.unit


@dataclass(frozen=True)
class Artifact:
    """An artifact read into memory.

    Attributes
    ----------
    path : pathlib.Path
    format : FormatSpec
    version : str
        The file's ``format-version``.
    params : dict
        Decoded ``params`` attribute.
    inputs : dict
        Decoded ``inputs`` attribute (name -> SHA-256).
    attrs : dict
        The other root attributes of the spec that are present.
    data : dict of str to numpy.ndarray
        Every dataset of the spec present in the file (strings as ``str`` arrays).
    """

    path: Path
    format: FormatSpec
    version: str
    params: dict
    inputs: dict
    attrs: dict
    data: dict

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[name]
        except KeyError:
            raise InputError(
                f"{self.path}: artifact has no dataset {name!r} "
                f"(it is optional in the {self.format.name!r} format)"
            ) from None

    def get(self, name: str, default=None):
        """Dataset ``name`` or ``default`` when the file does not hold it."""
        return self.data.get(name, default)

    def __contains__(self, name: str) -> bool:
        return name in self.data


def _major_minor(version: str) -> tuple[int, int]:
    parts = str(version).split(".")
    return int(parts[0]), int(parts[1]) if len(parts) > 1 else 0


def read_artifact(path: str | os.PathLike, format_name: str) -> Artifact:
    """Read and check an artifact of the given format.

    Accepts a file of the same major version and a minor version not newer than
    this vessel4d's; anything else fails with a message naming the file, what it
    found and what was expected.

    Raises
    ------
    InputError
        Missing or unreadable file, wrong format, incompatible version, missing
        required dataset or dims that do not match the spec.
    """
    with open_artifact(path, format_name) as lazy:
        data = {name: (np.asarray(dset.asstr()[()], dtype=str)
                       if lazy.format.dataset(name).dtype == "str" else dset[()])
                for name, dset in lazy.data.items()}
    return Artifact(lazy.path, lazy.format, lazy.version, lazy.params, lazy.inputs,
                    lazy.attrs, data)


@contextlib.contextmanager
def open_artifact(path: str | os.PathLike, format_name: str) -> Iterator[Artifact]:
    """Open and check an artifact without reading its datasets.

    Same checks as :func:`read_artifact`, but the :class:`Artifact` yielded holds
    open :class:`h5py.Dataset` objects (read slices as needed, e.g.
    ``art["images"][view, frame]``); they are valid inside the ``with`` block only.

    Raises
    ------
    InputError
        As :func:`read_artifact`.
    """
    spec = get_format(format_name)
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found (expected a {spec.name!r} artifact)")
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"{path}: not a readable HDF5 file ({exc}); "
                         f"expected a {spec.name!r} artifact") from None
    with fh:
        version = _check_header(fh, spec, path)
        data = {}
        for ds in spec.datasets:
            if ds.name not in fh:
                if ds.required:
                    raise InputError(f"{path}: required dataset {ds.name!r} is missing")
                continue
            dset = fh[ds.name]
            dims = tuple(str(d.decode() if isinstance(d, bytes) else d)
                         for d in dset.attrs.get("dims", ()))
            if dims not in ds.dims:
                raise InputError(
                    f"{path}: dataset {ds.name!r} has dims {dims}, expected one of {ds.dims}"
                )
            data[ds.name] = dset
        attrs = {}
        for key in spec.attrs:
            if key in fh.attrs:
                value = fh.attrs[key]
                attrs[key] = value.item() if isinstance(value, np.generic) else value
        params = json.loads(fh.attrs.get("params", "{}"))
        inputs = json.loads(fh.attrs.get("inputs", "{}"))
        shapes = {name: np.broadcast_to(np.zeros((), dtype=np.uint8), dset.shape)
                  for name, dset in data.items()}
        try:
            _check_against_spec(spec, shapes)
        except ValueError as exc:
            raise InputError(f"{path}: {exc}") from None
        yield Artifact(path, spec, version, params, inputs, attrs, data)


def _check_header(fh: h5py.File, spec: FormatSpec, path: Path) -> str:
    found = fh.attrs.get("vessel4d-format")
    found = found.decode() if isinstance(found, bytes) else found
    if found != spec.name:
        raise InputError(f"{path}: vessel4d-format is {found!r}, expected {spec.name!r}")
    version = str(fh.attrs.get("format-version", ""))
    try:
        ok = (_major_minor(version)[0] == _major_minor(spec.version)[0]
              and _major_minor(version) <= _major_minor(spec.version))
    except ValueError:
        ok = False
    if not ok:
        raise InputError(
            f"{path}: {spec.name!r} format-version is {version!r}, this vessel4d "
            f"reads {spec.version.split('.')[0]}.x up to {spec.version}"
        )
    return version


def describe_artifact(path: str | os.PathLike) -> str:
    """A human-readable listing: format, version, params, inputs and every dataset.

    Raises
    ------
    InputError
        The file is missing or not HDF5.
    """
    from vessel4d.io.formats import FORMATS

    path = Path(path)
    try:
        fh = h5py.File(path, "r")
    except (OSError, FileNotFoundError) as exc:
        raise InputError(f"{path}: cannot read HDF5 ({exc})") from None
    lines = []
    with fh:
        fmt = fh.attrs.get("vessel4d-format", "?")
        lines.append(f"{path}: {fmt} {fh.attrs.get('format-version', '?')} "
                     f"(vessel4d {fh.attrs.get('vessel4d-version', '?')})")
        if fmt not in FORMATS:
            lines.append("  not a vessel4d artifact")
            return "\n".join(lines)
        lines.append("  params: " + json.dumps(json.loads(fh.attrs.get("params", "{}"))))
        lines.append("  inputs: " + json.dumps(json.loads(fh.attrs.get("inputs", "{}"))))

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                dims = ",".join(str(d) for d in obj.attrs.get("dims", []))
                lines.append(f"  {name:40s} {str(obj.shape):18s} {str(obj.dtype):8s} "
                             f"[{obj.attrs.get('unit', '')}] ({dims}) {obj.attrs.get('doc', '')}")

        fh.visititems(visit)
    return "\n".join(lines)
