"""Snakemake adapter: import an export (vessel4d.stages.import_trajectories)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.trajectories import import_trajectories

run_snakemake_stage(
    snakemake,
    import_trajectories,
    snakemake.input.source,
    snakemake.output.trajectories,
    export_record=snakemake.input.get("export_record"),
    **snakemake.params.options,
)
