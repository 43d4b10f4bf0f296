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


rule export_paraview:
    input:
        tracks="results/trials/{trial}/tracks.h5",
        metrics="results/trials/{trial}/metrics.h5",
        trajectories="results/trials/{trial}/trajectories.h5",
        clusters="results/trials/{trial}/clusters.h5",
    output:
        series=directory("results/trials/{trial}/paraview"),
        cloud="results/trials/{trial}/clusters_t0.ply",
    log:
        "results/logs/{trial}/export_paraview.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        variant=config["metrics"]["primary_variant"],
        trial="{trial}",
        code=stage_digest("export_vtk"),
    script:
        "../workflow/scripts/export_paraview.py"


# `snakemake paraview`: the ParaView exports of every analysed trial.
rule paraview:
    default_target: False
    input:
        expand("results/trials/{trial}/paraview", trial=ANALYSED.index),
        expand("results/trials/{trial}/clusters_t0.ply", trial=ANALYSED.index),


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
