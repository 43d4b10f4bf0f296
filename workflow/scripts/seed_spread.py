"""Snakemake adapter: the seed spread of the validation sweep (vessel4d.stages.spread)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.spread import seed_spread_table

run_snakemake_stage(
    snakemake,
    seed_spread_table,
    list(snakemake.input.rows),
    list(snakemake.input.rois),
    dict(snakemake.params.seeds),
    snakemake.output.csv,
    snakemake.output.tex,
    ddof=snakemake.params.ddof,
)
