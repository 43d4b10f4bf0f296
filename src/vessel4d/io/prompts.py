"""SAM2 prompt files: where the user clicked on the vessel, per camera and frame.

One small YAML file per trial (``resources/prompts/<trial>.yaml`` by convention)::

    # SAM2 prompts: points in pixels of the (uncropped) view, label 1 = vessel, 0 = background
    prompts:
      - camera: cam1
        frame: 0
        points: [[512, 400], [530, 610]]
        labels: [1, 1]
      - camera: cam1
        frame: 40          # re-prompt where the mask flickered
        points: [[500, 420]]
        labels: [1]
      - camera: cam2
        frame: 0
        box: [300, 250, 900, 700]     # x0, y0, x1, y1 (px), optional
        points: [[610, 480]]          # points are optional when a box is given
        labels: [1]
        object_id: 2                  # optional, default 1

Keys of an entry: ``camera`` (str, required), ``frame`` (int >= 0, required),
``points`` (list of [x, y] px), ``labels`` (list of 0/1, one per point; required
with ``points``), ``box`` ([x0, y0, x1, y1] px, x1 > x0 and y1 > y0),
``object_id`` (int >= 1, default 1). An entry needs points, a box or both. Pixel
coordinates follow OpenCV: x to the right, y down, (0, 0) at the centre of the
top-left pixel, in the full view as stored in ``frames.h5``.

Two entries for the same camera, frame and object are rejected: SAM2 would let the
second replace the first, silently; put all clicks of one frame into one entry.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from vessel4d.errors import InputError
from vessel4d.io.artifact import atomic_path

_KEYS = ("camera", "frame", "points", "labels", "box", "object_id")


@dataclass(frozen=True)
class Prompt:
    """Clicks (and optionally a box) on one object in one frame of one view.

    Attributes
    ----------
    frame : int
        Frame index t (0-based) in the view's frame sequence.
    points : ndarray, shape (n, 2), float64
        Click positions (x, y) in pixels of the view's image; n may be 0 when a
        box is given.
    labels : ndarray, shape (n,), int64
        1 = on the vessel (positive), 0 = background (negative).
    box : ndarray, shape (4,), float64, or None
        Bounding box (x0, y0, x1, y1) in pixels.
    object_id : int
        SAM2 object id; the returned mask is the union over objects.
    """

    frame: int
    points: np.ndarray
    labels: np.ndarray
    box: np.ndarray | None = None
    object_id: int = 1

    # Arrays are compared by value so that round trips and tests can use ==.
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Prompt):
            return NotImplemented
        boxes_equal = (self.box is None and other.box is None) or (
            self.box is not None and other.box is not None
            and np.array_equal(self.box, other.box))
        return (self.frame == other.frame and self.object_id == other.object_id
                and np.array_equal(self.points, other.points)
                and np.array_equal(self.labels, other.labels) and boxes_equal)

    __hash__ = None  # mutable arrays inside: not hashable


def _is_int(value) -> bool:
    # bool is an int subclass; "frame: true" is a typo, not frame 1.
    return isinstance(value, int) and not isinstance(value, bool)


def _numbers(value, path: Path, where: str, shape_doc: str) -> np.ndarray:
    """A nested list of finite real numbers as float64, or InputError."""
    def ok(v):
        return (isinstance(v, (int, float)) and not isinstance(v, bool)
                and math.isfinite(v))
    flat = np.asarray(value, dtype=object).ravel() if isinstance(value, list) else None
    try:
        good = flat is not None and all(ok(v) for v in flat)
        array = np.asarray(value, dtype=np.float64) if good else None
    except (TypeError, ValueError):  # ragged lists
        array = None
    if array is None:
        raise InputError(f"{path}: {where} must be {shape_doc} of finite numbers (px), "
                         f"got {value!r}")
    return array


def _parse_entry(entry, k: int, path: Path) -> tuple[str, Prompt]:
    where = f"prompts[{k}]"
    if not isinstance(entry, dict):
        raise InputError(f"{path}: {where} must be a mapping with keys "
                         f"camera, frame, points/labels and/or box")
    unknown = sorted(str(key) for key in entry if key not in _KEYS)
    if unknown:
        raise InputError(f"{path}: {where} has unknown keys {unknown}; allowed: {list(_KEYS)}")
    for key in ("camera", "frame"):
        if key not in entry:
            raise InputError(f"{path}: {where}.{key} is missing")
    camera = entry["camera"]
    if not isinstance(camera, str) or not camera.strip():
        raise InputError(f"{path}: {where}.camera must be a non-empty camera name, "
                         f"got {camera!r}")
    frame = entry["frame"]
    if not _is_int(frame) or frame < 0:
        raise InputError(f"{path}: {where}.frame must be an integer >= 0 (frame index), "
                         f"got {frame!r}")
    object_id = entry.get("object_id", 1)
    if not _is_int(object_id) or object_id < 1:
        raise InputError(f"{path}: {where}.object_id must be an integer >= 1, "
                         f"got {object_id!r}")

    has_points = entry.get("points") is not None
    has_box = entry.get("box") is not None
    if not has_points and not has_box:
        raise InputError(f"{path}: {where} needs points (with labels) or a box; it has neither")
    if has_points:
        points = _numbers(entry["points"], path, f"{where}.points", "a list of [x, y] pairs")
        if points.ndim != 2 or points.shape[1] != 2 or len(points) == 0:
            raise InputError(f"{path}: {where}.points must be a non-empty list of [x, y] "
                             f"pairs (px), got {entry['points']!r}")
        if "labels" not in entry:
            raise InputError(f"{path}: {where}.labels is missing: one label (1 vessel, "
                             f"0 background) per point")
        labels = entry["labels"]
        if not isinstance(labels, list) or not all(_is_int(v) for v in labels):
            raise InputError(f"{path}: {where}.labels must be a list of integers 0 or 1, "
                             f"got {labels!r}")
        if len(labels) != len(points):
            raise InputError(f"{path}: {where}.labels has {len(labels)} entries but "
                             f"{where}.points has {len(points)}; need one label per point")
        if any(v not in (0, 1) for v in labels):
            raise InputError(f"{path}: {where}.labels must be 0 (background) or 1 (vessel), "
                             f"got {labels!r}")
        labels = np.asarray(labels, dtype=np.int64)
    else:
        if entry.get("labels") not in (None, []):
            raise InputError(f"{path}: {where}.labels given without points")
        points = np.zeros((0, 2), dtype=np.float64)
        labels = np.zeros(0, dtype=np.int64)
    box = None
    if has_box:
        box = _numbers(entry["box"], path, f"{where}.box", "[x0, y0, x1, y1]")
        if box.shape != (4,):
            raise InputError(f"{path}: {where}.box must be [x0, y0, x1, y1] (px), "
                             f"got {entry['box']!r}")
        if not (box[2] > box[0] and box[3] > box[1]):
            raise InputError(f"{path}: {where}.box must have x1 > x0 and y1 > y0, "
                             f"got {entry['box']!r}")
    for array in (points, labels) + ((box,) if box is not None else ()):
        array.setflags(write=False)  # a frozen dataclass should not hold writable arrays
    return camera, Prompt(frame=frame, points=points, labels=labels, box=box,
                          object_id=object_id)


def read_prompts(path: str | os.PathLike) -> dict[str, list[Prompt]]:
    """Read a SAM2 prompt file.

    Parameters
    ----------
    path : path-like
        The YAML prompt file of one trial (format in the module docstring).

    Returns
    -------
    dict of str to list of Prompt
        Camera name -> that camera's prompts, sorted by (frame, object_id).
        Cameras appear in order of first mention in the file.

    Raises
    ------
    InputError
        Missing file, bad YAML, no ``prompts`` list, unknown keys, a negative or
        non-integer frame, points and labels of different lengths, labels other
        than 0/1, an entry with neither points nor a box, a malformed box, or two
        entries for the same camera, frame and object. The message names the file,
        the entry index and the field.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: SAM2 prompt file not found")
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(doc, dict) or set(doc) != {"prompts"}:
        got = sorted(map(str, doc)) if isinstance(doc, dict) else repr(doc)
        raise InputError(f"{path}: expected exactly one top-level key 'prompts' "
                         f"(a list of entries), got {got}")
    entries = doc["prompts"]
    if not isinstance(entries, list) or not entries:
        raise InputError(f"{path}: prompts must be a non-empty list of entries")

    by_camera: dict[str, list[Prompt]] = {}
    first_entry: dict[tuple[str, int, int], int] = {}
    for k, entry in enumerate(entries):
        camera, prompt = _parse_entry(entry, k, path)
        key = (camera, prompt.frame, prompt.object_id)
        if key in first_entry:
            raise InputError(
                f"{path}: prompts[{k}] repeats camera {camera!r}, frame {prompt.frame}, "
                f"object_id {prompt.object_id} of prompts[{first_entry[key]}]; put all "
                f"clicks of one frame and object into one entry")
        first_entry[key] = k
        by_camera.setdefault(camera, []).append(prompt)
    return {camera: sorted(prompts, key=lambda p: (p.frame, p.object_id))
            for camera, prompts in by_camera.items()}


def write_prompts(path: str | os.PathLike, prompts: dict[str, list[Prompt]]) -> None:
    """Write prompts in the format :func:`read_prompts` reads (atomic).

    Parameters
    ----------
    path : path-like
        Destination YAML file (replaced if it exists).
    prompts : dict of str to list of Prompt
        Camera name -> prompts; written camera by camera, in the given order.
    """
    entries = []
    for camera, camera_prompts in prompts.items():
        for p in camera_prompts:
            entry: dict = {"camera": camera, "frame": int(p.frame)}
            if len(p.points):
                entry["points"] = [[_plain(v) for v in xy] for xy in p.points]
                entry["labels"] = [int(v) for v in p.labels]
            if p.box is not None:
                entry["box"] = [_plain(v) for v in p.box]
            if p.object_id != 1:
                entry["object_id"] = int(p.object_id)
            entries.append(entry)
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("# SAM2 prompts: points in pixels of the (uncropped) view, "
                     "label 1 = vessel, 0 = background\n")
            yaml.safe_dump({"prompts": entries}, fh, sort_keys=False,
                           default_flow_style=None)


def _plain(value: float) -> int | float:
    """Whole pixel values as int (as people write them), others as float."""
    value = float(value)
    return int(value) if value.is_integer() else value
