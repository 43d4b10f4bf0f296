"""Digests of the code each stage runs, for Snakemake's rerun triggers and cache.

Snakemake's code trigger and its between-workflow cache key only see a rule's own
``script:`` text, not the vessel4d modules the script calls. Each rule therefore
passes :func:`stage_digest` as a param: editing ``graph/coherence.py`` changes the
``track`` digest only, so exactly ``track`` and what depends on its output rerun.
Modules are located without being imported, so computing digests is cheap.
"""

from __future__ import annotations

import hashlib
import importlib.util
from functools import lru_cache

_IO = ("vessel4d.io.artifact", "vessel4d.io.formats", "vessel4d.errors", "vessel4d.runner")

_STAGES = "vessel4d.stages"

#: The vessel4d modules whose source determines each stage's output (besides the
#: shared I/O modules).
STAGE_MODULES: dict[str, tuple[str, ...]] = {
    "example": (_STAGES, "vessel4d.examples"),
    "synthesize": (_STAGES, "vessel4d.synthetic.phantom", "vessel4d.synthetic.deform",
                   "vessel4d.synthetic.cameras", "vessel4d.synthetic.render",
                   "vessel4d.synthetic.generate", "vessel4d.synthetic.figures",
                   "vessel4d.figures", "vessel4d.validation.agreement",
                   "vessel4d.io.recording"),
    "import": (_STAGES, "vessel4d.io.importers"),
    "cluster": (_STAGES, "vessel4d.graph.filtering", "vessel4d.graph.clustering"),
    "graph": (_STAGES, "vessel4d.graph.tracking", "vessel4d.graph.delaunay"),
    "curate": (_STAGES, "vessel4d.graph.curation", "vessel4d.io.regions"),
    "suggest_curation": (_STAGES, "vessel4d.graph.autocurate", "vessel4d.graph.curation",
                         "vessel4d.io.regions"),
    "validate_curation": (_STAGES, "vessel4d.validation.curation", "vessel4d.graph.curation",
                          "vessel4d.io.regions"),
    "export_vtk": (_STAGES, "vessel4d.io.vtk"),
    "track": (_STAGES, "vessel4d.graph.tracking", "vessel4d.graph.coherence",
              "vessel4d.geometry"),
    "metrics": (_STAGES, "vessel4d.metrics", "vessel4d.geometry", "vessel4d.io.regions"),
    "oracle": (_STAGES, "vessel4d.synthetic.oracle", "vessel4d.synthetic.phantom"),
    "validate": (_STAGES, "vessel4d.validation.trial", "vessel4d.validation.geometry",
                 "vessel4d.metrics", "vessel4d.geometry", "vessel4d.io.regions"),
    "tables": (_STAGES, "vessel4d.tables", "vessel4d.validation.agreement"),
    "figures": (_STAGES, "vessel4d.figures", "vessel4d.tables", "vessel4d.metrics",
                "vessel4d.validation.agreement"),
    "videos": (_STAGES, "vessel4d.videos", "vessel4d.figures",
               "vessel4d.validation.agreement"),
    "study": (_STAGES,),
    "conditions": (_STAGES, "vessel4d.conditions", "vessel4d.figures", "vessel4d.tables"),
    "ingest": ("vessel4d.ingest.sync", "vessel4d.ingest.select", "vessel4d.ingest.sources",
               "vessel4d.ingest.stage", "vessel4d.io.video", "vessel4d.io.recording"),
    "segment": ("vessel4d.segment.threshold", "vessel4d.segment.coverage",
                "vessel4d.segment.stage", "vessel4d.segment.sam2", "vessel4d.io.prompts",
                "vessel4d.figures"),
    "calibrate": ("vessel4d.calibrate.board", "vessel4d.calibrate.detect",
                  "vessel4d.calibrate.order", "vessel4d.calibrate.solve",
                  "vessel4d.calibrate.report", "vessel4d.calibrate.stage", "vessel4d.io.stills",
                  "vessel4d.figures"),
    "views": ("vessel4d.views",),
    "reconstruct": tuple(f"vessel4d.reconstruct.{name}" for name in (
        "config", "deformation", "diagnostics", "gaussians", "hexplane", "init", "optim",
        "raster", "raster_gsplat", "raster_torch", "registration", "stage", "strategy",
        "train")) + (
        "vessel4d.views", "vessel4d.figures"),
    "validate_front": ("vessel4d.front_validation", "vessel4d.validation.front"),
}

@lru_cache(maxsize=None)
def _module_source(name: str) -> bytes:
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None:
        raise ImportError(f"cannot locate module {name}")
    with open(spec.origin, "rb") as fh:
        return fh.read()


def stage_digest(stage: str) -> str:
    """SHA-256 (hex, first 16 chars) over the sources a stage depends on.

    The shared I/O modules are part of every digest.
    """
    modules = sorted(set(STAGE_MODULES[stage]) | set(_IO))
    digest = hashlib.sha256()
    for name in modules:
        digest.update(name.encode() + b"\0" + _module_source(name) + b"\0")
    return digest.hexdigest()[:16]
