# Recordings -> frames.h5: decode, split the composite, sync on the light toggle, trim and
# downsample (recording trials and synthetic trials that name a session).


rule ingest:
    input:
        source=recording_input,
    output:
        frames="results/trials/{trial}/frames.h5",
    log:
        "results/logs/{trial}/ingest.log",
    benchmark:
        "results/benchmarks/{trial}/ingest.tsv"
    wildcard_constraints:
        trial=names_regex(FRONT),
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=ingest_options,
        trial="{trial}",
        code=stage_digest("ingest"),
    script:
        "../workflow/scripts/ingest.py"
