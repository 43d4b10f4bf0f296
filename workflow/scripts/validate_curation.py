"""Snakemake adapter: score curation suggestions on the true surface (vessel4d.stages.validate_curation)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.validate import validate_curation

run_snakemake_stage(
    snakemake,
    validate_curation,
    snakemake.input.graph,
    snakemake.input.suggestions,
    snakemake.input.gt,
    snakemake.output.table,
    trial=snakemake.params.trial,
)
