"""Snakemake adapter: Tables 1, S1-S3 (vessel4d.stages.validation_tables)."""
from pathlib import Path

from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.validate import validation_tables

run_snakemake_stage(
    snakemake,
    validation_tables,
    list(snakemake.input.rows),
    list(snakemake.input.rois),
    Path(snakemake.output[0]).parent,
    **snakemake.params.options,
)
