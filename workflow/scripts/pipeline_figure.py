"""Snakemake adapter: the pipeline figure of a trial (vessel4d.stages.report.pipeline_figure)."""
from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.report import pipeline_figure

run_snakemake_stage(
    snakemake,
    pipeline_figure,
    *(snakemake.input[k] for k in ("frames", "masks", "views", "trajectories", "clusters",
                                   "tracks", "metrics")),
    snakemake.output.figure,
    synthetic=snakemake.params.synthetic,
)
