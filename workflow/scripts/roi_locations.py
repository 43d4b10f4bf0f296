"""Snakemake adapter: where a trial's ROIs are (vessel4d.stages.report.roi_locations)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.report import roi_locations

run_snakemake_stage(
    snakemake,
    roi_locations,
    snakemake.input.metrics,
    snakemake.output.figure,
    synthetic=snakemake.params.synthetic,
)
