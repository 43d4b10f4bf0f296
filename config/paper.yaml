# The paper's full settings, for a CUDA GPU machine (the default config.yaml is sized for a
# 2-core laptop CPU):
#   pip install -c constraints.txt -e ".[gpu]"     # gsplat
#   snakemake --cores 16 --configfile config/paper.yaml
# Same trials as the default study. Not yet run end to end: no GPU has been available to
# this project, so the gsplat backend and this configuration are untested (the CPU path
# and the cpu-demo preset are what the tests and the measured numbers cover).
# Everything not set here is as in config/config.yaml.

results: results/paper

synthetic:
  scale: 1.0               # the rig's own 1360 px views (f = 3200 px)
  n_frames: 111            # ~1000 frames over the nine views, as the paper trains on
  supersample: 3

ingest:
  target_total_frames: 1000  # paper: roughly 1000 total frames for 4DGS

views:
  size_px: 1200            # the paper's crops
  resize_px: null

reconstruction:
  preset: paper            # 3000 coarse + 20000 fine iterations at full resolution
  overrides:
    backend: gsplat
    device: cuda
    threads: null
    # The 14 mm bulk control moves the vessel several times its width; the rigid
    # pre-registration (docs/reconstruction.md) is on here as in cpu-demo.
    global_motion: translation
