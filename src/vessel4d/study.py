"""The study: config, trial sheet and session sheet, read and validated once, and every
per-trial question the workflow's rules, the CLI and the editors ask (:class:`Study`).

``rules/common.smk`` builds one :class:`Study` from Snakemake's ``config`` and keeps only
one-line input functions over it; ``vessel4d export-vtk`` and the editors build the same
study from the config files (:meth:`Study.from_files`), merged as Snakemake merges them.

The workflow's layout is ``<results>/trials/<trial>/...`` (``results``: the config's
results folder) and the user-edited files are found by two conventions:

- curation: the sheet's ``curation`` cell, else ``resources/curation/<trial>.yaml``
  when that file exists;
- ROIs: the sheet's ``rois`` cell, else ``resources/rois/<trial>.yaml`` when that
  file exists, else (synthetic and oracle trials) the phantom's generated ROIs.

The editors (``vessel4d curate`` / ``vessel4d rois``) write only those user files,
never an artifact under ``results/``.

Seed runs: a reconstruction is a chaotic optimisation, so one run is one sample of it.
The sheet's optional ``seed`` column sets a reconstructed trial's seed; with config
``validation.seeds: [s0, s1, ...]`` every reconstructed synthetic trial (the validation
sweep's bulk and pulls, the benchtop-like trials) runs with ``s0`` under its own name and once more per further seed
as the derived trial ``<trial>_seed<s>``, which reconstructs the same views (nothing is
rendered, ingested or segmented again) and is analysed and validated like its base.
The validation tables keep the base trials (one sample per condition, as the paper);
``tables/seed_spread.csv`` gives each metric's mean and spread over the seeds.
"""

from __future__ import annotations

import copy
import difflib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pandas as pd
import yaml

from vessel4d.errors import InputError

#: The workflow's own config, always loaded first (Snakefile ``configfile:``).
DEFAULT_CONFIG = "config/config.yaml"
#: JSON schemas of the config and the sheets (package data).
SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"

TRIAL_COLUMNS = ["trial", "condition", "source", "source_format", "mm_per_unit", "fps",
                 "rois", "curation"]
SESSION_COLUMNS = ["session", "calibration"]
NUMERIC_COLUMNS = ("mm_per_unit", "fps", "magnitude_mm", "start_s", "end_s", "seed")
IMPORTED_FORMATS = ("trajectories-h5", "ply-4dgs", "npy-xyzrgb")
#: Frame rate of a synthetic trial whose sheet row leaves fps empty (Hz).
DEFAULT_SYNTHETIC_FPS = 20.0

VALIDATION_TABLES = ["synthetic_validation", "synthetic_validation_supp",
                     "regional_summary", "scf_ablation"]
VALIDATION_FIGURES = [
    "agreement_displacement_scf", "agreement_stress_scf", "agreement_displacement_no_scf",
    "agreement_stress_no_scf", "agreement_strain_scf", "agreement_strain_no_scf", "heatmaps", "bulk_control_displacement",
    "bulk_control_stress", "bulk_stress_histogram", "pulling_maps_displacement",
    "pulling_maps_stress", "regional_bars_displacement", "regional_bars_stress",
    "scf_stress_maps", "gt_regional_response",
]
CONDITION_TABLES = ["condition_summary.csv", "condition_summary.tex", "condition_pairs.csv"]
CONDITION_FIGURES = ["condition_bars_displacement", "condition_bars_stress",
                     "condition_bars_strain", "condition_maps_displacement",
                     "condition_maps_stress", "condition_timeseries_displacement",
                     "condition_timeseries_stress", "condition_timeseries_strain"]

CURATION_DIR = Path("resources/curation")
ROIS_DIR = Path("resources/rois")


def default_curation_path(trial: str) -> Path:
    """``resources/curation/<trial>.yaml`` (relative to the workflow directory)."""
    return CURATION_DIR / f"{trial}.yaml"


def default_rois_path(trial: str) -> Path:
    """``resources/rois/<trial>.yaml`` (relative to the workflow directory)."""
    return ROIS_DIR / f"{trial}.yaml"


def rois_file(trial: str, cell: str | None, *, synthetic_source: str | None = None,
              workdir: str | os.PathLike = ".", results: str | os.PathLike = "results") -> Path:
    """The ROI file the workflow reads for a trial (relative to ``workdir``).

    Parameters
    ----------
    trial : str
    cell : str or None
        The sheet's ``rois`` cell (empty or None: not given).
    synthetic_source : str, optional
        For synthetic and oracle trials, the synthetic trial whose generated
        ``rois.yaml`` is the fallback; None for every other trial.
    workdir : path-like, optional
        Where ``resources/`` is looked for.
    results : path-like, optional
        The study's results folder (config key ``results``), relative to ``workdir``.
    """
    if cell:
        return Path(cell)
    edited = default_rois_path(trial)
    if synthetic_source is None or (Path(workdir) / edited).is_file():
        return edited
    return Path(results) / "synthetic" / synthetic_source / "rois.yaml"


