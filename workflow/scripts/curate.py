"""Snakemake adapter: apply the trial's curation file (vessel4d.stages.curate_graph)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.curate_graph,
    snakemake.input.graph,
    snakemake.output.graph,
    curation=snakemake.input.curation[0] if snakemake.input.curation else None,
)
