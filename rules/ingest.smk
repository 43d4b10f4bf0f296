# Recordings -> frames.h5: decode, split the composite, sync on the light toggle, trim and
# downsample (recording trials and synthetic trials that name a session).


rule ingest:
    input:
        source=recording_input,
    output:
        frames=results_path("trials/{trial}/frames.h5"),
    log:
        results_path("logs/{trial}/ingest.log"),
    benchmark:
        results_path("benchmarks/{trial}/ingest.tsv")
    wildcard_constraints:
        trial=names_regex(FRONT),
    params:
        options=ingest_options,
        trial="{trial}",
        code=script_code("ingest"),
    script:
        "../workflow/scripts/ingest.py"
