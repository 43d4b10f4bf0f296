# A quick study (~5 minutes on 2 cores): the bundled deforming-tube example (a pull and
# a bulk translation, imported), one synthetic 3 mm pull through the whole pipeline
# (renders -> calibration -> masks -> views -> cpu-demo reconstruction -> analysis ->
# validation) and its oracle diagnostic:
#   snakemake --cores 2 --configfile config/quick.yaml
# Everything not set here is as in config/config.yaml.
trials: config/quick_trials.tsv
results: results/quick
