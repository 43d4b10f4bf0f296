# Validation figures, cross-condition heatmaps and per-trial videos.


rule heatmap_metrics:
    input:
        tracks=expand("results/trials/{trial}/tracks.h5", trial=FIGURE_PULLS),
        gts=[f"results/synthetic/{synthetic_source(t)}/gt.h5" for t in FIGURE_PULLS],
    output:
        table="results/tables/heatmaps.csv",
    log:
        "results/logs/heatmap_metrics.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        labels=[
            f"{synthetic_magnitude(synthetic_source(t)):g} mm" for t in FIGURE_PULLS
        ],
        code=stage_digest("validate"),
    script:
        "../workflow/scripts/heatmap_metrics.py"


rule validation_figures:
    input:
        metrics=expand("results/trials/{trial}/metrics.h5", trial=FIGURE_TRIALS),
        gts=[f"results/synthetic/{synthetic_source(t)}/gt.h5" for t in FIGURE_TRIALS],
        rois=expand("results/validation/{trial}_rois.csv", trial=FIGURE_TRIALS),
        heatmaps="results/tables/heatmaps.csv",
    output:
        figures=[
            report(
                f"results/figures/{name}.png",
                caption=f"../workflow/report/figures/{name}.rst",
                category="Synthetic validation figures",
            )
            for name in FIGURES
        ],
    log:
        "results/logs/validation_figures.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=config["validation"],
        code=stage_digest("figures"),
    script:
        "../workflow/scripts/validation_figures.py"


rule condition_comparison:
    input:
        study="results/study_summary.csv",
        metrics=expand("results/trials/{trial}/metrics.h5", trial=COMPARED),
    output:
        **{
            name.replace(".", "_"): report(
                f"results/tables/{name}",
                caption="../workflow/report/condition_tables.rst",
                category="Condition comparison",
            )
            for name in CONDITION_TABLES
        },
        **{
            name: report(
                f"results/figures/{name}.png",
                caption=f"../workflow/report/figures/{name}.rst",
                category="Condition comparison",
            )
            for name in CONDITION_FIGURES
        },
    log:
        "results/logs/condition_comparison.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        trials=COMPARED,
        options=dict(
            conditions=COMPARED_CONDITIONS,
            confidence=config["comparison"]["confidence"],
            replicates={
                t: r
                for t in COMPARED
                if (r := sheet_value(TRIALS, t, "replicate")) is not None
            },
            synthetic=[is_synthetic(t) for t in COMPARED],
        ),
        code=stage_digest("conditions"),
    script:
        "../workflow/scripts/condition_comparison.py"


rule trial_videos:
    input:
        tracks="results/trials/{trial}/tracks.h5",
        metrics="results/trials/{trial}/metrics.h5",
    output:
        displacement="results/videos/{trial}_displacement.mp4",
        stress="results/videos/{trial}_stress.mp4",
    log:
        "results/logs/{trial}/videos.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        synthetic=lambda wildcards: is_synthetic(wildcards.trial),
        trial="{trial}",
        code=stage_digest("videos"),
    script:
        "../workflow/scripts/trial_videos.py"
