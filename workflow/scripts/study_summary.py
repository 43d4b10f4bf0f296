"""Snakemake adapter: study-level summary table (vessel4d.stages.study_summary)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.metrics import study_summary

run_snakemake_stage(
    snakemake,
    study_summary,
    list(snakemake.input.summaries),
    snakemake.params.trials,
    snakemake.params.conditions,
    snakemake.output.summary,
)
