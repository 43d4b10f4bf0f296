"""Snakemake adapter: ParaView time series + PLY cloud (vessel4d.stages.export_paraview)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.export_paraview,
    snakemake.input.tracks,
    snakemake.input.metrics,
    snakemake.input.trajectories,
    snakemake.input.clusters,
    snakemake.output.series,
    snakemake.output.cloud,
    variant=snakemake.params.variant,
)
