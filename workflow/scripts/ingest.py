"""Snakemake adapter: decode, sync, trim a recording (vessel4d.ingest.ingest_recording)."""
from vessel4d.ingest import ingest_recording
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    ingest_recording,
    snakemake.input.source,
    snakemake.output.frames,
    progress=False,
    **snakemake.params.options,
)
