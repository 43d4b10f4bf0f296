# Sources of per-frame primitives. Reconstruction (4DGS) comes later; for now an
# external export (trajectories-h5, ply-4dgs, npy-xyzrgb) is imported.


rule import_trajectories:
    input:
        source=trial_field("source"),
    output:
        trajectories="results/trials/{trial}/trajectories.h5",
    params:
        options=lambda wildcards: dict(
            source_format=TRIALS.loc[wildcards.trial, "source_format"],
            mm_per_unit=float(TRIALS.loc[wildcards.trial, "mm_per_unit"]),
            fps=optional_number(TRIALS.loc[wildcards.trial, "fps"]),
        ),
        trial="{trial}",
        code=stage_digest("import"),
    log:
        "results/logs/{trial}/import.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/import_trajectories.py"
