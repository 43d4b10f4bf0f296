# Validation of synthetic trials against their ground truth.


rule validate_trial:
    input:
        tracks="results/trials/{trial}/tracks.h5",
        metrics="results/trials/{trial}/metrics.h5",
        gt=ground_truth,
        rois=rois_input,
    output:
        row="results/validation/{trial}.csv",
        rois="results/validation/{trial}_rois.csv",
    wildcard_constraints:
        trial=names_regex(ORACLE),
    params:
        options=lambda wildcards: dict(
            source=TRIALS.loc[wildcards.trial, "source_format"], **config["stress"]
        ),
        trial="{trial}",
        code=stage_digest("validate"),
    log:
        "results/logs/{trial}/validate.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/validate_trial.py"