def user_curation_file(trial: str, cell: str | None, *,
                       workdir: str | os.PathLike = ".") -> Path | None:
    """The user's curation file the workflow reads: the sheet's cell, else
    ``resources/curation/<trial>.yaml`` when it exists, else None."""
    if cell:
        return Path(cell)
    edited = default_curation_path(trial)
    return edited if (Path(workdir) / edited).is_file() else None


@dataclass(frozen=True)
class TrialFiles:
    """Paths of one trial in a workflow checkout (all absolute).

    Attributes
    ----------
    trial : str
    workdir : Path
        The workflow directory (where ``snakemake`` runs).
    trial_dir : Path
        ``results/trials/<trial>``.
    curation : Path
        The curation file the workflow reads for this trial (it may not exist yet);
        the curation editor saves here.
    rois : Path
        The ROI file the workflow reads now (may be generated, under ``results/``).
    rois_target : Path
        Where the ROI editor saves: the sheet's file, else ``resources/rois/<trial>.yaml``.
    """

    trial: str
    workdir: Path
    trial_dir: Path
    curation: Path
    rois: Path
    rois_target: Path

    def artifact(self, name: str) -> Path:
        """``results/trials/<trial>/<name>``."""
        return self.trial_dir / name




# ------------------------------------------------------------------------ config

