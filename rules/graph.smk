# Filter + cluster -> Delaunay graph -> curation -> tracking (raw and SCF).


rule cluster:
    input:
        trajectories=TRIAL_DIR + "/trajectories.h5",
    output:
        clusters=TRIAL_DIR + "/clusters.h5",
    params:
        options={**config["filter"], **config["cluster"]},
        trial="{trial}",
        code=stage_digest("cluster"),
    log:
        LOG_DIR + "/cluster.log",
    benchmark:
        "results/benchmarks/{trial}/cluster.tsv"
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/cluster.py"


rule build_graph:
    input:
        trajectories=TRIAL_DIR + "/trajectories.h5",
        clusters=TRIAL_DIR + "/clusters.h5",
    output:
        graph=TRIAL_DIR + "/graph.h5",
    params:
        options=config["graph"],
        trial="{trial}",
        code=stage_digest("graph"),
    log:
        LOG_DIR + "/graph.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/build_graph.py"


rule curate:
    input:
        graph=TRIAL_DIR + "/graph.h5",
        curation=curation_input,
    output:
        graph=TRIAL_DIR + "/graph_curated.h5",
    params:
        trial="{trial}",
        code=stage_digest("curate"),
    log:
        LOG_DIR + "/curate.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/curate.py"


rule track:
    input:
        trajectories=TRIAL_DIR + "/trajectories.h5",
        clusters=TRIAL_DIR + "/clusters.h5",
        graph=TRIAL_DIR + "/graph_curated.h5",
    output:
        tracks=TRIAL_DIR + "/tracks.h5",
    params:
        options=config["coherence"],
        trial="{trial}",
        code=stage_digest("track"),
    log:
        LOG_DIR + "/track.log",
    benchmark:
        "results/benchmarks/{trial}/track.tsv"
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/track.py"
