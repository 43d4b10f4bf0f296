# Sources of per-frame primitives: our 4DGS reconstruction of a front trial's views,
# an external export (trajectories-h5, ply-4dgs, npy-xyzrgb), or the oracle diagnostic
# sampled on a synthetic trial's ground truth.


rule reconstruct:
    input:
        views=results_path("trials/{trial}/views.h5"),
    output:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
        log_csv=results_path("trials/{trial}/reconstruction/training_log.csv"),
        psnr_csv=results_path("trials/{trial}/reconstruction/psnr.csv"),
        preview_png=report(
            results_path("trials/{trial}/reconstruction/preview.png"),
            caption="../workflow/report/reconstruction_preview.rst",
            category="Reconstruction",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/reconstruct.log"),
    wildcard_constraints:
        trial=names_regex(RECONSTRUCTED),
    # Expensive and deterministic: reusable across checkouts with
    # SNAKEMAKE_OUTPUT_CACHE=... snakemake --cache (docs/workflow.md); cached rules
    # cannot have a benchmark file, the wall time is in the log.
    cache: "omit-software"
    threads: reconstruction_threads()
    params:
        options=reconstruction_options,
        # Unfinished runs resume from here (kept out of the outputs, which Snakemake
        # deletes after a failure); deleted once the trajectories are written.
        checkpoint_dir=results_path("trials/{trial}/reconstruction"),
        trial="{trial}",
        code=script_code("reconstruct"),
    script:
        "../workflow/scripts/reconstruct.py"


rule import_trajectories:
    input:
        source=trial_field("source"),
    output:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
    log:
        results_path("logs/{trial}/import.log"),
    wildcard_constraints:
        trial=names_regex(IMPORTED),
    params:
        options=lambda wildcards: dict(
            source_format=TRIALS.loc[wildcards.trial, "source_format"],
            mm_per_unit=float(TRIALS.loc[wildcards.trial, "mm_per_unit"]),
            fps=optional_number(TRIALS.loc[wildcards.trial, "fps"]),
        ),
        trial="{trial}",
        code=script_code("import_trajectories"),
    script:
        "../workflow/scripts/import_trajectories.py"


rule oracle_trajectories:
    input:
        gt=ground_truth,
    output:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
    log:
        results_path("logs/{trial}/oracle.log"),
    wildcard_constraints:
        trial=names_regex(ORACLE),
    params:
        options=config["oracle"],
        trial="{trial}",
        code=script_code("oracle_trajectories"),
    script:
        "../workflow/scripts/oracle_trajectories.py"
