"""Snakemake adapter: study-level summary table (vessel4d.stages.study_summary)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.study_summary,
    list(snakemake.input.summaries),
    snakemake.params.trials,
    snakemake.params.conditions,
    snakemake.output.summary,
)
