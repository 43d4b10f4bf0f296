$schema: "https://json-schema.org/draft/2020-12/schema"
description: one row of the trial sheet (config/trials.tsv)
type: object
properties:
  trial:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
    description: unique trial name (letters, digits, '_', '.', '-'); names the results folder
  condition:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
    description: experimental condition the trial belongs to
  source:
    type: string
    description: reconstruction export (file or folder, as source_format requires)
  source_format:
    enum: [trajectories-h5, ply-4dgs, npy-xyzrgb, synthetic, oracle, recording]
    description: >-
      format of source; synthetic generates the trial (no source); oracle samples the
      diagnostic source on the synthetic trial named in source; recording is a rig
      recording (a folder with recording.yaml, a composite video, or a folder of one
      video or image folder per camera) that goes through ingest, segmentation and views
  mm_per_unit:
    type: number
    exclusiveMinimum: 0
    description: millimetres per world unit of the source
  fps:
    type: number
    exclusiveMinimum: 0
    description: frame rate (Hz); required unless the source carries frame times
  export_record:
    type: string
    description: >-
      ply-4dgs only: the vessel4d_export.yaml (or its folder) of the export-dnerf the
      model was trained on; gives the frame times (then fps stays empty) and the scale
      (then mm_per_unit may stay empty)
  rois:
    type: string
    description: ROI definition file; empty = resources/rois/<trial>.yaml (or a synthetic trial's own)
  magnitude_mm:
    type: number
    minimum: 0
    description: synthetic trials only, nominal deformation magnitude (mm); empty = default
  curation:
    type: string
    description: optional position-keyed curation file (resources/curation/*.yaml)
  session:
    type: string
    description: >-
      rig session (config/sessions.tsv) whose calibration the trial uses; required for
      recordings, and makes a synthetic trial go through ingest, segmentation and views
  start_s:
    type: number
    minimum: 0
    description: trim start in seconds of the reference camera's clock (recordings)
  end_s:
    type: number
    exclusiveMinimum: 0
    description: trim end in seconds of the reference camera's clock (recordings)
  segmentation:
    enum: [threshold, sam2]
    description: segmentation backend of this trial; empty = config segmentation.backend
  replicate:
    type: string
    description: >-
      optional pairing label: trials of different conditions with the same replicate
      (e.g. the same phantom and clot setup) are compared pairwise
  prompts:
    type: string
    description: SAM2 prompt file of this trial (docs/sam2.md)
  seed:
    type: integer
    minimum: 0
    description: >-
      reconstruction seed of this trial (reconstructed trials only); empty = the
      reconstruction preset's (config validation.seeds derives seed runs from it)
required: [trial, condition, source_format]
allOf:
  - if:
      properties:
        source_format: {enum: [trajectories-h5, ply-4dgs, npy-xyzrgb]}
    then:
      # rois may be empty: resources/rois/<trial>.yaml is then read (vessel4d.study).
      required: [source]
  - if:
      properties:
        source_format: {enum: [trajectories-h5, npy-xyzrgb]}
    then:
      required: [mm_per_unit]
  - if:
      properties:
        source_format: {const: npy-xyzrgb}
    then:
      required: [fps]
  # A ply-4dgs row takes its frame times and scale from fps and mm_per_unit or from
  # the export record (vessel4d.study refuses fps beside a record).
  - if:
      properties:
        source_format: {const: ply-4dgs}
      not: {required: [export_record]}
    then:
      required: [fps, mm_per_unit]
  - if:
      required: [export_record]
    then:
      properties:
        source_format: {const: ply-4dgs}
  - if:
      properties:
        source_format: {const: oracle}
    then:
      required: [source]
  - if:
      properties:
        source_format: {const: recording}
    then:
      required: [source, session]
  - if:
      properties:
        source_format: {const: synthetic}
    then:
      properties:
        condition: {enum: [bulk, pull, bench-cervical, bench-terminus]}
