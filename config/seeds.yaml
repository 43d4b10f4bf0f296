# The default study's validation sweep (bulk control + 1..5 mm pulls) and its two
# benchtop-like trials, reconstructed with three seeds: the run-to-run spread of every
# Table 1 column and Table S3 statistic (tables/seed_spread.csv; docs/validation.md: the
# last run's time). 24 reconstructions:
#   snakemake --cores 2 --configfile config/seeds.yaml
# Each trial runs with seed 0 under its own name and as <trial>_seed1, <trial>_seed2,
# which reconstruct the same views. Everything not set here is as in config/config.yaml.
trials: config/seeds_trials.tsv
results: results/seeds
validation:
  seeds: [0, 1, 2]
