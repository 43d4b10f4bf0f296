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

#: The vessel4d modules whose source determines each stage's output.
STAGE_MODULES: dict[str, tuple[str, ...]] = {
    "example": ("vessel4d.examples",),
    "synthesize": ("vessel4d.synthetic.phantom", "vessel4d.synthetic.deform",
                   "vessel4d.synthetic.cameras", "vessel4d.synthetic.render",
                   "vessel4d.synthetic.generate", "vessel4d.synthetic.figures",
                   "vessel4d.figures", "vessel4d.validation.agreement",
                   "vessel4d.io.recording"),
    "import": ("vessel4d.io.importers",),
    "cluster": ("vessel4d.graph.filtering", "vessel4d.graph.clustering"),
    "graph": ("vessel4d.graph.tracking", "vessel4d.graph.delaunay"),
    "curate": ("vessel4d.graph.curation", "vessel4d.io.regions"),
    "track": ("vessel4d.graph.tracking", "vessel4d.graph.coherence", "vessel4d.geometry"),
    "metrics": ("vessel4d.metrics", "vessel4d.geometry", "vessel4d.io.regions"),
    "oracle": ("vessel4d.synthetic.oracle", "vessel4d.synthetic.phantom"),
    "validate": ("vessel4d.validation.trial", "vessel4d.validation.geometry",
                 "vessel4d.metrics", "vessel4d.geometry", "vessel4d.io.regions"),
    "tables": ("vessel4d.tables", "vessel4d.validation.agreement"),
    "figures": ("vessel4d.figures", "vessel4d.tables", "vessel4d.metrics",
                "vessel4d.validation.agreement"),
    "videos": ("vessel4d.videos", "vessel4d.figures", "vessel4d.validation.agreement"),
    "study": (),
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

    The shared I/O modules and :mod:`vessel4d.stages` are part of every digest.
    """
    modules = sorted(set(STAGE_MODULES[stage]) | set(_IO) | {"vessel4d.stages"})
    digest = hashlib.sha256()
    for name in modules:
        digest.update(name.encode() + b"\0" + _module_source(name) + b"\0")
    return digest.hexdigest()[:16]
