# Filter + cluster -> Delaunay graph -> curation -> tracking (raw and SCF).


rule cluster:
    input:
        trajectories="results/trials/{trial}/trajectories.h5",
    output:
        clusters="results/trials/{trial}/clusters.h5",
    params:
        options={**config["filter"], **config["cluster"]},
        trial="{trial}",
        code=stage_digest("cluster"),
    log:
        "results/logs/{trial}/cluster.log",
    benchmark:
        "results/benchmarks/{trial}/cluster.tsv"
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/cluster.py"


rule build_graph:
    input:
        trajectories="results/trials/{trial}/trajectories.h5",
        clusters="results/trials/{trial}/clusters.h5",
    output:
        graph="results/trials/{trial}/graph.h5",
    params:
        options=config["graph"],
        trial="{trial}",
        code=stage_digest("graph"),
    log:
        "results/logs/{trial}/graph.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/build_graph.py"


rule curate:
    input:
        graph="results/trials/{trial}/graph.h5",
        curation=curation_input,
    output:
        graph="results/trials/{trial}/graph_curated.h5",
    params:
        trial="{trial}",
        code=stage_digest("curate"),
    log:
        "results/logs/{trial}/curate.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/curate.py"


rule track:
    input:
        trajectories="results/trials/{trial}/trajectories.h5",
        clusters="results/trials/{trial}/clusters.h5",
        graph="results/trials/{trial}/graph_curated.h5",
    output:
        tracks="results/trials/{trial}/tracks.h5",
    params:
        options=config["coherence"],
        trial="{trial}",
        code=stage_digest("track"),
    log:
        "results/logs/{trial}/track.log",
    benchmark:
        "results/benchmarks/{trial}/track.tsv"
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/track.py"
