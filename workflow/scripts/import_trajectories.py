"""Snakemake adapter: import an export (vessel4d.stages.import_trajectories)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.import_trajectories,
    snakemake.input.source,
    snakemake.output.trajectories,
    **snakemake.params.options,
)
