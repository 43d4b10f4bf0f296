# Generated inputs: synthetic phantom trials and the bundled deforming-tube example.


rule example_tube:
    output:
        "results/examples/tube_{condition}_{magnitude}mm.npy",
    log:
        "results/logs/examples/tube_{condition}_{magnitude}mm.log",
    wildcard_constraints:
        condition="pull|bulk",
        magnitude="[0-9]+(\\.[0-9]+)?",
    params:
        options=lambda wildcards: dict(
            condition=wildcards.condition,
            magnitude_mm=float(wildcards.magnitude),
            **STUDY.config["example"],
        ),
        code=script_code("example_tube"),
    script:
        "../workflow/scripts/example_tube.py"


rule synthesize:
    output:
        gt=results_path("synthetic/{trial}/gt.h5"),
        rois=results_path("synthetic/{trial}/rois.yaml"),
        recording=directory(results_path("synthetic/{trial}/recording")),
        calibration=directory(results_path("synthetic/{trial}/calibration")),
    log:
        results_path("logs/{trial}/synthesize.log"),
    wildcard_constraints:
        trial=names_regex(SYNTHETIC),
    # Expensive and deterministic: reusable across checkouts with
    # SNAKEMAKE_OUTPUT_CACHE=... snakemake --cache (docs/workflow.md); cached rules
    # cannot have a benchmark file, the wall time is in the log.
    cache: "omit-software"
    params:
        options=synthetic_options,
        trial="{trial}",
        code=script_code("synthesize"),
    script:
        "../workflow/scripts/synthesize.py"


# The previews are drawn in a job of their own, so that editing a figure reruns no
# synthesis (the generator's code digest covers no plotting module).
rule synthetic_previews:
    input:
        gt=results_path("synthetic/{trial}/gt.h5"),
        rois=results_path("synthetic/{trial}/rois.yaml"),
        recording=results_path("synthetic/{trial}/recording"),
    output:
        views=report(
            results_path("synthetic/{trial}/preview_views.png"),
            caption="../workflow/report/synthetic_views.rst",
            category="Synthetic phantom",
            subcategory="{trial}",
        ),
        deformation=report(
            results_path("synthetic/{trial}/preview_deformation.png"),
            caption="../workflow/report/synthetic_deformation.rst",
            category="Synthetic phantom",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/synthetic_previews.log"),
    wildcard_constraints:
        trial=names_regex(SYNTHETIC),
    params:
        trial="{trial}",
        code=script_code("synthetic_previews"),
    script:
        "../workflow/scripts/synthetic_previews.py"
