"""Snakemake adapter: the study's provenance record (vessel4d.stages.provenance)."""
from pathlib import Path

from vessel4d.runner import run_snakemake_stage
from vessel4d.stages.provenance import write_provenance

run_snakemake_stage(
    snakemake,
    write_provenance,
    snakemake.output.record,
    code=snakemake.params.digests,
    repository=snakemake.params.repository,
    study=Path(snakemake.output.record).parent.as_posix(),
)
