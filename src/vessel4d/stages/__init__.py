"""Workflow stages: read artifacts, call the array core, write artifacts.

Each function is what one Snakemake rule (through its thin ``script:`` adapter) and the
CLI call. They take paths and keyword parameters, do all file access through
:mod:`vessel4d.io`, and record their parameters and the SHA-256 of their inputs in the
artifacts they write. One module per phase of the pipeline (mirroring the front's
``calibrate/stage.py``, ``segment/stage.py``, ...), so that a rule's code digest
(:mod:`vessel4d.provenance`) covers its phase only:

- :mod:`~vessel4d.stages.trajectories`: import of external primitives;
- :mod:`~vessel4d.stages.example`: the deforming-tube example;
- :mod:`~vessel4d.stages.synthetic`: synthetic phantom trials;
- :mod:`~vessel4d.stages.oracle`: the oracle source on a synthetic trial's ground truth;
- :mod:`~vessel4d.stages.graph`: filter + cluster, Delaunay graph, curation;
- :mod:`~vessel4d.stages.curation`: automatic curation suggestions;
- :mod:`~vessel4d.stages.track`: raw and coherence-filtered tracks;
- :mod:`~vessel4d.stages.metrics`: per-ROI metrics and the study summary;
- :mod:`~vessel4d.stages.export`: the ParaView export;
- :mod:`~vessel4d.stages.validate`: validation against the ground truth (also of the
  curation suggestions), tables;
- :mod:`~vessel4d.stages.report`: validation figures, videos, condition comparison.

The names below load their module on first access (``vessel4d.stages.track_graph``).
"""

from vessel4d.lazy import lazy_exports

_LAZY_EXPORTS = {
    "auto_curation_table": "vessel4d.stages.validate",
    "build_graph": "vessel4d.stages.graph",
    "cluster_trajectories": "vessel4d.stages.graph",
    "compute_metrics": "vessel4d.stages.metrics",
    "condition_comparison": "vessel4d.stages.report",
    "cross_condition_metrics": "vessel4d.stages.validate",
    "curate_graph": "vessel4d.stages.graph",
    "export_paraview": "vessel4d.stages.export",
    "import_trajectories": "vessel4d.stages.trajectories",
    "make_example": "vessel4d.stages.example",
    "oracle_source": "vessel4d.stages.oracle",
    "study_summary": "vessel4d.stages.metrics",
    "suggest_curation": "vessel4d.stages.curation",
    "synthesize_trial": "vessel4d.stages.synthetic",
    "track_graph": "vessel4d.stages.track",
    "trial_videos": "vessel4d.stages.report",
    "validate_curation": "vessel4d.stages.validate",
    "validate_trial": "vessel4d.stages.validate",
    "validation_figures": "vessel4d.stages.report",
    "validation_tables": "vessel4d.stages.validate",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY_EXPORTS)
__all__ = sorted(_LAZY_EXPORTS)
