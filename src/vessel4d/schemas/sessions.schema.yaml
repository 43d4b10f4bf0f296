$schema: "https://json-schema.org/draft/2020-12/schema"
description: one row of the session sheet (config/sessions.tsv)
type: object
properties:
  session:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
    description: unique rig-session name; names results/sessions/<session>/
  calibration:
    type: string
    description: >-
      folder of the session's calibration stills: <camera>.<png|jpg|...> images,
      <camera>.<mp4|mkv|...> videos or <camera>/ image folders (first = reference pose)
  marker:
    type: string
    description: colour of the board's orientation dot (e.g. blue); empty = none
  order_overrides:
    type: string
    description: explicit corner orders, e.g. "cam3=rot180 cam8=flip_lr"
  accept_implausible:
    enum: ["yes", "no"]
    description: >-
      "yes" keeps this session's rig even when it fails the plausibility checks
      (config calibration.accept_implausible does it for every session); empty = the config
required: [session, calibration]
