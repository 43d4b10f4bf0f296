"""Snakemake adapter: displacement and stress videos (vessel4d.stages.trial_videos)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.report import trial_videos

run_snakemake_stage(
    snakemake,
    trial_videos,
    snakemake.input.tracks,
    snakemake.input.metrics,
    snakemake.output.displacement,
    snakemake.output.stress,
    synthetic=snakemake.params.synthetic,
)
