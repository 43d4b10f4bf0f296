"""Snakemake adapter: oracle diagnostic source (vessel4d.stages.oracle_source)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.oracle_source,
    snakemake.input.gt,
    snakemake.output.trajectories,
    **snakemake.params.options,
)
