"""Snakemake adapter: calibration, masks and views vs truth (vessel4d.front_validation)."""
from vessel4d.front_validation import validate_front
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    validate_front,
    snakemake.input.gt,
    snakemake.input.calibration,
    snakemake.input.masks,
    snakemake.input.views,
    snakemake.output.table,
    trial=snakemake.params.trial,
)
