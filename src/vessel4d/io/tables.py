"""Small tabular outputs (CSV), written atomically with deterministic bytes.

The CSV tables of every stage go through here, with the same conventions as the HDF5
artifacts (:mod:`vessel4d.io.artifact`): written to a temporary file beside the target
and renamed, so a failed stage leaves no partial file; LF line endings and a fixed
float format, so the same inputs give byte-identical files.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Sequence

import pandas as pd

from vessel4d.io.artifact import atomic_path


def write_table(table: pd.DataFrame, path: str | os.PathLike, *,
                float_format: str = "%.9g") -> None:
    """Write ``table`` (no index) as CSV atomically.

    Parameters
    ----------
    table : DataFrame
    path : path-like
    float_format : str, optional
        printf format of float cells (the default keeps 9 significant digits).
    """
    with atomic_path(path) as tmp:
        table.to_csv(tmp, index=False, float_format=float_format, lineterminator="\n")


def write_rows(path: str | os.PathLike, header: Sequence[str],
               rows: Iterable[Sequence]) -> None:
    """Write ``header`` and already formatted ``rows`` as CSV atomically
    (:func:`csv.writer`, LF line endings)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(list(header))
            writer.writerows(rows)
