# Sources of per-frame primitives: our 4DGS reconstruction of a front trial's views,
# an external export (trajectories-h5, ply-4dgs, npy-xyzrgb), or the oracle diagnostic
# sampled on a synthetic trial's ground truth.


rule reconstruct:
    input:
        # A seed run (config validation.seeds) fits its base trial's views.
        views=reconstruction_views,
    output:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
        log_csv=results_path("trials/{trial}/reconstruction/training_log.csv"),
        psnr_csv=results_path("trials/{trial}/reconstruction/psnr.csv"),
        # What the preview figure shows (drawn by reconstruction_preview below).
        preview=results_path("trials/{trial}/reconstruction/preview.h5"),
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


# The figure is drawn from preview.h5 in a job of its own, so that editing it reruns no
# reconstruction.
rule reconstruction_preview:
    input:
        preview=results_path("trials/{trial}/reconstruction/preview.h5"),
    output:
        preview_png=report(
            results_path("trials/{trial}/reconstruction/preview.png"),
            caption="../workflow/report/reconstruction_preview.rst",
            category="Reconstruction",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/reconstruction_preview.log"),
    wildcard_constraints:
        trial=names_regex(RECONSTRUCTED),
    params:
        trial="{trial}",
        code=script_code("reconstruction_preview"),
    script:
        "../workflow/scripts/reconstruction_preview.py"


rule import_trajectories:
    input:
        unpack(import_inputs),
    output:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
    log:
        results_path("logs/{trial}/import.log"),
    wildcard_constraints:
        trial=names_regex(IMPORTED),
    params:
        options=import_options,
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
        options=STUDY.config["oracle"],
        trial="{trial}",
        code=script_code("oracle_trajectories"),
    script:
        "../workflow/scripts/oracle_trajectories.py"
