# The paper's synthetic validation sweep (bulk translation + 1..5 mm pulls) analysed
# with the ORACLE source: primitives on the ground truth, a diagnostic of the analysis'
# own error (not a reconstruction). Builds every validation table and figure in minutes:
#   snakemake --cores 2 --configfile config/oracle.yaml
# Everything not changed here is as in config/config.yaml.
#
# vessel4d study configuration.
# Every default below is the value used in the paper (Nguyen et al., "4D Vessel
# Reconstruction for Benchtop Thrombectomy Analysis"); see config/README.md for how to
# describe your own study, and docs/method.md for what each parameter does.

# Trial sheet (tab-separated): one row per trial. Relative paths in it are resolved
# against the directory snakemake runs in (the repository root).
trials: config/oracle_trials.tsv

# Primitive filters applied before clustering (paper supplement S1.2).
filter:
  min_radius_mm: 0.07      # drop primitives whose largest 1-sigma axis is below this (mm)
  min_opacity: 0.05        # drop primitives with opacity below this
  min_rgb_std: 0.05        # drop near-grey primitives (std of R, G, B below this)
  per_frame_filter: false  # also drop primitives per frame where scales vary over time

# Two-stage clustering at t = 0: KMeans on RGB, then DBSCAN on XYZ per colour group (Eq. 1).
cluster:
  n_color_groups: 5        # K_c
  eps_mm: 0.7              # DBSCAN eps (mm)
  min_samples: 3           # DBSCAN minPts (counting the point itself)
  seed: 0                  # KMeans random state

# Static connectivity: 3D Delaunay on the t = 0 centroids, keep d <= mean + gamma * std (Eq. 5).
graph:
  gamma: 0.25

# Spatial coherence filtering of u = x(t) - x(0) on the locked graph (Eqs. 6-8).
coherence:
  alpha: 0.1               # relaxation towards the weighted neighbour mean
  kappa: 2.5               # Huber threshold tau = kappa * MAD scale
  iterations: 1            # Jacobi iterations per frame
  robust: true             # Huber-like weights (false: plain Laplacian relaxation)
  eps: 1.0e-12             # numerical stabiliser

# Neo-Hookean stress proxy sigma = mu (lambda^2 - 1/lambda), mu = E / (2 (1 + nu)) (Eqs. 12-13).
stress:
  youngs_modulus_mpa: 1.15 # silicone Young's modulus E (MPa)
  poisson_ratio: 0.5       # nu; mu = E / 3 = 0.383 MPa

# Which tracks the CSV tables report: "scf" (coherence-filtered, as the paper) or "raw".
# metrics.h5 always holds both.
metrics:
  primary_variant: scf

# Synthetic ICA/MCA phantom trials (rows of the sheet with source_format "synthetic";
# their condition is bulk, pull, bench-cervical or bench-terminus, magnitude_mm the
# nominal displacement). CPU-sized defaults; the paper's rig at full resolution is
# scale 1.0.
synthetic:
  n_frames: 12             # frame 0 undeformed, linear ramp to the last frame
  scale: 0.1               # resolution scale of the 1360 px views (0.2 -> 272 px, f = 640 px)
  seed: 0
  rig: paper               # paper: the authors' measured nine-camera rig; ring: generic 5 + 4 rings
  layout: cameras          # cameras: per-camera PNG folders; composite: 3 x 3 OBS-style video
  variant: auto            # auto: benchtop-like clutter for bench-* conditions, else clean
  bead_radius_mm: 0.35     # real beads ~0.15 mm; larger so they stay visible at scale 0.2
  bead_spacing_mm: 1.2     # minimum distance between bead centres on the surface
  n_surface_samples: 20000 # dense ground-truth surface samples (same material points each frame)
  supersample: 2           # anti-aliasing: supersample x supersample rays per pixel
  voxel_mm: 0.25           # marching-cubes voxel of the phantom surface
  roi_radius_mm: 3.0       # radius of the R1..R5 ROI spheres

# The oracle reconstruction source (sheet rows with source_format "oracle" and the name
# of a synthetic trial as source): a DIAGNOSTIC that samples primitives on the ground
# truth and lets them follow the true motion, to measure the error the analysis adds.
oracle:
  n_primitives: 60000      # primitives sampled area-uniformly on the t = 0 surface
  noise_mm: 0.01           # per-frame positional noise (std, mm); the bulk-control stress floor scales with it
  seed: 0

# Synthetic validation summaries (tables and agreement figures).
validation:
  ddof: 0                  # Bland-Altman SD: 0 = population SD (the paper's numbers), 1 = sample SD

# The bundled deforming-tube example (used by the default trial sheet).
example:
  n_frames: 12
  seed: 0
