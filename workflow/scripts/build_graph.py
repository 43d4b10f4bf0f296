"""Snakemake adapter: pruned Delaunay graph at t = 0 (vessel4d.stages.build_graph)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.build_graph,
    snakemake.input.trajectories,
    snakemake.input.clusters,
    snakemake.output.graph,
    **snakemake.params.options,
)
