"""Snakemake adapter: masked, cropped views with exact K (vessel4d.views.prepare_views)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.views import prepare_views

run_snakemake_stage(
    snakemake,
    prepare_views,
    snakemake.input.frames,
    snakemake.input.masks,
    snakemake.input.calibration,
    snakemake.output.views,
    progress=False,
    **snakemake.params.options,
)
