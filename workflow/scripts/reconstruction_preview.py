"""Snakemake adapter: reconstruction preview figure (vessel4d.reconstruct.preview)."""
from vessel4d.reconstruct.preview import reconstruction_preview
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    reconstruction_preview,
    snakemake.input.preview,
    snakemake.output.preview_png,
)
