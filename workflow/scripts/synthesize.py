"""Snakemake adapter: generate a synthetic trial (vessel4d.stages.synthesize_trial)."""
from pathlib import Path

from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.synthetic import synthesize_trial

run_snakemake_stage(
    snakemake,
    synthesize_trial,
    Path(snakemake.output.gt).parent,
    progress=False,
    **snakemake.params.options,
)
