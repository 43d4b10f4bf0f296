# Edge stretch, stress proxy, ROI summaries; study-level table.


rule metrics:
    input:
        tracks="results/trials/{trial}/tracks.h5",
        rois=rois_input,
    output:
        metrics="results/trials/{trial}/metrics.h5",
        table="results/trials/{trial}/metrics.csv",
        summary=report(
            "results/trials/{trial}/summary.csv",
            caption="../workflow/report/summary.rst",
            category="ROI metrics",
            subcategory="{trial}",
        ),
    log:
        "results/logs/{trial}/metrics.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        options={**config["stress"], **config["metrics"]},
        trial="{trial}",
        code=stage_digest("metrics"),
    script:
        "../workflow/scripts/metrics.py"


rule study_summary:
    input:
        summaries=expand("results/trials/{trial}/summary.csv", trial=ANALYSED.index),
    output:
        summary=report(
            "results/study_summary.csv",
            caption="../workflow/report/study_summary.rst",
            category="Study",
        ),
    log:
        "results/logs/study_summary.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        trials=list(ANALYSED.index),
        conditions=list(ANALYSED["condition"]),
        code=stage_digest("study"),
    script:
        "../workflow/scripts/study_summary.py"
