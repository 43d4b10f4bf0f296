# vessel4d study configuration.
# Every default below is the value used in the paper (Nguyen et al., "4D Vessel
# Reconstruction for Benchtop Thrombectomy Analysis"); see config/README.md for how to
# describe your own study, and docs/method.md for what each parameter does.

# Trial sheet (tab-separated): one row per trial. Relative paths in it are resolved
# against the directory snakemake runs in (the repository root).
trials: config/trials.tsv

# Folder of every output of this study. Each shipped study config has its own
# (results/quick, results/oracle, ...), so that running one never invalidates another's
# outputs; a study of your own should name its own too.
results: results

# Rig-session sheet (tab-separated): one row per calibration session, named by the
# trials' `session` column. Only sessions that some trial uses are calibrated, and those
# listed in calibrate_sessions (to check a rig before recording with it): here the three
# real photographs of the paper's rig (resources/real_calibration).
sessions: config/sessions.tsv
calibrate_sessions: [paper_rig_real]

# Primitive filters applied before clustering (paper supplement S1.2).
filter:
  min_radius_mm: 0.07      # drop primitives whose largest 1-sigma axis is below this (mm)
  min_opacity: 0.05        # drop primitives with opacity below this
  min_rgb_std: 0.05        # drop near-grey primitives (std of R, G, B below this)
  min_visibility: 0.01     # drop primitives no training pixel sees (alpha T below this; not in the paper)
  per_frame_filter: false  # also drop primitives per frame where scales vary over time

# Two-stage clustering at t = 0: KMeans on RGB, then DBSCAN on XYZ per colour group (Eq. 1).
cluster:
  n_color_groups: 5        # K_c
  eps_mm: 0.7              # DBSCAN eps (mm)
  min_samples: 3           # DBSCAN minPts (counting the point itself)
  seed: 0                  # KMeans random state

# Static connectivity: 3D Delaunay on the t = 0 centroids, keep d <= mean + gamma * std (Eq. 5).
# The surface triangles of the surface strain: Delaunay triangles whose three sides are kept
# edges, without those thinner than min_face_angle_deg (docs/metrics.md).
graph:
  gamma: 0.25
  min_face_angle_deg: 15.0 # smallest interior angle of a kept triangle (degrees)

# Automatic curation suggestions, written for every trial as
# results/trials/<trial>/curation_suggested.yaml (a curation file: review, edit or accept
# it in `vessel4d curate TRIAL`). An edge is proposed as spanning the gap between two vessel
# segments when a point along it is farther than max_gap_mm from every t = 0 primitive AND
# it leaves the t = 0 silhouettes, beyond its endpoints, of two views (by min_outside_px in
# one and min_second_view_px in another; trials with views only, see docs/curation.md);
# connected components smaller than min_component_vertices, or farther than
# max_component_distance_mm from the main one, as extraneous clusters.
auto_curation:
  apply: false             # true: trials without a curation file of their own use the suggestions
  max_gap_mm: 0.5          # distance from the reconstructed surface (mm)
  min_outside_px: 1.0      # distance outside one view's silhouette (px of the prepared views)
  min_second_view_px: 0.25 # ... and outside a second view's (one bad mask cannot cut an edge)
  sample_spacing_mm: 0.1   # points along each edge
  min_component_vertices: 10
  max_component_distance_mm: 3.0
  crop_box_mm: null        # [[xmin, ymin, zmin], [xmax, ymax, zmax]]: keep only this box
  crop_length_mm: null     # keep this length along the vessel's principal axis ...
  crop_center_mm: null     # ... centred here (null: the vertices' centroid)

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
# Automatic pullback onset (ours, off by default: frame 0 is the onset, the trial sheet's
# start_s): the first frame after frames 1..baseline_frames where the whole-vessel median
# displacement stays above their median + noise_k robust SDs for min_frames frames. Reported
# in the trial's log, metrics.h5 and summary.csv (onset_frame, onset_s); nothing is cut.
onset:
  auto_onset: false
  baseline_frames: 5
  noise_k: 5.0
  min_frames: 3

metrics:
  primary_variant: scf

# Recording -> frames.h5 (paper: "Imaging hardware and acquisition"; docs/ingest.md).
ingest:
  grid: [3, 3]             # OBS composite tiles (rows, cols), row-major in camera order
  tile_px: null            # tile size (px); null: composite size / grid (1360 for 4080 x 4080)
  stride: null             # keep every stride-th frame (null: see the targets)
  target_frames: null      # or: downsample to about this many frames per view
  target_total_frames: null  # or: about this many frames over all views (paper: ~1000 over nine)
  sync: true               # align views on the light-toggle brightness step
  sync_window_s: null      # search the step in the first seconds only (null: whole recording)
  reference_camera: null   # view the others are aligned to (null: the first)