def merge_config(base: Mapping, override: Mapping) -> dict:
    """``override`` merged into ``base`` section by section, as Snakemake merges
    ``--configfile`` files over the workflow's ``configfile:``."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge_config(merged[key], value)
        else:
            merged[key] = value
    return merged


def _validator(schema: Mapping, *, set_defaults: bool):
    import jsonschema

    base = jsonschema.Draft202012Validator
    if not set_defaults:
        return base(schema)
    # Fill a property's schema default where the config leaves it out, as Snakemake's
    # validate(..., set_default=True) does.
    properties = base.VALIDATORS["properties"]

    def properties_with_defaults(validator, props, instance, schema):
        if isinstance(instance, dict):
            for key, sub in props.items():
                if isinstance(sub, dict) and "default" in sub:
                    instance.setdefault(key, copy.deepcopy(sub["default"]))
        yield from properties(validator, props, instance, schema)

    return jsonschema.validators.extend(base, {"properties": properties_with_defaults})(schema)


@lru_cache(maxsize=None)
def _schema(name: str) -> dict:
    # Read once per process; the validators never modify a schema.
    with open(SCHEMA_DIR / name, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def _where(error) -> str:
    return ".".join(str(p) for p in error.absolute_path) or "(top level)"


def validate_config(config: Mapping) -> dict:
    """A copy of ``config`` checked against ``vessel4d/schemas/config.schema.yaml``, with
    the schema's defaults filled in.

    Raises
    ------
    InputError
        Naming the config key and what was expected.
    """
    from vessel4d.settings import CONFIG_SECTIONS, config_defaults, section_class

    config = copy.deepcopy(dict(config))
    for section in CONFIG_SECTIONS:
        # One source for these defaults: the stage's settings dataclass.
        values = config.setdefault(section, {})
        if isinstance(values, dict):
            for key, value in config_defaults(section_class(section)).items():
                values.setdefault(key, value)
    validator = _validator(_schema("config.schema.yaml"), set_defaults=True)
    errors = sorted(validator.iter_errors(config), key=lambda e: list(e.absolute_path))
    if errors:
        lines = [f"config {_where(e)}: {e.message}" for e in errors[:10]]
        raise InputError("invalid config:\n  " + "\n  ".join(lines))
    return config


def load_config(configfiles: Sequence[str | os.PathLike] = (), *,
                workdir: str | os.PathLike = ".") -> dict:
    """The study config as Snakemake hands it to the workflow: ``config/config.yaml`` with
    each of ``configfiles`` (relative to ``workdir``) merged over it. :class:`Study`
    validates it and fills in the defaults (:func:`validate_config`)."""
    workdir = Path(workdir)
    config: dict = {}
    for name in dict.fromkeys([DEFAULT_CONFIG, *map(str, configfiles)]):
        path = workdir / name
        if not path.is_file():
            raise InputError(f"{path}: config file not found (pass --configfile)")
        with open(path, encoding="utf-8") as fh:
            loaded = yaml.safe_load(fh) or {}
        if not isinstance(loaded, dict):
            raise InputError(f"{path}: expected a YAML mapping of config keys")
        config = merge_config(config, loaded)
    return config


# ------------------------------------------------------------------------ sheets

def _number_or_text(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return value


def _data_lines(path: Path) -> list[int]:
    """1-based file line of each data row of a sheet (after the header), as pandas reads
    it (comment-only and blank lines skipped)."""
    numbers = [k for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(),
                                          start=1)
               if line.strip() and not line.lstrip().startswith("#")]
    return numbers[1:]


def read_sheet(path: str | os.PathLike, *, kind: str, key: str, columns: Sequence[str],
               schema: Mapping, config_key: str) -> pd.DataFrame:
    """A tab-separated sheet, checked row by row against ``schema``.

    Empty cells are None; numeric columns are numbers. The result is indexed by
    ``key`` (kept as a column too).

    Raises
    ------
    InputError
        Naming the sheet, the line and the column: a missing file or column, an unknown
        column (with the nearest known one), a cell with a line break or control
        character, a cell the schema rejects, a repeated name.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {kind} sheet not found (config key '{config_key}')")
    sheet = pd.read_csv(path, sep="\t", comment="#", dtype=str, keep_default_na=False)
    missing = [c for c in columns if c not in sheet.columns]
    if missing:
        raise InputError(f"{path}: {kind} sheet is missing column(s) {', '.join(missing)}; "
                         f"expected columns: {', '.join(columns)}")
    known = list(schema.get("properties", {}))
    unknown = [c for c in sheet.columns if c not in known]
    if unknown:
        # A typo (`segmentaton`, `replicat`) would otherwise be ignored silently.
        hints = []
        for column in unknown:
            close = difflib.get_close_matches(str(column), known, n=1, cutoff=0.6)
            hints.append(f"{column!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise InputError(f"{path}: {kind} sheet has unknown column(s) {', '.join(hints)}; "
                         f"known columns: {', '.join(known)}")
    lines = _data_lines(path)
    for column in sheet.columns:
        bad = sheet[column].str.contains(r"[\r\n\t\x00-\x08\x0b\x0c\x0e-\x1f]", regex=True)
        if bad.any():
            k = int(bad.to_numpy().argmax())
            raise InputError(f"{path}: line {lines[k]}, column {column}: the cell "
                             f"{sheet[column].iloc[k]!r} holds a line break or control "
                             f"character")
    sheet = sheet.replace("", None)
    for column in NUMERIC_COLUMNS:
        if column in sheet.columns:
            sheet[column] = sheet[column].map(_number_or_text, na_action="ignore")
    validator = _validator(schema, set_defaults=False)
    problems = []
    for number, row in enumerate(sheet.to_dict("records")):
        record = {k: v for k, v in row.items() if v is not None and not pd.isna(v)}
        for error in validator.iter_errors(record):
            field = _where(error) if error.absolute_path else "row"
            problems.append(f"line {lines[number]} ({key} {record.get(key, '?')}), {field}: "
                            f"{error.message}")
    if problems:
        raise InputError(f"{path}: invalid {kind} sheet:\n  " + "\n  ".join(problems[:10]))
    repeated = sheet[key][sheet[key].duplicated()].tolist()
    if repeated:
        raise InputError(f"{path}: {key} names must be unique; repeated: {repeated}")
    return sheet.set_index(key, drop=False)


def parse_order_overrides(text: str | None, *, where: str = "order_overrides"
                          ) -> dict[str, str]:
    """``'cam3=rot180 cam8=flip_lr'`` (or comma-separated) -> ``{'cam3': 'rot180', ...}``."""
    overrides = {}
    for item in (text or "").replace(",", " ").split():
        camera, sep, order = item.partition("=")
        if not sep or not camera or not order:
            raise InputError(f"{where}: entry {item!r} is not CAMERA=ORDER")
        overrides[camera] = order
    return overrides


# ------------------------------------------------------------------------- study

