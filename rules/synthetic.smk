# Generated inputs: the bundled deforming-tube example (the synthetic phantom comes later).


rule example_tube:
    output:
        "results/examples/tube_{condition}_{magnitude}mm.npy",
    wildcard_constraints:
        condition="pull|bulk",
        magnitude="[0-9]+(\\.[0-9]+)?",
    params:
        options=lambda wildcards: dict(
            condition=wildcards.condition,
            magnitude_mm=float(wildcards.magnitude),
            **config["example"],
        ),
        code=stage_digest("example"),
    log:
        "results/logs/examples/tube_{condition}_{magnitude}mm.log",
    conda:
        "../envs/vessel4d.yaml"
    script:
        "../workflow/scripts/example_tube.py"
