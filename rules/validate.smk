# Validation of synthetic trials against their ground truth.


rule validate_trial:
    input:
        tracks=results_path("trials/{trial}/tracks.h5"),
        metrics=results_path("trials/{trial}/metrics.h5"),
        gt=ground_truth,
        rois=rois_input,
    output:
        row=results_path("validation/{trial}.csv"),
        rois=results_path("validation/{trial}_rois.csv"),
    log:
        results_path("logs/{trial}/validate.log"),
    wildcard_constraints:
        trial=names_regex(VALIDATED),
    params:
        options=lambda wildcards: dict(
            trial=wildcards.trial,
            source=validation_source(wildcards),
            **STUDY.config["stress"],
        ),
        trial="{trial}",
        code=script_code("validate_trial"),
    script:
        "../workflow/scripts/validate_trial.py"


rule validate_curation:
    input:
        graph=results_path("trials/{trial}/graph.h5"),
        suggestions=results_path("trials/{trial}/curation_suggested.yaml"),
        gt=ground_truth,
    output:
        table=results_path("validation/{trial}_curation.csv"),
    log:
        results_path("logs/{trial}/validate_curation.log"),
    wildcard_constraints:
        trial=names_regex(VALIDATED),
    params:
        trial="{trial}",
        code=script_code("validate_curation"),
    script:
        "../workflow/scripts/validate_curation.py"


rule auto_curation_table:
    input:
        tables=expand(results_path("validation/{trial}_curation.csv"), trial=VALIDATED),
    output:
        table=report(
            results_path("tables/auto_curation.csv"),
            caption="../workflow/report/auto_curation.rst",
            category="Synthetic validation tables",
        ),
    log:
        results_path("logs/auto_curation_table.log"),
    params:
        code=script_code("auto_curation_table"),
    script:
        "../workflow/scripts/auto_curation_table.py"


rule validation_tables:
    input:
        rows=expand(results_path("validation/{trial}.csv"), trial=TABLED),
        rois=expand(results_path("validation/{trial}_rois.csv"), trial=TABLED),
    output:
        **{
            f"{stem}_{ext}": report(
                f"{RESULTS}/tables/{stem}.{ext}",
                caption=f"../workflow/report/{stem}.rst",
                category="Synthetic validation tables",
            )
            for stem in VALIDATION_TABLES
            for ext in ("csv", "tex")
        },
        columns=report(
            f"{RESULTS}/tables/columns.csv",
            caption="../workflow/report/columns.rst",
            category="Synthetic validation tables",
        ),
    log:
        results_path("logs/validation_tables.log"),
    params:
        options={"ddof": STUDY.config["validation"]["ddof"]},
        code=script_code("validation_tables"),
    script:
        "../workflow/scripts/validation_tables.py"


# Mean and spread over the reconstruction seeds of config validation.seeds.
rule seed_spread:
    input:
        rows=expand(results_path("validation/{trial}.csv"), trial=SEED_SWEEP),
        rois=expand(results_path("validation/{trial}_rois.csv"), trial=SEED_SWEEP),
    output:
        csv=report(
            results_path("tables/seed_spread.csv"),
            caption="../workflow/report/seed_spread.rst",
            category="Synthetic validation tables",
        ),
        tex=results_path("tables/seed_spread.tex"),
    log:
        results_path("logs/seed_spread.log"),
    params:
        seeds={t: STUDY.seed(t) for t in SEED_SWEEP},
        ddof=STUDY.config["validation"]["ddof"],
        code=script_code("seed_spread"),
    script:
        "../workflow/scripts/seed_spread.py"


rule stretch_noise:
    input:
        tracks=expand(results_path("trials/{trial}/tracks.h5"), trial=SEED_SWEEP),
        gts=[STUDY.ground_truth(t) for t in SEED_SWEEP],
    output:
        csv=report(
            results_path("tables/stretch_noise.csv"),
            caption="../workflow/report/stretch_noise.rst",
            category="Synthetic validation tables",
        ),
    log:
        results_path("logs/stretch_noise.log"),
    params:
        trials=SEED_SWEEP,
        seeds={t: STUDY.seed(t) for t in SEED_SWEEP},
        coherence=STUDY.config["coherence"],
        stress=STUDY.config["stress"],
        code=script_code("stretch_noise"),
    script:
        "../workflow/scripts/stretch_noise.py"


rule validate_front:
    input:
        gt=results_path("synthetic/{trial}/gt.h5"),
        calibration=trial_calibration,
        masks=results_path("trials/{trial}/masks.h5"),
        views=results_path("trials/{trial}/views.h5"),
    output:
        table=report(
            results_path("validation/{trial}_front.csv"),
            caption="../workflow/report/front_validation.rst",
            category="Synthetic validation tables",
        ),
    log:
        results_path("logs/{trial}/validate_front.log"),
    wildcard_constraints:
        trial=names_regex(FRONT_SYNTHETIC),
    params:
        trial="{trial}",
        code=script_code("validate_front"),
    script:
        "../workflow/scripts/validate_front.py"
