"""Snakemake adapter: ParaView time series + PLY cloud (vessel4d.stages.export_paraview)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.export import export_paraview

run_snakemake_stage(
    snakemake,
    export_paraview,
    snakemake.input.tracks,
    snakemake.input.metrics,
    snakemake.input.trajectories,
    snakemake.input.clusters,
    snakemake.output.series,
    snakemake.output.cloud,
    variant=snakemake.params.variant,
)
