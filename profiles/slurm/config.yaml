# SLURM executor profile (snakemake-executor-plugin-slurm, in the `slurm` extra):
#   snakemake --profile profiles/slurm
# Snakemake still loads the workflow profile profiles/default/ (checksum limit) beside it.
# Each job is submitted with sbatch; set your partition (and account, if your cluster
# uses accounting) below or per rule with `resources:`. Tested in CI on a one-node Slurm
# (.ci/slurm.sh).
executor: slurm
jobs: 8
# The plugin polls sacct by default, which hangs forever where accounting is off.
slurm-status-command: squeue
slurm-no-account: true
slurm-init-seconds-before-status-checks: 5
default-resources:
  slurm_partition: debug
  mem_mb: 4000
  runtime: 120
latency-wait: 10
