"""Snakemake adapter: one table of the curation scores (vessel4d.stages.auto_curation_table)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.validate import auto_curation_table

run_snakemake_stage(
    snakemake,
    auto_curation_table,
    list(snakemake.input.tables),
    snakemake.output.table,
)
