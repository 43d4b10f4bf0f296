# Validation of the config and the trial sheet, and input functions. No stage logic.
import re
from pathlib import Path

import pandas as pd
from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

from vessel4d.provenance import code_digest
from vessel4d.study import rois_file, user_curation_file

validate(config, "../workflow/schemas/config.schema.yaml")

# Every output of the study lives under this folder (config ``results``): studies of other
# parameters but the same trial names (config/oracle.yaml, config/quick.yaml, ...) each
# have their own, so running one never invalidates another's outputs. The generated tube
# examples are the exception: named by their parameters, they are shared under
# results/examples.
RESULTS = config["results"].rstrip("/")


def script_code(script):
    """Digest of a rule's script and the vessel4d modules it can import (a ``code`` param:
    Snakemake's own code trigger sees the script only; vessel4d.provenance)."""
    return code_digest(Path(workflow.basedir) / "workflow" / "scripts" / f"{script}.py")


def results_path(path):
    """``path`` inside the study's results folder."""
    return f"{RESULTS}/{path}"


TRIAL_COLUMNS = [
    "trial",
    "condition",
    "source",
    "source_format",
    "mm_per_unit",
    "fps",
    "rois",
    "curation",
]


def number_or_text(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return value


def read_trial_sheet(path):
    try:
        sheet = pd.read_csv(
            path, sep="\t", comment="#", dtype=str, keep_default_na=False
        )
    except FileNotFoundError:
        raise WorkflowError(f"{path}: trial sheet not found (config key 'trials')")
    missing = [c for c in TRIAL_COLUMNS if c not in sheet.columns]
    if missing:
        raise WorkflowError(
            f"{path}: trial sheet is missing column(s) {', '.join(missing)}; "
            f"expected columns: {', '.join(TRIAL_COLUMNS)}"
        )
    # Empty cells are absent values; numeric columns become numbers for the schema.
    sheet = sheet.replace("", None)
    for column in ("mm_per_unit", "fps", "magnitude_mm", "start_s", "end_s"):
        if column in sheet.columns:
            sheet[column] = sheet[column].map(number_or_text, na_action="ignore")
    try:
        validate(sheet, "../workflow/schemas/trials.schema.yaml", set_default=False)
    except WorkflowError as exc:
        raise WorkflowError(f"{path}: invalid trial sheet", exc)
    duplicated = sheet["trial"][sheet["trial"].duplicated()].tolist()
    if duplicated:
        raise WorkflowError(
            f"{path}: trial names must be unique; repeated: {duplicated}"
        )
    return sheet.set_index("trial", drop=False)


TRIALS = read_trial_sheet(config["trials"])
SYNTHETIC = TRIALS[TRIALS["source_format"] == "synthetic"]
ORACLE = TRIALS[TRIALS["source_format"] == "oracle"]
IMPORTED = TRIALS[
    TRIALS["source_format"].isin(["trajectories-h5", "ply-4dgs", "npy-xyzrgb"])
]


def check_oracle_sources():
    unknown = sorted(set(ORACLE["source"]) - set(SYNTHETIC.index))
    if unknown:
        raise WorkflowError(
            f"{config['trials']}: oracle trials must name a synthetic trial of the sheet in "
            f"'source'; unknown: {unknown}"
        )


check_oracle_sources()

SESSION_COLUMNS = ["session", "calibration"]


def read_session_sheet(path):
    try:
        sheet = pd.read_csv(
            path, sep="\t", comment="#", dtype=str, keep_default_na=False
        )
    except FileNotFoundError:
        raise WorkflowError(f"{path}: session sheet not found (config key 'sessions')")
    missing = [c for c in SESSION_COLUMNS if c not in sheet.columns]
    if missing:
        raise WorkflowError(
            f"{path}: session sheet is missing column(s) {', '.join(missing)}; "
            f"expected at least: {', '.join(SESSION_COLUMNS)}"
        )
    sheet = sheet.replace("", None)
    try:
        validate(sheet, "../workflow/schemas/sessions.schema.yaml", set_default=False)
    except WorkflowError as exc:
        raise WorkflowError(f"{path}: invalid session sheet", exc)
    duplicated = sheet["session"][sheet["session"].duplicated()].tolist()
    if duplicated:
        raise WorkflowError(
            f"{path}: session names must be unique; repeated: {duplicated}"
        )
    return sheet.set_index("session", drop=False)


SESSIONS = read_session_sheet(config["sessions"])


def sheet_value(table, name, column):
    """A cell of a sheet, or None when the column is absent or the cell empty."""
    if column not in table.columns:
        return None
    value = table.loc[name, column]
    return None if value is None or pd.isna(value) else value


# Trials that go through ingest -> segment -> views: recordings, and synthetic trials
# that name a rig session.
FRONT = TRIALS[
    (TRIALS["source_format"] == "recording")
    | (
        (TRIALS["source_format"] == "synthetic")
        & TRIALS.index.map(lambda t: sheet_value(TRIALS, t, "session") is not None)
    )
]
FRONT_SYNTHETIC = FRONT[FRONT["source_format"] == "synthetic"]
# Front trials are reconstructed (4DGS) into trajectories.h5.
RECONSTRUCTED = FRONT
# Trials that have per-frame primitives and go through the analysis.
ANALYSED = TRIALS[
    TRIALS.index.isin(IMPORTED.index)
    | TRIALS.index.isin(ORACLE.index)
    | TRIALS.index.isin(RECONSTRUCTED.index)
]
# Trials validated against a ground truth: oracle diagnostics and reconstructed
# synthetic trials.
VALIDATED = TRIALS[
    TRIALS.index.isin(ORACLE.index) | TRIALS.index.isin(FRONT_SYNTHETIC.index)
]


# Rig sessions the front trials use (only these are calibrated).
FRONT_SESSIONS = sorted({sheet_value(TRIALS, t, "session") for t in FRONT.index})
# ... and the sessions the config asks for explicitly.
CALIBRATED_SESSIONS = sorted(
    set(FRONT_SESSIONS) | set(config.get("calibrate_sessions", []))
)


def check_sessions():
    unknown = sorted(set(FRONT_SESSIONS) - set(SESSIONS.index))
    if unknown:
        raise WorkflowError(
            f"{config['trials']}: trials name session(s) {unknown} that are not in "
            f"{config['sessions']}"
        )
    listed = sorted(set(config.get("calibrate_sessions", [])) - set(SESSIONS.index))
    if listed:
        raise WorkflowError(
            f"config calibrate_sessions: session(s) {listed} are not in {config['sessions']}"
        )


check_sessions()


def names_regex(table):
    """Wildcard regex matching exactly the trial names of ``table`` (none: never)."""
    return "|".join(re.escape(name) for name in table.index) or "(?!)"


# Names can neither leave the results folder (no slash, no leading dot) nor reach a shell: the
# schemas enforce the same pattern on the sheets.
wildcard_constraints:
    trial="[A-Za-z0-9][A-Za-z0-9_.-]*",
    session="[A-Za-z0-9][A-Za-z0-9_.-]*",


def trial_field(field):
    return lambda wildcards: TRIALS.loc[wildcards.trial, field]


def optional_number(value):
    return None if pd.isna(value) else float(value)


def synthetic_options(wildcards):
    """SynthesisConfig fields of a synthetic trial: config section plus its sheet row."""
    row = SYNTHETIC.loc[wildcards.trial]
    options = dict(config["synthetic"])
    variant = options.pop("variant")
    magnitude = row.get("magnitude_mm")
    return dict(
        options,
        condition=row["condition"],
        magnitude_mm=optional_number(magnitude),
        fps=optional_number(row["fps"]) or 20.0,
        variant=None if variant == "auto" else variant,
    )


def synthetic_source(trial):
    """The synthetic trial whose ground truth ``trial`` (oracle or synthetic) is scored on."""
    row = TRIALS.loc[trial]
    return row["source"] if row["source_format"] == "oracle" else trial


def is_synthetic(trial):
    """Whether a trial's data are synthetic (marked SYNTHETIC in its outputs)."""
    return TRIALS.loc[trial, "source_format"] in ("synthetic", "oracle")


def rois_input(wildcards):
    """The sheet's ROI file, else resources/rois/<trial>.yaml (the ROI editor's), else
    the phantom's generated ROIs (vessel4d.study.rois_file)."""
    trial = wildcards.trial
    return str(
        rois_file(
            trial,
            sheet_value(TRIALS, trial, "rois"),
            synthetic_source=synthetic_source(trial) if is_synthetic(trial) else None,
            results=RESULTS,
        )
    )


def ground_truth(wildcards):
    return f"{RESULTS}/synthetic/{synthetic_source(wildcards.trial)}/gt.h5"


def validation_source(wildcards):
    """The source label of a validation row: the oracle, or our 4DGS reconstruction."""
    return "oracle" if wildcards.trial in ORACLE.index else "4dgs"


def curation_input(wildcards):
    """The user's curation file; without one, the automatic suggestions where
    auto_curation.apply is set; else none."""
    edited = user_curation_file(
        wildcards.trial, sheet_value(TRIALS, wildcards.trial, "curation")
    )
    if edited:
        return [str(edited)]
    if config["auto_curation"]["apply"]:
        return [f"{RESULTS}/trials/{wildcards.trial}/curation_suggested.yaml"]
    return []


def suggestion_views(wildcards):
    """views.h5 of the trial (or of an oracle trial's source) for the silhouette test."""
    trial = wildcards.trial
    if trial in ORACLE.index:
        trial = TRIALS.loc[trial, "source"]
    return [f"{RESULTS}/trials/{trial}/views.h5"] if trial in FRONT.index else []


VALIDATION_TABLES = [
    "synthetic_validation",
    "synthetic_validation_supp",
    "regional_summary",
    "scf_ablation",
]


def synthetic_magnitude(trial):
    value = SYNTHETIC.loc[trial].get("magnitude_mm")
    if value is None or pd.isna(value):
        from vessel4d.synthetic.deform import DEFAULT_MAGNITUDE_MM

        return DEFAULT_MAGNITUDE_MM[SYNTHETIC.loc[trial, "condition"]]
    return float(value)


def validated_condition(trial):
    return SYNTHETIC.loc[synthetic_source(trial), "condition"]


def sweep(trials):
    """(pull trials by magnitude, bulk trials) among ``trials`` (validated trials)."""
    pulls = sorted(
        (t for t in trials if validated_condition(t) == "pull"),
        key=lambda t: synthetic_magnitude(synthetic_source(t)),
    )
    return pulls, [t for t in trials if validated_condition(t) == "bulk"]


# The validation figures show one source's sweep (a bulk control and pulls): our 4DGS
# reconstructions where the study has them, else the oracle diagnostic.
RECONSTRUCTED_SWEEP = sweep([t for t in VALIDATED.index if t in FRONT_SYNTHETIC.index])
ORACLE_SWEEP = sweep(list(ORACLE.index))
FIGURE_PULLS, FIGURE_BULK = (
    RECONSTRUCTED_SWEEP if all(RECONSTRUCTED_SWEEP) else ORACLE_SWEEP
)
HAS_VALIDATION_FIGURES = bool(FIGURE_PULLS) and bool(FIGURE_BULK)
FIGURE_TRIALS = FIGURE_BULK[:1] + FIGURE_PULLS
# The tables need validated pull trials (oracle or reconstructed).
HAS_PULL_VALIDATION = any(validated_condition(t) == "pull" for t in VALIDATED.index)


# Trials the comparison may draw from: with conditions "auto", not the synthetic
# validation sweep (bulk and pull of synthetic and oracle trials).
VALIDATION_SWEEP = ANALYSED["source_format"].isin(["synthetic", "oracle"]) & ANALYSED[
    "condition"
].isin(["bulk", "pull"])


def comparison_conditions():
    """The compared conditions (config ``comparison``), reference first; [] for none."""
    wanted = config["comparison"]["conditions"]
    if wanted == "auto":
        wanted = list(dict.fromkeys(ANALYSED.loc[~VALIDATION_SWEEP, "condition"]))
        return wanted if len(wanted) >= 2 else []
    wanted = list(wanted)
    present = set(ANALYSED["condition"])
    absent = [c for c in wanted if c not in present]
    if absent:
        raise WorkflowError(
            f"config comparison.conditions: no analysed trial of {config['trials']} has "
            f"condition(s) {absent}; present: {sorted(present)}"
        )
    if len(wanted) == 1:
        raise WorkflowError(
            "config comparison.conditions: name at least two conditions (or none)"
        )
    return wanted


COMPARED_CONDITIONS = comparison_conditions()
COMPARABLE = (
    ANALYSED[~VALIDATION_SWEEP]
    if config["comparison"]["conditions"] == "auto"
    else ANALYSED
)
COMPARED = [
    t for t in COMPARABLE.index if COMPARABLE.loc[t, "condition"] in COMPARED_CONDITIONS
]
CONDITION_TABLES = [
    "condition_summary.csv",
    "condition_summary.tex",
    "condition_pairs.csv",
]
CONDITION_FIGURES = [
    "condition_bars_displacement",
    "condition_bars_stress",
    "condition_maps_displacement",
    "condition_maps_stress",
]
FIGURES = [
    "agreement_displacement_scf",
    "agreement_stress_scf",
    "agreement_displacement_no_scf",
    "agreement_stress_no_scf",
    "heatmaps",
    "bulk_control_displacement",
    "bulk_control_stress",
    "bulk_stress_histogram",
    "pulling_maps_displacement",
    "pulling_maps_stress",
    "regional_bars_displacement",
    "regional_bars_stress",
    "scf_stress_maps",
]

ALL_OUTPUTS = [
    *expand(results_path("trials/{trial}/summary.csv"), trial=ANALYSED.index),
    *expand(results_path("trials/{trial}/metrics.csv"), trial=ANALYSED.index),
    *([results_path("study_summary.csv")] if len(ANALYSED) else []),
    *expand(results_path("synthetic/{trial}/gt.h5"), trial=SYNTHETIC.index),
    *expand(results_path("synthetic/{trial}/preview_views.png"), trial=SYNTHETIC.index),
    *expand(
        results_path("synthetic/{trial}/preview_deformation.png"), trial=SYNTHETIC.index
    ),
    *expand(results_path("validation/{trial}.csv"), trial=VALIDATED.index),
    *expand(
        results_path("trials/{trial}/curation_suggested.yaml"), trial=ANALYSED.index
    ),
    *expand(results_path("trials/{trial}/paraview"), trial=ANALYSED.index),
    *expand(results_path("trials/{trial}/clusters_t0.ply"), trial=ANALYSED.index),
    *([results_path("tables/auto_curation.csv")] if len(VALIDATED) else []),
    *(
        expand(results_path("tables/{stem}.csv"), stem=VALIDATION_TABLES)
        if HAS_PULL_VALIDATION
        else []
    ),
    *(
        expand(results_path("figures/{name}.png"), name=FIGURES)
        if HAS_VALIDATION_FIGURES
        else []
    ),
    *(expand(results_path("tables/{name}"), name=CONDITION_TABLES) if COMPARED else []),
    *(
        expand(results_path("figures/{name}.png"), name=CONDITION_FIGURES)
        if COMPARED
        else []
    ),
    *expand(
        results_path("videos/{trial}_{kind}.mp4"),
        trial=ANALYSED.index,
        kind=["displacement", "stress"],
    ),
    *expand(
        results_path("sessions/{session}/calibration.h5"), session=CALIBRATED_SESSIONS
    ),
    *expand(results_path("trials/{trial}/views.h5"), trial=FRONT.index),
    *expand(
        results_path("trials/{trial}/reconstruction/preview.png"),
        trial=RECONSTRUCTED.index,
    ),
    *expand(results_path("validation/{trial}_front.csv"), trial=FRONT_SYNTHETIC.index),
]


def trial_session(wildcards):
    return sheet_value(TRIALS, wildcards.trial, "session")


def recording_input(wildcards):
    if TRIALS.loc[wildcards.trial, "source_format"] == "synthetic":
        return f"{RESULTS}/synthetic/{wildcards.trial}/recording"
    return in_study(TRIALS.loc[wildcards.trial, "source"])


def ingest_options(wildcards):
    """ingest_recording keywords: config section plus the trial's trim times."""
    options = dict(config["ingest"])
    trial = wildcards.trial
    start, end = sheet_value(TRIALS, trial, "start_s"), sheet_value(
        TRIALS, trial, "end_s"
    )
    if TRIALS.loc[trial, "source_format"] == "synthetic" and start is None:
        # The generated lead-in (light off, then on) precedes ground-truth frame 0.
        fps = optional_number(TRIALS.loc[trial, "fps"]) or 20.0
        start = config["synthetic"]["lead_in_frames"] / fps
    options.update(start_s=float(start or 0.0), end_s=optional_number(end))
    fps = sheet_value(TRIALS, trial, "fps")
    if TRIALS.loc[trial, "source_format"] == "recording" and fps is not None:
        # The sheet's rate: what image folders need, and it overrides a video header.
        options["fps"] = float(fps)
    return options


def in_study(path):
    """A sheet path with ``{results}`` standing for the study's results folder."""
    return path.replace("{results}", RESULTS)


def session_calibration_input(wildcards):
    return in_study(SESSIONS.loc[wildcards.session, "calibration"])


def parse_order_overrides(text, session):
    """'cam3=rot180 cam8=flip_lr' -> {'cam3': 'rot180', 'cam8': 'flip_lr'}."""
    overrides = {}
    for item in (text or "").replace(",", " ").split():
        camera, sep, order = item.partition("=")
        if not sep or not camera or not order:
            raise WorkflowError(
                f"{config['sessions']}: session {session}: order_overrides entry {item!r} "
                f"is not CAMERA=ORDER"
            )
        overrides[camera] = order
    return overrides


def calibration_options(wildcards):
    session = wildcards.session
    options = dict(
        config["calibration"],
        marker=sheet_value(SESSIONS, session, "marker"),
        order_overrides=parse_order_overrides(
            sheet_value(SESSIONS, session, "order_overrides"), session
        ),
    )
    accept = sheet_value(SESSIONS, session, "accept_implausible")
    if accept is not None:
        options["accept_implausible"] = accept == "yes"
    return options


def trial_calibration(wildcards):
    return f"{RESULTS}/sessions/{trial_session(wildcards)}/calibration.h5"


def prompts_input(wildcards):
    value = sheet_value(TRIALS, wildcards.trial, "prompts")
    return [] if value is None else [value]


def segmentation_options(wildcards):
    """segment_frames keywords: backend (sheet or config) and its parameters."""
    section = config["segmentation"]
    trial = wildcards.trial
    backend = sheet_value(TRIALS, trial, "segmentation") or section["backend"]
    options = dict(backend=backend, flicker_threshold=section["flicker_threshold"])
    if backend == "sam2":
        return dict(options, **section["sam2"])
    preset = section["threshold_preset"]
    if preset == "auto":
        # Synthetic trials: the preset follows the rendered variant.
        benchtop = (
            TRIALS.loc[trial, "source_format"] == "synthetic"
            and synthetic_variant(wildcards) == "benchtop"
        )
        preset = "uv-benchtop" if benchtop else "black-background"
    return dict(
        options, threshold_preset=preset, threshold=dict(section["threshold"] or {})
    )


def synthetic_variant(wildcards):
    """The rendered variant of a synthetic trial (config "auto": the condition's default)."""
    from vessel4d.synthetic.deform import default_variant

    variant = config["synthetic"]["variant"]
    return (
        default_variant(TRIALS.loc[wildcards.trial, "condition"])
        if variant == "auto"
        else variant
    )


def views_options(wildcards):
    return dict(config["views"])


def reconstruction_options(wildcards):
    """reconstruct_trial keywords: preset and overrides (config section)."""
    section = config["reconstruction"]
    return dict(preset=section["preset"], overrides=dict(section["overrides"] or {}))


def reconstruction_threads():
    """Threads of one reconstruction job: the preset's torch thread count (None: 1)."""
    from vessel4d.reconstruct.config import preset_config

    section = config["reconstruction"]
    return preset_config(section["preset"], section["overrides"] or {}).threads or 1
