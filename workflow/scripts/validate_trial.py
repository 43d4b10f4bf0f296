"""Snakemake adapter: validate a trial against ground truth (vessel4d.stages.validate_trial)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.validate import validate_trial

run_snakemake_stage(
    snakemake,
    validate_trial,
    snakemake.input.tracks,
    snakemake.input.metrics,
    snakemake.input.gt,
    snakemake.input.rois,
    snakemake.output.row,
    snakemake.output.rois,
    **snakemake.params.options,
)
