# Workflow profile auto-loaded by Snakemake 9 for this repository (root Snakefile ->
# profiles/default/). Checksums decide whether an upstream rewrite changed anything;
# the default 1 MB limit would make every identical HDF5 rewrite cascade downstream.
max-checksum-file-size: 2GB
printshellcmds: true
show-failed-logs: true
