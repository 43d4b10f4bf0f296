"""Snakemake adapter: generate the deforming-tube example (vessel4d.stages.make_example)."""
from vessel4d import stages
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(snakemake, stages.make_example, snakemake.output[0], **snakemake.params.options)
