"""Snakemake adapter: filter and cluster primitives (vessel4d.stages.cluster_trajectories)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.graph import cluster_trajectories

run_snakemake_stage(
    snakemake,
    cluster_trajectories,
    snakemake.input.trajectories,
    snakemake.output.clusters,
    **snakemake.params.options,
)
