# vessel4d workflow. Logic lives in src/vessel4d; rules are thin script: adapters.
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "rules/common.smk"
include: "rules/synthetic.smk"
include: "rules/ingest.smk"
include: "rules/calibrate.smk"
include: "rules/segment.smk"
include: "rules/reconstruct.smk"
include: "rules/graph.smk"
include: "rules/metrics.smk"
include: "rules/validate.smk"
include: "rules/figures.smk"


rule all:
    default_target: True
    input:
        ALL_OUTPUTS,
        results_path("provenance.json"),
