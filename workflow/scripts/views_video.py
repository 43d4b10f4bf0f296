"""Snakemake adapter: the raw multi-view video of a trial (vessel4d.stages.report.views_video)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.report import views_video

run_snakemake_stage(
    snakemake,
    views_video,
    snakemake.input.frames,
    snakemake.output.video,
    synthetic=snakemake.params.synthetic,
)
