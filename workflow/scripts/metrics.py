"""Snakemake adapter: stress proxy and ROI metrics (vessel4d.stages.compute_metrics)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.metrics import compute_metrics

run_snakemake_stage(
    snakemake,
    compute_metrics,
    snakemake.input.tracks,
    snakemake.input.rois,
    snakemake.output.metrics,
    snakemake.output.table,
    snakemake.output.summary,
    **snakemake.params.options,
)
