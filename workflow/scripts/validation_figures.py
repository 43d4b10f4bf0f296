"""Snakemake adapter: validation figures (vessel4d.stages.validation_figures)."""
from pathlib import Path

from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.report import validation_figures

run_snakemake_stage(
    snakemake,
    validation_figures,
    list(snakemake.input.metrics),
    list(snakemake.input.tracks),
    list(snakemake.input.gts),
    list(snakemake.input.rois),
    snakemake.input.heatmaps,
    Path(snakemake.output.figures[0]).parent,
    seed_roi_tables=list(snakemake.input.seed_rois),
    **snakemake.params.options,
)