# Chessboard calibration, one per rig session (paper: "Multi-camera calibration and metric
# scaling"; docs/calibration.md). The marker and per-camera order overrides of a session
# are columns of the session sheet.
calibration:
  inner_corners: [7, 5]    # 8 x 6 squares
  square_mm: 7.74375       # metric scale straight from the square size (no fudge factor)
  first_square: auto       # colour of the square at the marked (-x, -y) corner: auto (read
                           # from the marked views) | black | white
  board_type: chessboard   # chessboard | charuco (cv2.aruco; then set aruco_* below)
  aruco_dictionary: DICT_4X4_50
  aruco_marker_mm: null    # ChArUco marker side (mm)
  marker_corner: first     # outer corner the session's marker dot sits at: first|x_end|y_end|last
  fix_aspect_ratio: true   # square pixels (fx = fy): needed for accurate single-view calibrations
  video_stride: 20         # video inputs: use every 20th frame as a board view
  intrinsics: auto         # auto: shared when every camera sees one pose, else per-camera
  distortion: plain5       # k1 k2 p1 p2 k3 (OpenCV's default model)
  refine: false            # joint least-squares refinement of all cameras
  accept_implausible: false  # keep a rig that fails the plausibility checks (two cameras
                           # in one place, a camera on the wrong side of the board, a view
                           # far off the shared model) instead of stopping; per session:
                           # the session sheet's accept_implausible column
  min_camera_separation_mm: 5.0  # closest two camera centres may be (mm)

# Vessel masks (paper: "Video segmentation and background suppression"; docs/segmentation.md).
segmentation:
  backend: threshold       # threshold | sam2 (a trial's `segmentation` column overrides)
  flicker_threshold: 0.25  # flag |coverage change| > this x the view's median coverage
  threshold_preset: auto   # black-background | uv-benchtop | auto (synthetic: by variant)
  threshold: {}            # overrides of the preset's parameters (docs/segmentation.md)
  sam2:                    # docs/sam2.md: needs the sam2 extra (install line there) and real weights
    checkpoint: null       # local SAM 2.1 checkpoint, paper: sam2.1_hiera_large.pt; nothing is downloaded
    model_config: configs/sam2.1/sam2.1_hiera_l.yaml   # must match the checkpoint
    device: cpu

# Reconstruction-ready views (docs/views.md): square crop around the board origin's
# projection, in calibration pixels (1200 at full resolution), K adjusted exactly.
views:
  size_px: 1200
  resize_px: null          # optional output size for CPU runs (null: keep the crop size)
  undistort: true          # remove lens distortion before cropping

# 4DGS reconstruction of the front trials: views.h5 -> trajectories.h5 (docs/reconstruction.md).
reconstruction:
  preset: cpu-demo         # cpu-demo: minutes per trial on 1 CPU core; paper: the reference schedule (for a GPU)
  overrides: {}            # settings over the preset's, e.g. {backend: gsplat, device: cuda}

# Synthetic ICA/MCA phantom trials (rows of the sheet with source_format "synthetic";
# their condition is bulk, pull, bench-cervical or bench-terminus, magnitude_mm the
# nominal displacement). CPU-sized defaults; the paper's rig at full resolution is
# scale 1.0.
synthetic:
  n_frames: 20             # frame 0 undeformed, linear ramp to the last frame
  scale: 0.2               # resolution scale of the 1360 px views (0.2 -> 272 px, f = 640 px)
  seed: 0
  rig: paper               # paper: the authors' measured nine-camera rig; ring: generic 5 + 4 rings
  layout: cameras          # cameras: per-camera PNG folders; composite: 3 x 3 OBS-style video
  variant: auto            # auto: benchtop-like clutter for bench-* conditions, else clean
  bead_radius_mm: 0.35     # real beads ~0.15 mm; larger so they stay visible at scale 0.2
  bead_spacing_mm: 1.2     # minimum distance between bead centres on the surface
  n_surface_samples: 20000 # dense ground-truth surface samples (same material points each frame)
  supersample: 3           # anti-aliasing: supersample x supersample rays per pixel
  voxel_mm: 0.25           # marching-cubes voxel of the phantom surface
  roi_radius_mm: 3.0       # radius of the R1..R5 ROI spheres
  lead_in_frames: 6        # light-off/on frames before frame 0 (a sync event to detect)
  sync_offsets_frames: [0, 1, 0, 2, 0, 1, 0, 0, 1]  # planted per-camera lags (frames)
  calibration_scale: 1.0   # chessboard stills at full resolution, like a real rig
  board_marker: blue       # orientation dot outside the board's first corner (null: none)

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
  seeds: null             # reconstruction seeds of the sweep: null = one run per trial; a list
                           # (config/seeds.yaml: [0, 1, 2]) adds <trial>_seed<s> runs and
                           # tables/seed_spread.csv (mean and spread over the seeds)

# Condition-level comparison of the analysed trials (paper Figs. 10-11; docs/validation.md):
# per condition and ROI the mean max-median values over its trials with a Student-t
# interval, bars with the single trials, peak-deformation maps, and paired differences
# against the first condition for trials with the same `replicate` in the sheet.
comparison:
  # auto: every condition of the analysed trials in sheet order (default study:
  # bench-cervical, bench-terminus), except the synthetic validation conditions (bulk
  # and pull of synthetic/oracle trials); or a list, reference first; [] = none.
  # Fewer than two conditions: no comparison.
  conditions: auto
  confidence: 0.95

# The bundled deforming-tube example (config/quick.yaml's trial sheet).
example:
  n_frames: 12
  seed: 0
