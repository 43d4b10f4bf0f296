"""Snakemake adapter: mask-coverage figure (vessel4d.segment.report.coverage_figure)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.segment.report import coverage_figure

run_snakemake_stage(
    snakemake,
    coverage_figure,
    snakemake.input.masks,
    snakemake.output.coverage,
)
