"""Snakemake adapter: one table of the curation scores (vessel4d.stages.auto_curation_table)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.auto_curation_table,
    list(snakemake.input.tables),
    snakemake.output.table,
)
