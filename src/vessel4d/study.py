"""Where a trial's files live in a workflow checkout (for the CLI's ``TRIAL`` commands).

The workflow's layout (``<results>/trials/<trial>/...``, the config's ``results``
folder) and the trial sheet named by the config's ``trials`` key decide the paths; the rules (``rules/common.smk``) use
the same two conventions for the user-edited files:

- curation: the sheet's ``curation`` cell, else ``resources/curation/<trial>.yaml``
  when that file exists;
- ROIs: the sheet's ``rois`` cell, else ``resources/rois/<trial>.yaml`` when that
  file exists, else (synthetic and oracle trials) the phantom's generated ROIs.

The editors (``vessel4d curate`` / ``vessel4d rois``) write only those user files,
never an artifact under ``results/``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import yaml

from vessel4d.errors import InputError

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


def _read_sheet(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise InputError(f"{path}: trial sheet not found (config key 'trials')")
    sheet = pd.read_csv(path, sep="\t", comment="#", dtype=str, keep_default_na=False)
    if "trial" not in sheet.columns:
        raise InputError(f"{path}: trial sheet has no 'trial' column")
    return sheet.set_index("trial", drop=False)


def trial_files(trial: str, *, workdir: str | os.PathLike = ".",
                configfile: str | os.PathLike = "config/config.yaml") -> TrialFiles:
    """Resolve a trial's paths from the workflow's config and trial sheet.

    Parameters
    ----------
    trial : str
        A row of the trial sheet.
    workdir : path-like, optional
        The workflow directory; relative paths in the config and sheet are resolved
        against it, as Snakemake does.
    configfile : path-like, optional
        The study config (relative to ``workdir``), whose ``trials`` key names the sheet.

    Raises
    ------
    InputError
        Missing config or sheet, or a trial the sheet does not list.
    """
    workdir = Path(workdir).resolve()
    config_path = workdir / configfile
    if not config_path.is_file():
        raise InputError(f"{config_path}: config file not found (pass --configfile)")
    # As Snakemake does: the workflow's own config/config.yaml, overridden by --configfile.
    config: dict = {}
    for path in dict.fromkeys([workdir / "config" / "config.yaml", config_path]):
        if path.is_file():
            with open(path, encoding="utf-8") as fh:
                loaded = yaml.safe_load(fh) or {}
            if not isinstance(loaded, dict):
                raise InputError(f"{path}: expected a YAML mapping of config keys")
            config.update(loaded)
    sheet_path = workdir / str(config.get("trials", "config/trials.tsv"))
    sheet = _read_sheet(sheet_path)
    if trial not in sheet.index:
        raise InputError(f"{sheet_path}: no trial {trial!r}; trials: {', '.join(sheet.index)}")
    row = sheet.loc[trial]
    curation = row.get("curation", "") or default_curation_path(trial)
    synthetic = None
    if row.get("source_format") in ("synthetic", "oracle"):
        synthetic = row["source"] if row["source_format"] == "oracle" else trial
    rois_cell = row.get("rois", "")
    results = str(config.get("results", "results"))
    rois = rois_file(trial, rois_cell, synthetic_source=synthetic, workdir=workdir,
                     results=results)
    rois_target = Path(rois_cell) if rois_cell else default_rois_path(trial)
    return TrialFiles(trial=trial, workdir=workdir,
                      trial_dir=workdir / results / "trials" / trial,
                      curation=workdir / curation, rois=workdir / rois,
                      rois_target=workdir / rois_target)
