"""Snakemake adapter: cross-condition metrics (vessel4d.stages.cross_condition_metrics)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.cross_condition_metrics,
    list(snakemake.input.tracks),
    list(snakemake.input.gts),
    snakemake.params.labels,
    snakemake.output.table,
)
