# frames.h5 -> masks.h5 (threshold or SAM2) -> views.h5 (masked, cropped, exact K).


rule segment:
    input:
        frames="results/trials/{trial}/frames.h5",
        prompts=prompts_input,
    output:
        masks="results/trials/{trial}/masks.h5",
        coverage_csv="results/trials/{trial}/mask_coverage.csv",
        coverage=report(
            "results/trials/{trial}/mask_coverage.png",
            caption="../workflow/report/mask_coverage.rst",
            category="Segmentation",
            subcategory="{trial}",
        ),
    log:
        "results/logs/{trial}/segment.log",
    benchmark:
        "results/benchmarks/{trial}/segment.tsv"
    wildcard_constraints:
        trial=names_regex(FRONT),
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=segmentation_options,
        trial="{trial}",
        code=stage_digest("segment"),
    script:
        "../workflow/scripts/segment.py"


rule prepare_views:
    input:
        frames="results/trials/{trial}/frames.h5",
        masks="results/trials/{trial}/masks.h5",
        calibration=trial_calibration,
    output:
        views="results/trials/{trial}/views.h5",
    log:
        "results/logs/{trial}/views.log",
    benchmark:
        "results/benchmarks/{trial}/views.tsv"
    wildcard_constraints:
        trial=names_regex(FRONT),
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=views_options,
        trial="{trial}",
        code=stage_digest("views"),
    script:
        "../workflow/scripts/prepare_views.py"
