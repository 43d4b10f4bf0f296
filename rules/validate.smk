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
    log:
        "results/logs/{trial}/validate.log",
    wildcard_constraints:
        trial=names_regex(VALIDATED),
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=lambda wildcards: dict(
            trial=wildcards.trial,
            source=validation_source(wildcards),
            **config["stress"],
        ),
        trial="{trial}",
        code=stage_digest("validate"),
    script:
        "../workflow/scripts/validate_trial.py"


rule validate_curation:
    input:
        graph="results/trials/{trial}/graph.h5",
        suggestions="results/trials/{trial}/curation_suggested.yaml",
        gt=ground_truth,
    output:
        table="results/validation/{trial}_curation.csv",
    log:
        "results/logs/{trial}/validate_curation.log",
    wildcard_constraints:
        trial=names_regex(VALIDATED),
    conda:
        "../envs/vessel4d.yaml"
    params:
        trial="{trial}",
        code=stage_digest("validate_curation"),
    script:
        "../workflow/scripts/validate_curation.py"


rule auto_curation_table:
    input:
        tables=expand("results/validation/{trial}_curation.csv", trial=VALIDATED.index),
    output:
        table=report(
            "results/tables/auto_curation.csv",
            caption="../workflow/report/auto_curation.rst",
            category="Synthetic validation tables",
        ),
    log:
        "results/logs/auto_curation_table.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        code=stage_digest("tables"),
    script:
        "../workflow/scripts/auto_curation_table.py"


rule validation_tables:
    input:
        rows=expand("results/validation/{trial}.csv", trial=VALIDATED.index),
        rois=expand("results/validation/{trial}_rois.csv", trial=VALIDATED.index),
    output:
        **{
            f"{stem}_{ext}": report(
                f"results/tables/{stem}.{ext}",
                caption=f"../workflow/report/{stem}.rst",
                category="Synthetic validation tables",
            )
            for stem in VALIDATION_TABLES
            for ext in ("csv", "tex")
        },
    log:
        "results/logs/validation_tables.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=config["validation"],
        code=stage_digest("tables"),
    script:
        "../workflow/scripts/validation_tables.py"


rule validate_front:
    input:
        gt="results/synthetic/{trial}/gt.h5",
        calibration=trial_calibration,
        masks="results/trials/{trial}/masks.h5",
        views="results/trials/{trial}/views.h5",
    output:
        table=report(
            "results/validation/{trial}_front.csv",
            caption="../workflow/report/front_validation.rst",
            category="Synthetic validation tables",
        ),
    log:
        "results/logs/{trial}/validate_front.log",
    wildcard_constraints:
        trial=names_regex(FRONT_SYNTHETIC),
    conda:
        "../envs/vessel4d.yaml"
    params:
        trial="{trial}",
        code=stage_digest("validate_front"),
    script:
        "../workflow/scripts/validate_front.py"
