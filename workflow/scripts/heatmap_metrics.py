"""Snakemake adapter: cross-condition metrics (vessel4d.stages.cross_condition_metrics)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.validate import cross_condition_metrics

run_snakemake_stage(
    snakemake,
    cross_condition_metrics,
    list(snakemake.input.tracks),
    list(snakemake.input.gts),
    snakemake.params.labels,
    snakemake.output.table,
)
