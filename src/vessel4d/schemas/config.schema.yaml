$schema: "https://json-schema.org/draft/2020-12/schema"
description: vessel4d study configuration (config/config.yaml)
type: object
additionalProperties: false
properties:
  trials:
    type: string
    description: path of the tab-separated trial sheet
  sessions:
    type: string
    description: path of the tab-separated rig-session sheet
  results:
    type: string
    default: results
    # relative, inside the workflow directory, no parent steps
    pattern: "^(?!/)(?!.*(^|/)\\.\\.(/|$))[A-Za-z0-9_./-]+$"
    description: >-
      folder every output of this study is written to; each shipped study has its own,
      so running one never invalidates another's outputs
  calibrate_sessions:
    type: array
    items: {type: string}
    default: []
    description: sessions of the sheet calibrated even when no trial names them
  ingest:
    type: object
    additionalProperties: false
    properties:
      grid:
        type: array
        items: {type: integer, minimum: 1}
        minItems: 2
        maxItems: 2
      tile_px: {type: [integer, "null"], minimum: 1}
      stride: {type: [integer, "null"], minimum: 1}
      target_frames: {type: [integer, "null"], minimum: 1}
      target_total_frames: {type: [integer, "null"], minimum: 1}
      sync: {type: boolean}
      sync_window_s: {type: [number, "null"], exclusiveMinimum: 0}
      reference_camera: {type: [string, "null"]}
    required: [grid, tile_px, stride, target_frames, target_total_frames, sync,
               sync_window_s, reference_camera]
  calibration:
    type: object
    additionalProperties: false
    properties:
      inner_corners:
        type: array
        items: {type: integer, minimum: 2}
        minItems: 2
        maxItems: 2
      square_mm: {type: number, exclusiveMinimum: 0}
      first_square: {enum: [auto, black, white]}
      board_type: {enum: [chessboard, charuco]}
      aruco_dictionary: {type: string}
      aruco_marker_mm: {type: [number, "null"], exclusiveMinimum: 0}
      marker_corner: {enum: [first, x_end, y_end, last]}
      fix_aspect_ratio: {type: boolean}
      video_stride: {type: integer, minimum: 1}
      intrinsics: {enum: [auto, shared, per-camera]}
      distortion: {enum: [none, radial1, radial2, plain5, rational8]}
      refine: {type: boolean}
      accept_implausible: {type: boolean}
      min_camera_separation_mm: {type: number, minimum: 0}
    # defaults: the settings dataclass (vessel4d.settings.CONFIG_SECTIONS)
  segmentation:
    type: object
    additionalProperties: false
    properties:
      backend: {enum: [threshold, sam2]}
      flicker_threshold: {type: number, exclusiveMinimum: 0}
      threshold_preset: {enum: [auto, black-background, uv-benchtop]}
      threshold: {type: [object, "null"]}
      sam2:
        type: object
        additionalProperties: false
        properties:
          checkpoint: {type: [string, "null"]}
          model_config: {type: string}
          device: {type: string}
        required: [checkpoint, model_config, device]
    required: [backend, flicker_threshold, threshold_preset, threshold, sam2]
  views:
    type: object
    additionalProperties: false
    properties:
      size_px: {type: integer, minimum: 8}
      resize_px: {type: [integer, "null"], minimum: 8}
      undistort: {type: boolean}
    required: [size_px, resize_px, undistort]
  reconstruction:
    type: object
    additionalProperties: false
    properties:
      preset: {enum: [cpu-demo, paper]}
      overrides: {type: [object, "null"]}
    required: [preset, overrides]
  filter:
    type: object
    additionalProperties: false
    properties:
      min_radius_mm: {type: number, minimum: 0}
      min_opacity: {type: number, minimum: 0, maximum: 1}
      min_rgb_std: {type: number, minimum: 0}
      min_visibility: {type: number, minimum: 0, maximum: 1}
      per_frame_filter: {type: boolean}
    # defaults: the settings dataclass (vessel4d.settings.CONFIG_SECTIONS)
  cluster:
    type: object
    additionalProperties: false
    properties:
      n_color_groups: {type: integer, minimum: 1}
      eps_mm: {type: number, exclusiveMinimum: 0}
      min_samples: {type: integer, minimum: 1}
      seed: {type: integer, minimum: 0}
    # defaults: the settings dataclass (vessel4d.settings.CONFIG_SECTIONS)
  graph:
    type: object
    additionalProperties: false
    properties:
      gamma: {type: number}
      min_face_angle_deg: {type: number, minimum: 0, exclusiveMaximum: 60}
    # defaults: the settings dataclass (vessel4d.settings.CONFIG_SECTIONS)
  auto_curation:
    type: object
    additionalProperties: false
    properties:
      apply: {type: boolean}
      max_gap_mm: {type: number, exclusiveMinimum: 0}
      min_outside_px: {type: number, minimum: 0}
      min_second_view_px: {type: number}
      sample_spacing_mm: {type: number, exclusiveMinimum: 0}
      min_component_vertices: {type: integer, minimum: 1}
      max_component_distance_mm: {type: number, exclusiveMinimum: 0}
      crop_box_mm:
        oneOf:
          - {type: "null"}
          - type: array
            minItems: 2
            maxItems: 2
            items: {type: array, minItems: 3, maxItems: 3, items: {type: number}}
      crop_length_mm:
        oneOf: [{type: "null"}, {type: number, exclusiveMinimum: 0}]
      crop_center_mm:
        oneOf:
          - {type: "null"}
          - {type: array, minItems: 3, maxItems: 3, items: {type: number}}
    required: [apply, max_gap_mm, min_outside_px, min_second_view_px, sample_spacing_mm, min_component_vertices,
               max_component_distance_mm, crop_box_mm, crop_length_mm, crop_center_mm]
  coherence:
    type: object
    additionalProperties: false
    properties:
      alpha: {type: number, minimum: 0, maximum: 1}
      kappa: {type: number, exclusiveMinimum: 0}
      iterations: {type: integer, minimum: 0}
      robust: {type: boolean}
      eps: {type: number, exclusiveMinimum: 0}
    # defaults: the settings dataclass (vessel4d.settings.CONFIG_SECTIONS)
  stress:
    type: object
    additionalProperties: false
    properties:
      youngs_modulus_mpa: {type: number, exclusiveMinimum: 0}
      poisson_ratio: {type: number, minimum: -1, maximum: 0.5}
    # defaults: the settings dataclass (vessel4d.settings.CONFIG_SECTIONS)
  onset:
    type: object
    additionalProperties: false
    properties:
      auto_onset: {type: boolean}
      baseline_frames: {type: integer, minimum: 2}
      noise_k: {type: number, exclusiveMinimum: 0}
      min_frames: {type: integer, minimum: 1}
    # defaults: the settings dataclass (vessel4d.settings.CONFIG_SECTIONS)
  metrics:
    type: object
    additionalProperties: false
    properties:
      primary_variant: {enum: [scf, raw]}
    required: [primary_variant]
  synthetic:
    type: object
    additionalProperties: false
    properties:
      n_frames: {type: integer, minimum: 2}
      scale: {type: number, exclusiveMinimum: 0, maximum: 1}
      seed: {type: integer, minimum: 0}
      rig: {enum: [paper, ring]}
      layout: {enum: [cameras, composite]}
      variant: {enum: [auto, clean, benchtop]}
      bead_radius_mm: {type: number, exclusiveMinimum: 0}
      bead_spacing_mm: {type: number, exclusiveMinimum: 0}
      n_surface_samples: {type: integer, minimum: 100}
      supersample: {type: integer, minimum: 1, maximum: 8}
      voxel_mm: {type: number, exclusiveMinimum: 0}
      roi_radius_mm: {type: number, exclusiveMinimum: 0}
      lead_in_frames: {type: integer, minimum: 0}
      sync_offsets_frames:
        type: [array, "null"]
        items: {type: integer, minimum: 0}
      calibration_scale: {type: [number, "null"], exclusiveMinimum: 0, maximum: 1}
      board_marker: {type: [string, "null"]}
    required: [n_frames, scale, seed, rig, layout, variant, bead_radius_mm, bead_spacing_mm,
               n_surface_samples, supersample, voxel_mm, roi_radius_mm]
  oracle:
    type: object
    additionalProperties: false
    properties:
      n_primitives: {type: integer, minimum: 100}
      noise_mm: {type: number, minimum: 0}
      seed: {type: integer, minimum: 0}
    required: [n_primitives, noise_mm, seed]
  validation:
    type: object
    additionalProperties: false
    properties:
      ddof: {enum: [0, 1]}
      seeds:
        description: >-
          reconstruction seeds of the validation sweep: null = one run per trial (its
          sheet seed or the preset's); a list runs every reconstructed synthetic bulk and
          pull trial once per seed (the first under its own name, the others as
          <trial>_seed<s>) and writes tables/seed_spread.csv
        oneOf:
          - type: "null"
          - type: array
            items: {type: integer, minimum: 0}
            minItems: 1
        default: null
    required: [ddof]
  comparison:
    type: object
    additionalProperties: false
    description: condition-level comparison of analysed trials (paper Figs. 10-11)
    properties:
      conditions:
        oneOf:
          - const: auto
          - type: array
            items: {type: string}
            uniqueItems: true
        description: >-
          conditions to compare, reference first; [] = no comparison; auto = every
          condition of the analysed trials in sheet order, except the synthetic
          validation conditions (bulk, pull of synthetic and oracle trials)
      confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
    required: [conditions, confidence]
  example:
    type: object
    additionalProperties: false
    properties:
      n_frames: {type: integer, minimum: 2}
      seed: {type: integer, minimum: 0}
    required: [n_frames, seed]
required: [trials, sessions, ingest, calibration, segmentation, views, reconstruction, auto_curation, metrics, synthetic, oracle, validation, comparison, example]
