"""Snakemake adapter: generate the deforming-tube example (vessel4d.stages.make_example)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.example import make_example

run_snakemake_stage(snakemake, make_example, snakemake.output[0], **snakemake.params.options)
