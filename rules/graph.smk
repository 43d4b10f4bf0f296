# Filter + cluster -> Delaunay graph -> curation -> tracking (raw and SCF).


rule cluster:
    input:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
    output:
        clusters=results_path("trials/{trial}/clusters.h5"),
    log:
        results_path("logs/{trial}/cluster.log"),
    benchmark:
        results_path("benchmarks/{trial}/cluster.tsv")
    params:
        options={**STUDY.config["filter"], **STUDY.config["cluster"]},
        trial="{trial}",
        code=script_code("cluster"),
    script:
        "../workflow/scripts/cluster.py"


rule build_graph:
    input:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
        clusters=results_path("trials/{trial}/clusters.h5"),
    output:
        graph=results_path("trials/{trial}/graph.h5"),
    log:
        results_path("logs/{trial}/graph.log"),
    params:
        options=STUDY.config["graph"],
        trial="{trial}",
        code=script_code("build_graph"),
    script:
        "../workflow/scripts/build_graph.py"


rule suggest_curation:
    input:
        graph=results_path("trials/{trial}/graph.h5"),
        trajectories=results_path("trials/{trial}/trajectories.h5"),
        views=suggestion_views,
    output:
        suggestions=results_path("trials/{trial}/curation_suggested.yaml"),
    log:
        results_path("logs/{trial}/suggest_curation.log"),
    params:
        options={
            key: value
            for key, value in STUDY.config["auto_curation"].items()
            if key != "apply"
        },
        min_opacity=STUDY.config["filter"]["min_opacity"],
        trial="{trial}",
        code=script_code("suggest_curation"),
    script:
        "../workflow/scripts/suggest_curation.py"


rule curate:
    input:
        graph=results_path("trials/{trial}/graph.h5"),
        curation=curation_input,
    output:
        graph=results_path("trials/{trial}/graph_curated.h5"),
    log:
        results_path("logs/{trial}/curate.log"),
    params:
        trial="{trial}",
        code=script_code("curate"),
    script:
        "../workflow/scripts/curate.py"


rule track:
    input:
        trajectories=results_path("trials/{trial}/trajectories.h5"),
        clusters=results_path("trials/{trial}/clusters.h5"),
        graph=results_path("trials/{trial}/graph_curated.h5"),
    output:
        tracks=results_path("trials/{trial}/tracks.h5"),
    log:
        results_path("logs/{trial}/track.log"),
    benchmark:
        results_path("benchmarks/{trial}/track.tsv")
    params:
        options=STUDY.config["coherence"],
        trial="{trial}",
        code=script_code("track"),
    script:
        "../workflow/scripts/track.py"
