"""Browser-based editors of a trial's curation file and ROI file (``vessel4d curate`` /
``vessel4d rois``), built on viser.

The editing state lives in pure-Python models (:mod:`vessel4d.editor.model`,
:mod:`vessel4d.editor.roi_model`) that know nothing about the browser; the viser
user interface (:mod:`vessel4d.editor.server`, imported lazily because viser is an
optional dependency: ``pip install vessel4d[editor]``) only turns clicks into model
calls and model state into coloured points and lines. The editors write only the
user's small YAML file (curation or ROIs), never an artifact under ``results/``;
docs/editor.md describes both.
"""

from vessel4d.editor.model import CurationModel, EditError
from vessel4d.editor.roi_model import RoiModel

__all__ = ["CurationModel", "EditError", "RoiModel"]
