"""Snakemake adapter: generate a synthetic trial (vessel4d.stages.synthesize_trial)."""
from pathlib import Path

from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    stages.synthesize_trial,
    Path(snakemake.output.gt).parent,
    progress=False,
    **snakemake.params.options,
)
