"""Shared by the stage modules: path type, logger, table names, the t = 0 primitives."""

from __future__ import annotations

import logging
import os

import pandas as pd

from vessel4d.io.tables import write_table

log = logging.getLogger("vessel4d")

PathLike = str | os.PathLike

#: Name of the whole-vessel row in the metrics and summary tables.
WHOLE_VESSEL = "whole_vessel"
VARIANTS = ("raw", "scf")


def _primitives_at_t0(trajectories: PathLike) -> dict:
    """Frame 0 of a ``trajectories`` artifact, read without loading the other frames.

    Returns ``positions`` (N, 3) mm, ``colors`` (N, 3), and ``opacity`` (N,) and
    ``valid`` (N,) or None where the file has none.
    """
    from vessel4d.io import open_artifact

    with open_artifact(trajectories, "trajectories") as traj:
        opacity, valid = traj.get("opacity"), traj.get("valid")
        return {"positions": traj["positions"][0], "colors": traj["colors"][:],
                "opacity": None if opacity is None else opacity[:],
                "valid": None if valid is None else valid[0].astype(bool)}


def write_csv(table: pd.DataFrame, path: PathLike) -> None:
    """Write a stage table atomically, 9 significant digits (deterministic bytes)."""
    write_table(table, path, float_format="%.9g")
