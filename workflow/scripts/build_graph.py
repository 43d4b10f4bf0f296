"""Snakemake adapter: pruned Delaunay graph at t = 0 (vessel4d.stages.build_graph)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.graph import build_graph

run_snakemake_stage(
    snakemake,
    build_graph,
    snakemake.input.trajectories,
    snakemake.input.clusters,
    snakemake.output.graph,
    **snakemake.params.options,
)
