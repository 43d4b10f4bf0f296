"""Snakemake adapter: corner and rig figures (vessel4d.calibrate.report.calibration_figures)."""
from vessel4d.calibrate.report import calibration_figures
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    calibration_figures,
    snakemake.input.calibration,
    snakemake.input.images,
    corners_figure=snakemake.output.corners,
    rig_figure=snakemake.output.rig,
)
