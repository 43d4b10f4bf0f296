"""Snakemake adapter: apply the trial's curation file (vessel4d.stages.curate_graph)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.graph import curate_graph

run_snakemake_stage(
    snakemake,
    curate_graph,
    snakemake.input.graph,
    snakemake.output.graph,
    curation=snakemake.input.curation[0] if snakemake.input.curation else None,
)
