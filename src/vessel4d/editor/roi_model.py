"""Editing state of the ROI editor: an ordered list of spherical ROIs with undo/redo.

Every edit replaces the immutable tuple of :class:`~vessel4d.io.regions.Roi`; undo
and redo walk the list of tuples. The selected ROI is not part of the history.
"""

from __future__ import annotations

import math
import re

import numpy as np

from vessel4d.editor.model import EditError
from vessel4d.io.regions import Roi

# The names read_rois accepts (short names used in tables and file names).
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class RoiModel:
    """Editable list of ROI spheres.

    Parameters
    ----------
    rois : sequence of Roi, optional
        The ROI file the workflow reads now (start state; undo stops there).
    default_radius_mm : float, optional
        Radius of a newly placed ROI (mm).
    """

    def __init__(self, rois=(), *, default_radius_mm: float = 3.0):
        if not default_radius_mm > 0:
            raise ValueError("default_radius_mm must be positive")
        self.default_radius_mm = float(default_radius_mm)
        self._states: list[tuple[Roi, ...]] = [tuple(rois)]
        self._index = 0
        self.selected: int | None = None

    @property
    def rois(self) -> tuple[Roi, ...]:
        """The current ROIs, in file order."""
        return self._states[self._index]

    @property
    def can_undo(self) -> bool:
        return self._index > 0

    @property
    def can_redo(self) -> bool:
        return self._index < len(self._states) - 1

    def _commit(self, rois: tuple[Roi, ...]) -> bool:
        if rois == self.rois:
            return False
        del self._states[self._index + 1:]
        self._states.append(rois)
        self._index += 1
        return True

    def _fix_selection(self) -> None:
        if self.selected is not None and self.selected >= len(self.rois):
            self.selected = len(self.rois) - 1 if self.rois else None

    def _check(self, roi: Roi, index: int | None) -> None:
        if not _NAME.match(roi.name):
            raise EditError(f"ROI name {roi.name!r} must start with a letter or digit and use "
                            "only letters, digits, '_', '.', '-'")
        if any(other.name == roi.name for k, other in enumerate(self.rois) if k != index):
            raise EditError(f"ROI name {roi.name!r} is already used")
        if not (math.isfinite(roi.radius_mm) and roi.radius_mm > 0):
            raise EditError(f"ROI radius must be a positive number of mm, got {roi.radius_mm!r}")
        if not np.isfinite(roi.center_mm).all():
            raise EditError(f"ROI centre must be finite, got {roi.center_mm!r}")

    def next_name(self) -> str:
        """The first unused name ``R1``, ``R2``, ..."""
        used = {roi.name for roi in self.rois}
        n = 1
        while f"R{n}" in used:
            n += 1
        return f"R{n}"

    def add(self, center_mm, *, radius_mm: float | None = None, name: str | None = None,
            label: str | None = None) -> int:
        """Append an ROI centred at ``center_mm`` (mm, shape (3,)); select it, return its index."""
        name = name or self.next_name()
        center = tuple(float(c) for c in np.asarray(center_mm, float).reshape(3))
        roi = Roi(name, label if label is not None else name, center,
                  float(radius_mm if radius_mm is not None else self.default_radius_mm))
        self._check(roi, None)
        self._commit(self.rois + (roi,))
        self.selected = len(self.rois) - 1
        return self.selected

    def update(self, index: int, *, name: str | None = None, label: str | None = None,
               radius_mm: float | None = None, center_mm=None) -> bool:
        """Change fields of ROI ``index``; returns whether anything changed."""
        old = self.rois[index]
        center = old.center_mm if center_mm is None else tuple(
            float(c) for c in np.asarray(center_mm, float).reshape(3))
        new = Roi(old.name if name is None else str(name),
                  old.label if label is None else str(label), center,
                  old.radius_mm if radius_mm is None else float(radius_mm))
        self._check(new, index)
        return self._commit(self.rois[:index] + (new,) + self.rois[index + 1:])

    def delete(self, index: int) -> bool:
        """Remove ROI ``index`` (the selection moves to its neighbour)."""
        if not 0 <= index < len(self.rois):
            raise EditError(f"no ROI #{index}")
        changed = self._commit(self.rois[:index] + self.rois[index + 1:])
        self._fix_selection()
        return changed

    def select(self, index: int | None) -> None:
        if index is not None and not 0 <= index < len(self.rois):
            raise EditError(f"no ROI #{index}")
        self.selected = index

    def undo(self) -> bool:
        if not self.can_undo:
            return False
        self._index -= 1
        self._fix_selection()
        return True

    def redo(self) -> bool:
        if not self.can_redo:
            return False
        self._index += 1
        self._fix_selection()
        return True

    def to_rois(self) -> list[Roi]:
        """The ROIs to write (``write_rois`` needs at least one)."""
        return list(self.rois)
