"""Snakemake adapter: automatic curation suggestions (vessel4d.stages.suggest_curation)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.curation import suggest_curation

run_snakemake_stage(
    snakemake,
    suggest_curation,
    snakemake.input.graph,
    snakemake.input.trajectories,
    snakemake.output.suggestions,
    views=snakemake.input.views[0] if snakemake.input.views else None,
    min_opacity=snakemake.params.min_opacity,
    **snakemake.params.options,
)
