"""Snakemake adapter: condition-level comparison (vessel4d.stages.condition_comparison)."""
from pathlib import Path

from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.report import condition_comparison

run_snakemake_stage(
    snakemake,
    condition_comparison,
    snakemake.input.study,
    list(snakemake.input.metrics),
    list(snakemake.input.tracks),
    list(snakemake.params.trials),
    Path(snakemake.output.condition_summary_csv).parent,
    Path(snakemake.output.condition_bars_displacement).parent,
    **snakemake.params.options,
)
