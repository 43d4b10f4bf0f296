# Sources of per-frame primitives. Reconstruction (4DGS) comes later; for now an
# external export (trajectories-h5, ply-4dgs, npy-xyzrgb) is imported, or the oracle
# diagnostic is sampled on a synthetic trial's ground truth.


rule import_trajectories:
    input:
        source=trial_field("source"),
    output:
        trajectories="results/trials/{trial}/trajectories.h5",
    wildcard_constraints:
        trial=names_regex(IMPORTED),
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


rule oracle_trajectories:
    input:
        gt=ground_truth,
    output:
        trajectories="results/trials/{trial}/trajectories.h5",
    wildcard_constraints:
        trial=names_regex(ORACLE),
    params:
        options=config["oracle"],
        trial="{trial}",
        code=stage_digest("oracle"),
    log:
        "results/logs/{trial}/oracle.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/oracle_trajectories.py"
