"""Seed-spread stage: ``tables/seed_spread.csv`` and ``.tex`` from the validation rows of
a sweep run with several reconstruction seeds (config ``validation.seeds``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from vessel4d.errors import InputError
from vessel4d.io import atomic_path
from vessel4d.stages.common import PathLike, log, write_csv


def seed_spread_table(rows: Sequence[PathLike], roi_rows: Sequence[PathLike],
                      seeds: Mapping[str, int], out_csv: PathLike, out_tex: PathLike, *,
                      ddof: int = 0) -> None:
    """Mean, sample SD, min and max over the seeds of every Table 1 column and Table S3
    statistic (:func:`vessel4d.validation.spread.seed_spread`), as CSV and LaTeX.

    ``seeds`` maps every trial of ``rows`` to its reconstruction seed; ``ddof`` is the
    Bland-Altman SD's inside each seed's Table S3 (paper: 0).
    """
    from vessel4d import tables
    from vessel4d.validation.spread import SPREAD_COLUMNS, seed_spread

    trials = pd.concat([pd.read_csv(p) for p in rows], ignore_index=True)
    per_roi = pd.concat([pd.read_csv(p) for p in roi_rows], ignore_index=True)
    try:
        table = seed_spread(trials, per_roi, seeds, ddof=ddof)
    except ValueError as exc:
        raise InputError(f"seed spread of {len(trials)} validation rows: {exc}") from exc
    n = table["n_seeds"].max()
    log.info("seed spread over %d seeds (%s)", n, ", ".join(sorted(set(table["seeds"]))))
    write_csv(table, out_csv)
    sources = ", ".join(sorted(set(table["source"])))
    definitions = "; ".join(f"{c}: {d}" for c, d in SPREAD_COLUMNS.items())
    tex = tables.to_booktabs(
        table, caption=f"Mean and spread over {n} reconstruction seeds of Table 1 and "
                       f"Table S3; SYNTHETIC data, reconstruction source: {sources}. "
                       f"Columns: {definitions}", label="tab:seed_spread")
    with atomic_path(out_tex) as tmp:
        Path(tmp).write_text(tex, encoding="utf-8")
