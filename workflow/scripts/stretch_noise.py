"""Snakemake adapter: edge-stretch noise of the seed sweep (vessel4d.stages.noise)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.noise import stretch_noise_table

run_snakemake_stage(
    snakemake,
    stretch_noise_table,
    list(snakemake.input.tracks),
    list(snakemake.input.gts),
    list(snakemake.params.trials),
    dict(snakemake.params.seeds),
    snakemake.output.csv,
    coherence=dict(snakemake.params.coherence),
    stress=dict(snakemake.params.stress),
)
