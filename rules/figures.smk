# Validation figures, cross-condition heatmaps and per-trial videos.


rule heatmap_metrics:
    input:
        tracks=expand(results_path("trials/{trial}/tracks.h5"), trial=FIGURE_PULLS),
        gts=[f"{RESULTS}/synthetic/{synthetic_source(t)}/gt.h5" for t in FIGURE_PULLS],
    output:
        table=results_path("tables/heatmaps.csv"),
    log:
        results_path("logs/heatmap_metrics.log"),
    params:
        labels=[
            f"{synthetic_magnitude(synthetic_source(t)):g} mm" for t in FIGURE_PULLS
        ],
        code=script_code("heatmap_metrics"),
    script:
        "../workflow/scripts/heatmap_metrics.py"


rule validation_figures:
    input:
        metrics=expand(results_path("trials/{trial}/metrics.h5"), trial=FIGURE_TRIALS),
        tracks=expand(results_path("trials/{trial}/tracks.h5"), trial=FIGURE_TRIALS),
        gts=[f"{RESULTS}/synthetic/{synthetic_source(t)}/gt.h5" for t in FIGURE_TRIALS],
        rois=expand(results_path("validation/{trial}_rois.csv"), trial=FIGURE_TRIALS),
        # The seed study: the regional bars show the seed mean and spread.
        seed_rois=expand(results_path("validation/{trial}_rois.csv"), trial=SEED_SWEEP),
        heatmaps=results_path("tables/heatmaps.csv"),
    output:
        figures=[
            report(
                f"{RESULTS}/figures/{name}.png",
                caption=f"../workflow/report/figures/{name}.rst",
                category="Synthetic validation figures",
            )
            for name in VALIDATION_FIGURES
        ],
    log:
        results_path("logs/validation_figures.log"),
    params:
        options={"ddof": STUDY.config["validation"]["ddof"]},
        code=script_code("validation_figures"),
    script:
        "../workflow/scripts/validation_figures.py"


rule condition_comparison:
    input:
        study=results_path("study_summary.csv"),
        metrics=expand(results_path("trials/{trial}/metrics.h5"), trial=COMPARED),
        tracks=expand(results_path("trials/{trial}/tracks.h5"), trial=COMPARED),
    output:
        **{
            name.replace(".", "_"): report(
                f"{RESULTS}/tables/{name}",
                caption="../workflow/report/condition_tables.rst",
                category="Condition comparison",
            )
            for name in CONDITION_TABLES
        },
        **{
            name: report(
                f"{RESULTS}/figures/{name}.png",
                caption=f"../workflow/report/figures/{name}.rst",
                category="Condition comparison",
            )
            for name in CONDITION_FIGURES
        },
    log:
        results_path("logs/condition_comparison.log"),
    params:
        trials=COMPARED,
        options=dict(
            conditions=COMPARED_CONDITIONS,
            confidence=STUDY.config["comparison"]["confidence"],
            replicates=STUDY.replicates(COMPARED),
            synthetic=[is_synthetic(t) for t in COMPARED],
        ),
        code=script_code("condition_comparison"),
    script:
        "../workflow/scripts/condition_comparison.py"


rule roi_timeseries:
    input:
        metrics=results_path("trials/{trial}/metrics.h5"),
    output:
        figure=report(
            results_path("trials/{trial}/roi_timeseries.png"),
            caption="../workflow/report/figures/roi_timeseries.rst",
            category="Trials",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/roi_timeseries.log"),
    params:
        synthetic=lambda wildcards: is_synthetic(wildcards.trial),
        trial="{trial}",
        code=script_code("roi_timeseries"),
    script:
        "../workflow/scripts/roi_timeseries.py"


rule roi_locations:
    input:
        metrics=results_path("trials/{trial}/metrics.h5"),
    output:
        figure=report(
            results_path("trials/{trial}/roi_locations.png"),
            caption="../workflow/report/figures/roi_locations.rst",
            category="Trials",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/roi_locations.log"),
    params:
        synthetic=lambda wildcards: is_synthetic(wildcards.trial),
        trial="{trial}",
        code=script_code("roi_locations"),
    script:
        "../workflow/scripts/roi_locations.py"


rule pipeline_figure:
    input:
        frames=results_path("trials/{trial}/frames.h5"),
        masks=results_path("trials/{trial}/masks.h5"),
        views=results_path("trials/{trial}/views.h5"),
        trajectories=results_path("trials/{trial}/trajectories.h5"),
        clusters=results_path("trials/{trial}/clusters.h5"),
        tracks=results_path("trials/{trial}/tracks.h5"),
        metrics=results_path("trials/{trial}/metrics.h5"),
    output:
        figure=report(
            results_path("trials/{trial}/pipeline.png"),
            caption="../workflow/report/figures/pipeline.rst",
            category="Trials",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/pipeline_figure.log"),
    params:
        synthetic=lambda wildcards: is_synthetic(wildcards.trial),
        trial="{trial}",
        code=script_code("pipeline_figure"),
    script:
        "../workflow/scripts/pipeline_figure.py"


rule views_video:
    input:
        frames=results_path("trials/{trial}/frames.h5"),
    output:
        video=results_path("videos/{trial}_views.mp4"),
    log:
        results_path("logs/{trial}/views_video.log"),
    params:
        synthetic=lambda wildcards: is_synthetic(wildcards.trial),
        trial="{trial}",
        code=script_code("views_video"),
    script:
        "../workflow/scripts/views_video.py"


rule trial_videos:
    input:
        tracks=results_path("trials/{trial}/tracks.h5"),
        metrics=results_path("trials/{trial}/metrics.h5"),
    output:
        displacement=results_path("videos/{trial}_displacement.mp4"),
        stress=results_path("videos/{trial}_stress.mp4"),
    log:
        results_path("logs/{trial}/videos.log"),
    params:
        synthetic=lambda wildcards: is_synthetic(wildcards.trial),
        trial="{trial}",
        code=script_code("trial_videos"),
    script:
        "../workflow/scripts/trial_videos.py"
