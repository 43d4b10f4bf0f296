"""Snakemake adapter: track the locked graph, raw and SCF (vessel4d.stages.track_graph)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.track_graph,
    snakemake.input.trajectories,
    snakemake.input.clusters,
    snakemake.input.graph,
    snakemake.output.tracks,
    **snakemake.params.options,
)
