"""Snakemake adapter: calibrate a rig session (vessel4d.calibrate.calibrate_folder)."""
from vessel4d.calibrate import calibrate_folder
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    calibrate_folder,
    snakemake.input.images,
    snakemake.output.calibration,
    report_csv=snakemake.output.cameras,
    progress=False,
    **snakemake.params.options,
)
