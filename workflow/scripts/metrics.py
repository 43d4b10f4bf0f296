"""Snakemake adapter: stress proxy and ROI metrics (vessel4d.stages.compute_metrics)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.compute_metrics,
    snakemake.input.tracks,
    snakemake.input.rois,
    snakemake.output.metrics,
    snakemake.output.table,
    snakemake.output.summary,
    **snakemake.params.options,
)
