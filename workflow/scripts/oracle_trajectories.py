"""Snakemake adapter: oracle diagnostic source (vessel4d.stages.oracle_source)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.oracle import oracle_source

run_snakemake_stage(
    snakemake,
    oracle_source,
    snakemake.input.gt,
    snakemake.output.trajectories,
    **snakemake.params.options,
)
