"""Snakemake adapter: 4DGS reconstruction (vessel4d.reconstruct.stage.reconstruct_trial)."""
from vessel4d.reconstruct.stage import reconstruct_trial
from vessel4d.runner import run_snakemake_stage

run_snakemake_stage(
    snakemake,
    reconstruct_trial,
    snakemake.input.views,
    snakemake.output.trajectories,
    checkpoint_dir=snakemake.params.checkpoint_dir,
    stale_checkpoint="restart",
    keep_checkpoint=False,
    log_csv=snakemake.output.log_csv,
    psnr_csv=snakemake.output.psnr_csv,
    preview=snakemake.output.preview,
    progress=False,
    **snakemake.params.options,
)
