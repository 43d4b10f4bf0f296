"""Snakemake adapter: preview figures of a synthetic trial (vessel4d.synthetic.figures)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.synthetic.figures import synthetic_previews

run_snakemake_stage(
    snakemake,
    synthetic_previews,
    snakemake.input.gt,
    snakemake.input.recording,
    snakemake.input.rois,
    snakemake.output.views,
    snakemake.output.deformation,
)
