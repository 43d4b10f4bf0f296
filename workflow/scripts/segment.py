"""Snakemake adapter: vessel masks of every view (vessel4d.segment.segment_frames)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.segment import segment_frames

prompts = snakemake.input.prompts
run_snakemake_stage(
    snakemake,
    segment_frames,
    snakemake.input.frames,
    snakemake.output.masks,
    prompts=prompts[0] if prompts else None,
    report_csv=snakemake.output.coverage_csv,
    progress=False,
    **snakemake.params.options,
)
