# Edge stretch, stress proxy, ROI summaries; study-level table.


rule metrics:
    input:
        tracks=results_path("trials/{trial}/tracks.h5"),
        rois=rois_input,
    output:
        metrics=results_path("trials/{trial}/metrics.h5"),
        table=results_path("trials/{trial}/metrics.csv"),
        summary=report(
            results_path("trials/{trial}/summary.csv"),
            caption="../workflow/report/summary.rst",
            category="ROI metrics",
            subcategory="{trial}",
        ),
    log:
        results_path("logs/{trial}/metrics.log"),
    params:
        options={
            **STUDY.config["stress"],
            **STUDY.config["onset"],
            **STUDY.config["metrics"],
        },
        trial="{trial}",
        code=script_code("metrics"),
    script:
        "../workflow/scripts/metrics.py"


rule export_paraview:
    input:
        tracks=results_path("trials/{trial}/tracks.h5"),
        metrics=results_path("trials/{trial}/metrics.h5"),
        trajectories=results_path("trials/{trial}/trajectories.h5"),
        clusters=results_path("trials/{trial}/clusters.h5"),
    output:
        series=directory(results_path("trials/{trial}/paraview")),
        cloud=results_path("trials/{trial}/clusters_t0.ply"),
    log:
        results_path("logs/{trial}/export_paraview.log"),
    params:
        variant=STUDY.config["metrics"]["primary_variant"],
        trial="{trial}",
        code=script_code("export_paraview"),
    script:
        "../workflow/scripts/export_paraview.py"


# `snakemake paraview`: the ParaView exports of every analysed trial.
rule paraview:
    default_target: False
    input:
        expand(results_path("trials/{trial}/paraview"), trial=ANALYSED),
        expand(results_path("trials/{trial}/clusters_t0.ply"), trial=ANALYSED),


rule study_summary:
    input:
        summaries=expand(results_path("trials/{trial}/summary.csv"), trial=ANALYSED),
    output:
        summary=report(
            results_path("study_summary.csv"),
            caption="../workflow/report/study_summary.rst",
            category="Study",
        ),
    log:
        results_path("logs/study_summary.log"),
    params:
        trials=ANALYSED,
        conditions=[STUDY.condition(t) for t in ANALYSED],
        code=script_code("study_summary"),
    script:
        "../workflow/scripts/study_summary.py"


rule provenance:
    input:
        ALL_OUTPUTS,
    output:
        record=results_path("provenance.json"),
    log:
        results_path("logs/provenance.log"),
    params:
        digests={
            path.stem: script_code(path.stem)
            for path in sorted(
                (Path(workflow.basedir) / "workflow" / "scripts").glob("*.py")
            )
        },
        repository=workflow.basedir,
        code=script_code("provenance"),
    script:
        "../workflow/scripts/provenance.py"
