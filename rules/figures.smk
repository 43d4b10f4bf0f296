# Validation figures, cross-condition heatmaps and per-trial videos.


rule heatmap_metrics:
    input:
        tracks=expand("results/trials/{trial}/tracks.h5", trial=ORACLE_PULLS),
        gts=[f"results/synthetic/{ORACLE.loc[t, 'source']}/gt.h5" for t in ORACLE_PULLS],
    output:
        table="results/tables/heatmaps.csv",
    params:
        labels=[f"{synthetic_magnitude(ORACLE.loc[t, 'source']):g} mm" for t in ORACLE_PULLS],
        code=stage_digest("validate"),
    log:
        "results/logs/heatmap_metrics.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/heatmap_metrics.py"


rule validation_figures:
    input:
        metrics=expand("results/trials/{trial}/metrics.h5", trial=ORACLE.index),
        gts=[f"results/synthetic/{s}/gt.h5" for s in ORACLE["source"]],
        rois=expand("results/validation/{trial}_rois.csv", trial=ORACLE.index),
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
    params:
        options=config["validation"],
        code=stage_digest("figures"),
    log:
        "results/logs/validation_figures.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/validation_figures.py"


rule trial_videos:
    input:
        tracks="results/trials/{trial}/tracks.h5",
        metrics="results/trials/{trial}/metrics.h5",
    output:
        displacement="results/videos/{trial}_displacement.mp4",
        stress="results/videos/{trial}_stress.mp4",
    params:
        synthetic=lambda wildcards: TRIALS.loc[wildcards.trial, "source_format"] == "oracle",
        trial="{trial}",
        code=stage_digest("videos"),
    log:
        "results/logs/{trial}/videos.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/trial_videos.py"
