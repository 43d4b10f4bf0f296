# The study (vessel4d.study.Study: config, trial and session sheets, every per-trial answer)
# and one-line input functions over it. No stage logic.
import re
from pathlib import Path

from snakemake.exceptions import WorkflowError

from vessel4d.errors import InputError
from vessel4d.provenance import code_digest
from vessel4d.study import (
    CONDITION_FIGURES,
    CONDITION_TABLES,
    VALIDATION_FIGURES,
    VALIDATION_TABLES,
    Study,
)

try:
    # Sheet paths are relative to the working directory, as Snakemake resolves them.
    STUDY = Study(config, workdir=".")
except InputError as exc:
    raise WorkflowError(str(exc)) from None

# Every output of the study lives under this folder (config ``results``): studies of other
# parameters but the same trial names (config/oracle.yaml, config/quick.yaml, ...) each
# have their own, so running one never invalidates another's outputs. The generated tube
# examples are the exception: named by their parameters, they are shared under
# results/examples.
RESULTS = STUDY.results
SYNTHETIC = STUDY.synthetic
ORACLE = STUDY.oracle
IMPORTED = STUDY.imported
FRONT = STUDY.front
FRONT_SYNTHETIC = STUDY.front_synthetic
RECONSTRUCTED = STUDY.reconstructed
ANALYSED = STUDY.analysed
VALIDATED = STUDY.validated
TABLED = STUDY.tabled
SEED_SWEEP = STUDY.seed_sweep
FIGURE_PULLS = STUDY.figure_sweep[0]
FIGURE_TRIALS = STUDY.figure_trials
COMPARED_CONDITIONS = STUDY.compared_conditions
COMPARED = STUDY.compared
ALL_OUTPUTS = STUDY.all_outputs()


def script_code(script):
    """Digest of a rule's script and the vessel4d modules it can import (a ``code`` param:
    Snakemake's own code trigger sees the script only; vessel4d.provenance)."""
    return code_digest(Path(workflow.basedir) / "workflow" / "scripts" / f"{script}.py")


def results_path(path):
    """``path`` inside the study's results folder."""
    return STUDY.path(path)


def names_regex(names):
    """Wildcard regex matching exactly ``names`` (none: never)."""
    return "|".join(re.escape(name) for name in names) or "(?!)"


# Names can neither leave the results folder (no slash, no leading dot) nor reach a shell: the
# schemas enforce the same pattern on the sheets.
wildcard_constraints:
    trial="[A-Za-z0-9][A-Za-z0-9_.-]*",
    session="[A-Za-z0-9][A-Za-z0-9_.-]*",


synthetic_source = STUDY.synthetic_source
synthetic_magnitude = STUDY.synthetic_magnitude
is_synthetic = STUDY.is_synthetic


def synthetic_options(wildcards):
    return STUDY.synthetic_options(wildcards.trial)


def rois_input(wildcards):
    return str(STUDY.rois_file(wildcards.trial))


def ground_truth(wildcards):
    return STUDY.ground_truth(wildcards.trial)


def validation_source(wildcards):
    return STUDY.validation_source(wildcards.trial)


def curation_input(wildcards):
    return STUDY.curation_input(wildcards.trial)


def suggestion_views(wildcards):
    return STUDY.suggestion_views(wildcards.trial)


def recording_input(wildcards):
    return STUDY.recording_input(wildcards.trial)


def ingest_options(wildcards):
    return STUDY.ingest_options(wildcards.trial)


def session_calibration_input(wildcards):
    return STUDY.session_stills(wildcards.session)


def calibration_options(wildcards):
    return STUDY.calibration_options(wildcards.session)


def trial_calibration(wildcards):
    return STUDY.trial_calibration(wildcards.trial)


def prompts_input(wildcards):
    return STUDY.prompts(wildcards.trial)


def segmentation_options(wildcards):
    return STUDY.segmentation_options(wildcards.trial)


def views_options(wildcards):
    return dict(STUDY.config["views"])


def reconstruction_options(wildcards):
    return STUDY.reconstruction_options(wildcards.trial)


def reconstruction_views(wildcards):
    return STUDY.reconstruction_views(wildcards.trial)


def reconstruction_threads():
    return STUDY.reconstruction_threads()


def import_options(wildcards):
    return STUDY.import_options(wildcards.trial)


def import_inputs(wildcards):
    return STUDY.import_inputs(wildcards.trial)
