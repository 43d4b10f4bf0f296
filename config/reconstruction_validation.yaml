# The whole pipeline, renders -> calibration -> masks -> views -> 4DGS reconstruction
# (cpu-demo) -> analysis -> validation, on the 3 mm and 5 mm synthetic pulls and the
# 14 mm bulk-translation control (the acceptance check of the reconstruction,
# docs/reconstruction.md; ~15 minutes on 2 cores):
#   snakemake --cores 2 --configfile config/reconstruction_validation.yaml
# Everything not set here is as in config/config.yaml.
trials: config/reconstruction_trials.tsv
results: results/reconstruction_validation
