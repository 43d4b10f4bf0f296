# frames.h5 -> masks.h5 (threshold or SAM2) -> views.h5 (masked, cropped, exact K).


rule segment:
    input:
        frames=results_path("trials/{trial}/frames.h5"),
        prompts=prompts_input,
    output:
        masks=results_path("trials/{trial}/masks.h5"),
        coverage_csv=results_path("trials/{trial}/mask_coverage.csv"),
    log:
        results_path("logs/{trial}/segment.log"),
    benchmark:
        results_path("benchmarks/{trial}/segment.tsv")
    wildcard_constraints:
        trial=names_regex(FRONT),
    params:
        options=segmentation_options,
        trial="{trial}",
        code=script_code("segment"),
    script:
        "../workflow/scripts/segment.py"


# The figure is drawn from masks.h5 in a job of its own, so that editing it reruns no
# segmentation.
rule mask_coverage_figure:
    input:
        masks=results_path("trials/{trial}/masks.h5"),
    output:
        coverage=report(
            results_path("trials/{trial}/mask_coverage.png"),
            caption="../workflow/report/mask_coverage.rst",
            category="Segmentation",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/mask_coverage_figure.log"),
    wildcard_constraints:
        trial=names_regex(FRONT),
    params:
        trial="{trial}",
        code=script_code("mask_coverage_figure"),
    script:
        "../workflow/scripts/mask_coverage_figure.py"


rule prepare_views:
    input:
        frames=results_path("trials/{trial}/frames.h5"),
        masks=results_path("trials/{trial}/masks.h5"),
        calibration=trial_calibration,
    output:
        views=results_path("trials/{trial}/views.h5"),
    log:
        results_path("logs/{trial}/views.log"),
    benchmark:
        results_path("benchmarks/{trial}/views.tsv")
    wildcard_constraints:
        trial=names_regex(FRONT),
    params:
        options=views_options,
        trial="{trial}",
        code=script_code("prepare_views"),
    script:
        "../workflow/scripts/prepare_views.py"
