"""Snakemake adapter: filter and cluster primitives (vessel4d.stages.cluster_trajectories)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.cluster_trajectories,
    snakemake.input.trajectories,
    snakemake.output.clusters,
    **snakemake.params.options,
)
