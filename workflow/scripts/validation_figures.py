"""Snakemake adapter: validation figures (vessel4d.stages.validation_figures)."""
from pathlib import Path

from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.validation_figures,
    list(snakemake.input.metrics),
    list(snakemake.input.gts),
    list(snakemake.input.rois),
    snakemake.input.heatmaps,
    Path(snakemake.output.figures[0]).parent,
    **snakemake.params.options,
)
