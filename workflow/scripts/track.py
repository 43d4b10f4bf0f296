"""Snakemake adapter: track the locked graph, raw and SCF (vessel4d.stages.track_graph)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.track import track_graph

run_snakemake_stage(
    snakemake,
    track_graph,
    snakemake.input.trajectories,
    snakemake.input.clusters,
    snakemake.input.graph,
    snakemake.output.tracks,
    **snakemake.params.options,
)