class Study:
    """A study: its config, trial sheet and session sheet, and every per-trial answer the
    workflow's rules (and the CLI and the editors) need.

    Parameters
    ----------
    config : mapping
        The merged study config (Snakemake's ``config``, or :func:`load_config`); it is
        validated here and the schema's defaults are filled in (``self.config``).
    workdir : path-like, optional
        The workflow directory: relative paths of the config and the sheets are
        resolved against it, as Snakemake does.

    Raises
    ------
    InputError
        An invalid config or sheet, an oracle trial without its synthetic trial, a
        session no sheet row defines, a comparison of absent conditions.
    """

    def __init__(self, config: Mapping, *, workdir: str | os.PathLike = "."):
        self.workdir = Path(workdir)
        self.config = validate_config(config)
        self.results = str(self.config["results"]).rstrip("/")
        self.trials_path = str(self.config["trials"])
        self.sessions_path = str(self.config["sessions"])
        self.trials = read_sheet(self.workdir / self.trials_path, kind="trial", key="trial",
                                 columns=TRIAL_COLUMNS, config_key="trials",
                                 schema=_schema("trials.schema.yaml"))
        self.sessions = read_sheet(self.workdir / self.sessions_path, kind="session",
                                   key="session", columns=SESSION_COLUMNS,
                                   config_key="sessions",
                                   schema=_schema("sessions.schema.yaml"))
        self.seed_runs = self._derive_seed_runs()
        self._classify()
        self._check_references()
        self.compared_conditions = self._comparison_conditions()

    @classmethod
    def from_files(cls, configfiles: Sequence[str | os.PathLike] = (), *,
                   workdir: str | os.PathLike = ".") -> "Study":
        """The study ``snakemake --configfile A B`` in ``workdir`` would run."""
        return cls(load_config(configfiles, workdir=workdir), workdir=workdir)

    # ------------------------------------------------------------ classification

    def _names(self, mask) -> list[str]:
        return list(self.trials.index[mask])

    def _derive_seed_runs(self) -> dict[str, str]:
        """Add the rows of config ``validation.seeds`` (``<trial>_seed<s>``) to the sheet;
        returns ``{seed run: its base trial}``."""
        seeds = self.config["validation"]["seeds"]
        if not seeds:
            return {}
        if len(set(seeds)) != len(seeds):
            raise InputError(f"config validation.seeds: repeated seeds in {seeds}")
        fmt = self.trials["source_format"]
        # Every reconstructed synthetic trial (bulk, pulls, benchtop-like): each has a
        # ground truth to judge its seeds against.
        bases = [t for t in self.trials.index
                 if fmt[t] == "synthetic" and self.cell(t, "session") is not None]
        if not bases:
            raise InputError(f"config validation.seeds: {self.trials_path} has no "
                             "reconstructed synthetic trial (a synthetic row with a session) "
                             "to run with several seeds")
        rows, runs = [], {}
        for base in bases:
            own = self.cell(base, "seed")
            if own is not None and int(own) != seeds[0]:
                raise InputError(f"{self.trials_path}: trial {base}: seed {int(own)} "
                                 f"differs from the first of config validation.seeds "
                                 f"{seeds}, which the sweep's own trials run with")
            self.trials.loc[base, "seed"] = seeds[0]
            for seed in seeds[1:]:
                name = f"{base}_seed{seed}"
                if name in self.trials.index:
                    raise InputError(f"{self.trials_path}: trial {name} is also the name "
                                     f"of a seed run that config validation.seeds derives "
                                     f"from {base}; rename it")
                row = self.trials.loc[base].copy()
                row["trial"], row["seed"] = name, seed
                rows.append(row.rename(name))
                runs[name] = base
        self.trials = pd.concat([self.trials, pd.DataFrame(rows)])
        return runs

    def _classify(self) -> None:
        fmt = self.trials["source_format"]
        has_session = self.trials.index.map(lambda t: self.cell(t, "session") is not None)
        runs = self.trials.index.isin(list(self.seed_runs))
        # Rendered, ingested, segmented and cropped: every synthetic row but the seed runs,
        # which reconstruct their base trial's views.
        self.synthetic = self._names((fmt == "synthetic") & ~runs)
        self.oracle = self._names(fmt == "oracle")
        self.imported = self._names(fmt.isin(IMPORTED_FORMATS))
        # Through ingest -> segment -> views -> reconstruct: recordings, and synthetic
        # trials that name a rig session.
        self.front = self._names(((fmt == "recording") | ((fmt == "synthetic") & has_session))
                                 & ~runs)
        self.front_synthetic = [t for t in self.front if t in self.synthetic]
        self.reconstructed = [*self.front, *self.seed_runs]
        analysed = set(self.imported) | set(self.oracle) | set(self.reconstructed)
        self.analysed = [t for t in self.trials.index if t in analysed]
        # Scored against a ground truth: oracle diagnostics and reconstructed synthetic trials.
        validated = set(self.oracle) | set(self.front_synthetic) | set(self.seed_runs)
        self.validated = [t for t in self.trials.index if t in validated]
        # The validation tables' trials: one sample per condition (the seed runs' spread
        # is tables/seed_spread.csv).
        self.tabled = [t for t in self.validated if t not in self.seed_runs]
        self.front_sessions = sorted({self.cell(t, "session") for t in self.front})
        self.calibrated_sessions = sorted(set(self.front_sessions)
                                          | set(self.config["calibrate_sessions"]))

    def _check_references(self) -> None:
        unknown = sorted({self.trials.loc[t, "source"] for t in self.oracle}
                         - set(self.synthetic))
        if unknown:
            raise InputError(f"{self.trials_path}: oracle trials must name a synthetic trial "
                             f"of the sheet in 'source'; unknown: {unknown}")
        unknown = sorted(set(self.front_sessions) - set(self.sessions.index))
        if unknown:
            raise InputError(f"{self.trials_path}: trials name session(s) {unknown} that are "
                             f"not in {self.sessions_path}")
        seeded = [t for t in self.trials.index
                  if self.cell(t, "seed") is not None and t not in self.reconstructed]
        if seeded:
            raise InputError(f"{self.trials_path}: trial(s) {seeded} have a seed, but only "
                             "reconstructed trials (recordings, synthetic trials with a "
                             "session) use one")
        timed_twice = [t for t in self.imported if self.cell(t, "export_record") is not None
                       and self.cell(t, "fps") is not None]
        if timed_twice:
            raise InputError(f"{self.trials_path}: trial(s) {timed_twice} have fps and an "
                             "export_record, which both give the frame times; leave fps "
                             "empty (the record holds the exported frames' times)")
        listed = sorted(set(self.config["calibrate_sessions"]) - set(self.sessions.index))
        if listed:
            raise InputError(f"config calibrate_sessions: session(s) {listed} are not in "
                             f"{self.sessions_path}")

    def cell(self, trial: str, column: str, *, sheet: str = "trials"):
        """A cell of a sheet, or None when the column is absent or the cell empty."""
        table = self.trials if sheet == "trials" else self.sessions
        if column not in table.columns:
            return None
        value = table.loc[trial, column]
        return None if value is None or pd.isna(value) else value

    def condition(self, trial: str) -> str:
        return self.trials.loc[trial, "condition"]

    def source_format(self, trial: str) -> str:
        return self.trials.loc[trial, "source_format"]

    # ----------------------------------------------------------------- paths

    def path(self, relative: str) -> str:
        """``relative`` inside the study's results folder (config ``results``)."""
        return f"{self.results}/{relative}"

    def in_study(self, path: str) -> str:
        """A sheet path with ``{results}`` standing for the study's results folder."""
        return path.replace("{results}", self.results)

    def synthetic_source(self, trial: str) -> str:
        """The synthetic trial whose ground truth ``trial`` (oracle or synthetic) is scored on."""
        if trial in self.seed_runs:
            return self.seed_runs[trial]
        row = self.trials.loc[trial]
        return row["source"] if row["source_format"] == "oracle" else trial

    def is_synthetic(self, trial: str) -> bool:
        """Whether a trial's data are synthetic (marked SYNTHETIC in its outputs)."""
        return self.source_format(trial) in ("synthetic", "oracle")

    def ground_truth(self, trial: str) -> str:
        return self.path(f"synthetic/{self.synthetic_source(trial)}/gt.h5")

    def rois_file(self, trial: str) -> Path:
        """The sheet's ROI file, else ``resources/rois/<trial>.yaml``, else (synthetic and
        oracle trials) the phantom's generated ROIs."""
        return rois_file(trial, self.cell(trial, "rois"),
                         synthetic_source=(self.synthetic_source(trial)
                                           if self.is_synthetic(trial) else None),
                         workdir=self.workdir, results=self.results)

    def curation_input(self, trial: str) -> list[str]:
        """The user's curation file; without one, the automatic suggestions where
        ``auto_curation.apply`` is set; else none."""
        edited = user_curation_file(trial, self.cell(trial, "curation"), workdir=self.workdir)
        if edited:
            return [str(edited)]
        if self.config["auto_curation"]["apply"]:
            return [self.path(f"trials/{trial}/curation_suggested.yaml")]
        return []

    def suggestion_views(self, trial: str) -> list[str]:
        """views.h5 of the trial (or of an oracle trial's source) for the silhouette test."""
        trial = self.views_trial(trial)
        return [self.path(f"trials/{trial}/views.h5")] if trial in self.front else []

    def views_trial(self, trial: str) -> str:
        """The front trial whose views ``trial`` is made from (seed runs and oracle trials:
        their base; else the trial itself)."""
        if trial in self.oracle:
            return self.trials.loc[trial, "source"]
        return self.seed_runs.get(trial, trial)

    def reconstruction_views(self, trial: str) -> str:
        """views.h5 a reconstructed trial (or seed run) is fitted to."""
        return self.path(f"trials/{self.views_trial(trial)}/views.h5")

    def source(self, trial: str) -> str:
        """The sheet's ``source`` path of a trial (``{results}`` resolved)."""
        return self.in_study(self.trials.loc[trial, "source"])

    def recording_input(self, trial: str) -> str:
        if self.source_format(trial) == "synthetic":
            return self.path(f"synthetic/{trial}/recording")
        return self.source(trial)

    def session(self, trial: str) -> str | None:
        return self.cell(trial, "session")

    def trial_calibration(self, trial: str) -> str:
        return self.path(f"sessions/{self.session(trial)}/calibration.h5")

    def session_stills(self, session: str) -> str:
        return self.in_study(self.sessions.loc[session, "calibration"])

    def prompts(self, trial: str) -> list[str]:
        value = self.cell(trial, "prompts")
        return [] if value is None else [value]

    # ----------------------------------------------------------- stage options

    def synthetic_variant(self, trial: str) -> str:
        """The rendered variant of a synthetic trial (config "auto": the condition's default)."""
        from vessel4d.synthetic.deform import default_variant

        variant = self.config["synthetic"]["variant"]
        return default_variant(self.condition(trial)) if variant == "auto" else variant

    def synthetic_fps(self, trial: str) -> float:
        fps = self.cell(trial, "fps")
        return float(fps) if fps is not None else DEFAULT_SYNTHETIC_FPS

    def synthetic_options(self, trial: str) -> dict:
        """SynthesisConfig fields of a synthetic trial: config section plus its sheet row."""
        options = dict(self.config["synthetic"])
        variant = options.pop("variant")
        magnitude = self.cell(trial, "magnitude_mm")
        return dict(options, condition=self.condition(trial),
                    magnitude_mm=None if magnitude is None else float(magnitude),
                    fps=self.synthetic_fps(trial),
                    variant=None if variant == "auto" else variant)

    def synthetic_magnitude(self, trial: str) -> float:
        value = self.cell(trial, "magnitude_mm")
        if value is None:
            from vessel4d.synthetic.deform import DEFAULT_MAGNITUDE_MM

            return DEFAULT_MAGNITUDE_MM[self.condition(trial)]
        return float(value)

    def ingest_options(self, trial: str) -> dict:
        """ingest_recording keywords: config section plus the trial's trim times."""
        options = dict(self.config["ingest"])
        start, end = self.cell(trial, "start_s"), self.cell(trial, "end_s")
        if self.source_format(trial) == "synthetic" and start is None:
            # The generated lead-in (light off, then on) precedes ground-truth frame 0.
            start = self.config["synthetic"]["lead_in_frames"] / self.synthetic_fps(trial)
        options.update(start_s=float(start or 0.0),
                       end_s=None if end is None else float(end))
        fps = self.cell(trial, "fps")
        if self.source_format(trial) == "recording" and fps is not None:
            # The sheet's rate: what image folders need, and it overrides a video header.
            options["fps"] = float(fps)
        return options

    def calibration_options(self, session: str) -> dict:
        """calibrate_folder keywords: config section plus the session's sheet row."""
        options = dict(
            self.config["calibration"],
            marker=self.cell(session, "marker", sheet="sessions"),
            order_overrides=parse_order_overrides(
                self.cell(session, "order_overrides", sheet="sessions"),
                where=f"{self.sessions_path}: session {session}: order_overrides"))
        accept = self.cell(session, "accept_implausible", sheet="sessions")
        if accept is not None:
            options["accept_implausible"] = accept == "yes"
        return options

    def segmentation_options(self, trial: str) -> dict:
        """segment_frames keywords: backend (sheet or config) and its parameters."""
        section = self.config["segmentation"]
        backend = self.cell(trial, "segmentation") or section["backend"]
        options = dict(backend=backend, flicker_threshold=section["flicker_threshold"])
        if backend == "sam2":
            return dict(options, **section["sam2"])
        preset = section["threshold_preset"]
        if preset == "auto":
            # Synthetic trials: the preset follows the rendered variant.
            benchtop = (self.source_format(trial) == "synthetic"
                        and self.synthetic_variant(trial) == "benchtop")
            preset = "uv-benchtop" if benchtop else "black-background"
        return dict(options, threshold_preset=preset,
                    threshold=dict(section["threshold"] or {}))

    def reconstruction_options(self, trial: str | None = None) -> dict:
        """reconstruct_trial keywords: preset and overrides (config section), and the
        trial's seed (sheet ``seed``, or a seed run's) over both."""
        section = self.config["reconstruction"]
        overrides = dict(section["overrides"] or {})
        seed = None if trial is None else self.cell(trial, "seed")
        if seed is not None:
            overrides["seed"] = int(seed)
        return dict(preset=section["preset"], overrides=overrides)

    def seed(self, trial: str) -> int:
        """The reconstruction seed of a reconstructed trial (sheet, seed run or preset)."""
        from vessel4d.reconstruct.config import preset_config

        options = self.reconstruction_options(trial)
        return preset_config(options["preset"], options["overrides"]).seed

    def reconstruction_threads(self) -> int:
        """Threads of one reconstruction job: the preset's torch thread count (None: 1)."""
        from vessel4d.reconstruct.config import preset_config

        section = self.config["reconstruction"]
        return preset_config(section["preset"], section["overrides"] or {}).threads or 1

    def import_options(self, trial: str) -> dict:
        fps, scale = self.cell(trial, "fps"), self.cell(trial, "mm_per_unit")
        return dict(source_format=self.source_format(trial),
                    mm_per_unit=None if scale is None else float(scale),
                    fps=None if fps is None else float(fps))

    def import_inputs(self, trial: str) -> dict[str, str]:
        """The files an import reads: ``source`` and, where the sheet names one, the
        ``export_record`` of the export-dnerf the model was trained on."""
        from vessel4d.io.importers import export_record_path

        inputs = {"source": self.source(trial)}
        record = self.cell(trial, "export_record")
        if record is not None:
            inputs["export_record"] = str(export_record_path(self.in_study(record),
                                                             root=self.workdir))
        return inputs

    def validation_source(self, trial: str) -> str:
        """The source label of a validation row: the oracle, or our 4DGS reconstruction."""
        return "oracle" if trial in self.oracle else "4dgs"

    # -------------------------------------------------------- validation sweep

    def validated_condition(self, trial: str) -> str:
        return self.condition(self.synthetic_source(trial))

    def sweep(self, trials: Sequence[str]) -> tuple[list[str], list[str]]:
        """(pull trials by magnitude, bulk trials) among validated ``trials``."""
        pulls = sorted((t for t in trials if self.validated_condition(t) == "pull"),
                       key=lambda t: self.synthetic_magnitude(self.synthetic_source(t)))
        return pulls, [t for t in trials if self.validated_condition(t) == "bulk"]

    @property
    def figure_sweep(self) -> tuple[list[str], list[str]]:
        """(pulls, bulk) the validation figures show: our 4DGS reconstructions where the
        study has a reconstructed bulk control and pull, else the oracle diagnostic."""
        reconstructed = self.sweep([t for t in self.validated if t in self.front_synthetic])
        return reconstructed if all(reconstructed) else self.sweep(self.oracle)

    @property
    def figure_trials(self) -> list[str]:
        pulls, bulk = self.figure_sweep
        return bulk[:1] + pulls

    @property
    def has_validation_figures(self) -> bool:
        return all(self.figure_sweep)

    @property
    def seed_sweep(self) -> list[str]:
        """The trials of the seed spread (config ``validation.seeds``): the reconstructed
        synthetic trials and their seed runs, sheet order; none without seed runs."""
        if not self.seed_runs:
            return []
        bases = set(self.seed_runs.values())
        return [t for t in self.validated if t in bases or t in self.seed_runs]

    @property
    def has_pull_validation(self) -> bool:
        """Whether the validation tables can be built (a validated pull trial)."""
        return any(self.validated_condition(t) == "pull" for t in self.validated)

    # ------------------------------------------------------------ comparison

    def _in_validation_sweep(self, trial: str) -> bool:
        return self.is_synthetic(trial) and self.condition(trial) in ("bulk", "pull")

    def _comparison_conditions(self) -> list[str]:
        wanted = self.config["comparison"]["conditions"]
        if wanted == "auto":
            wanted = list(dict.fromkeys(self.condition(t) for t in self.analysed
                                        if not self._in_validation_sweep(t)))
            return wanted if len(wanted) >= 2 else []
        wanted = list(wanted)
        present = {self.condition(t) for t in self.analysed}
        absent = [c for c in wanted if c not in present]
        if absent:
            raise InputError(f"config comparison.conditions: no analysed trial of "
                             f"{self.trials_path} has condition(s) {absent}; present: "
                             f"{sorted(present)}")
        if len(wanted) == 1:
            raise InputError("config comparison.conditions: name at least two conditions "
                             "(or none)")
        return wanted

    def replicates(self, trials: Sequence[str]) -> dict[str, str]:
        """``{trial: replicate label}`` of the ``trials`` whose sheet row has one."""
        labels = {t: self.cell(t, "replicate") for t in trials}
        return {t: label for t, label in labels.items() if label is not None}

    @property
    def compared(self) -> list[str]:
        """The analysed trials of the compared conditions (sheet order)."""
        auto = self.config["comparison"]["conditions"] == "auto"
        return [t for t in self.analysed
                if not (auto and self._in_validation_sweep(t))
                and self.condition(t) in self.compared_conditions]

    # --------------------------------------------------------------- outputs

    def all_outputs(self) -> list[str]:
        """Every file the study's default target builds."""
        p = self.path
        each = lambda pattern, names: [p(pattern.format(t)) for t in names]  # noqa: E731
        # Seed runs are samples for the seed spread: no videos or ParaView exports (their
        # targets still build on request).
        shown = [t for t in self.analysed if t not in self.seed_runs]
        outputs = [
            *each("trials/{}/summary.csv", self.analysed),
            *each("trials/{}/metrics.csv", self.analysed),
            *([p("study_summary.csv")] if self.analysed else []),
            *each("synthetic/{}/gt.h5", self.synthetic),
            *each("synthetic/{}/preview_views.png", self.synthetic),
            *each("synthetic/{}/preview_deformation.png", self.synthetic),
            *each("validation/{}.csv", self.validated),
            *each("trials/{}/curation_suggested.yaml", self.analysed),
            *each("trials/{}/paraview", shown),
            *each("trials/{}/clusters_t0.ply", shown),
            *each("trials/{}/roi_timeseries.png", shown),
            *each("trials/{}/roi_locations.png", shown),
            *([p("tables/auto_curation.csv")] if self.validated else []),
            *([p(f"tables/{s}.csv") for s in (*VALIDATION_TABLES, "columns")]
              if self.has_pull_validation else []),
            *([p(f"tables/seed_spread.{ext}") for ext in ("csv", "tex")]
              if self.seed_runs else []),
            *([p("tables/stretch_noise.csv")] if self.seed_runs else []),
            *([p(f"figures/{n}.png") for n in VALIDATION_FIGURES]
              if self.has_validation_figures else []),
            *([p(f"tables/{n}") for n in CONDITION_TABLES] if self.compared else []),
            *([p(f"figures/{n}.png") for n in CONDITION_FIGURES] if self.compared else []),
            *[p(f"videos/{t}_{kind}.mp4") for t in shown
              for kind in ("displacement", "stress")],
            *[p(f"sessions/{s}/{name}") for s in self.calibrated_sessions
              for name in ("calibration.h5", "corners.png", "rig.png")],
            *each("trials/{}/views.h5", self.front),
            # The front trials are never seed runs (those are reconstructed only).
            *each("videos/{}_views.mp4", self.front),
            *each("trials/{}/pipeline.png", self.front),
            *each("trials/{}/mask_coverage.png", self.front),
            *each("trials/{}/reconstruction/preview.png", self.reconstructed),
            *each("validation/{}_front.csv", self.front_synthetic),
        ]
        return outputs


