"""Snakemake adapter: ROI time series of a trial (vessel4d.stages.report.roi_timeseries)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.report import roi_timeseries

run_snakemake_stage(
    snakemake,
    roi_timeseries,
    snakemake.input.metrics,
    snakemake.output.figure,
    synthetic=snakemake.params.synthetic,
)
