# Filter + cluster -> Delaunay graph -> curation -> tracking (raw and SCF).


rule cluster:
    input:
        trajectories="results/trials/{trial}/trajectories.h5",
    output:
        clusters="results/trials/{trial}/clusters.h5",
    log:
        "results/logs/{trial}/cluster.log",
    benchmark:
        "results/benchmarks/{trial}/cluster.tsv"
    conda:
        "../envs/vessel4d.yaml"
    params:
        options={**config["filter"], **config["cluster"]},
        trial="{trial}",
        code=stage_digest("cluster"),
    script:
        "../workflow/scripts/cluster.py"


rule build_graph:
    input:
        trajectories="results/trials/{trial}/trajectories.h5",
        clusters="results/trials/{trial}/clusters.h5",
    output:
        graph="results/trials/{trial}/graph.h5",
    log:
        "results/logs/{trial}/graph.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=config["graph"],
        trial="{trial}",
        code=stage_digest("graph"),
    script:
        "../workflow/scripts/build_graph.py"


rule suggest_curation:
    input:
        graph="results/trials/{trial}/graph.h5",
        trajectories="results/trials/{trial}/trajectories.h5",
        views=suggestion_views,
    output:
        suggestions="results/trials/{trial}/curation_suggested.yaml",
    log:
        "results/logs/{trial}/suggest_curation.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        options={
            key: value
            for key, value in config["auto_curation"].items()
            if key != "apply"
        },
        min_opacity=config["filter"]["min_opacity"],
        trial="{trial}",
        code=stage_digest("suggest_curation"),
    script:
        "../workflow/scripts/suggest_curation.py"


rule curate:
    input:
        graph="results/trials/{trial}/graph.h5",
        curation=curation_input,
    output:
        graph="results/trials/{trial}/graph_curated.h5",
    log:
        "results/logs/{trial}/curate.log",
    conda:
        "../envs/vessel4d.yaml"
    params:
        trial="{trial}",
        code=stage_digest("curate"),
    script:
        "../workflow/scripts/curate.py"


rule track:
    input:
        trajectories="results/trials/{trial}/trajectories.h5",
        clusters="results/trials/{trial}/clusters.h5",
        graph="results/trials/{trial}/graph_curated.h5",
    output:
        tracks="results/trials/{trial}/tracks.h5",
    log:
        "results/logs/{trial}/track.log",
    benchmark:
        "results/benchmarks/{trial}/track.tsv"
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=config["coherence"],
        trial="{trial}",
        code=stage_digest("track"),
    script:
        "../workflow/scripts/track.py"