def trial_files(trial: str, *, workdir: str | os.PathLike = ".",
                configfile: str | os.PathLike = DEFAULT_CONFIG) -> TrialFiles:
    """Resolve a trial's paths from the workflow's config and trial sheet.

    Parameters
    ----------
    trial : str
        A row of the trial sheet.
    workdir : path-like, optional
        The workflow directory; relative paths in the config and sheet are resolved
        against it, as Snakemake does.
    configfile : path-like, optional
        The study config (relative to ``workdir``), merged over ``config/config.yaml``.

    Raises
    ------
    InputError
        Missing or invalid config or sheets, or a trial the sheet does not list.
    """
    workdir = Path(workdir).resolve()
    study = Study.from_files([configfile], workdir=workdir)
    if trial not in study.trials.index:
        raise InputError(f"{workdir / study.trials_path}: no trial {trial!r}; trials: "
                         f"{', '.join(study.trials.index)}")
    curation = study.cell(trial, "curation") or default_curation_path(trial)
    rois_cell = study.cell(trial, "rois")
    rois_target = Path(rois_cell) if rois_cell else default_rois_path(trial)
    return TrialFiles(trial=trial, workdir=workdir,
                      trial_dir=workdir / study.results / "trials" / trial,
                      curation=workdir / curation, rois=workdir / study.rois_file(trial),
                      rois_target=workdir / rois_target)
