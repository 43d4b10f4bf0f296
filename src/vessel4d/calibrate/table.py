"""Calibration tables: the per-camera CSV (``cameras.csv``) and its Markdown form.

Kept apart from the figures (:mod:`vessel4d.calibrate.report`) so that the calibrate
stage, which writes the CSV, imports no plotting code.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

__all__ = ["CSV_COLUMNS", "cameras_markdown", "write_report_csv"]

CSV_COLUMNS = ("camera", "rms_px", "center_x_mm", "center_y_mm", "center_z_mm",
               "distance_to_board_origin_mm", "corner_order", "order_source", "n_views",
               "detector", "marker", "marker_distance_squares", "first_square_seen",
               "problems")


def write_report_csv(path: str | os.PathLike, rows: Sequence[Mapping[str, object]]) -> None:
    """Per-camera calibration table (columns :data:`CSV_COLUMNS`), written atomically.

    Parameters
    ----------
    path : path-like
    rows : sequence of mapping
        One mapping per camera with the keys of :data:`CSV_COLUMNS`; floats are
        written with 6 decimals so the file is deterministic.
    """
    from vessel4d.io.tables import write_rows

    write_rows(path, CSV_COLUMNS, ([f"{row[k]:.6f}" if isinstance(row[k], float) else row[k]
                                    for k in CSV_COLUMNS] for row in rows))


def cameras_markdown(rows: Sequence[Mapping[str, object]]) -> str:
    """The per-camera rows as a Markdown table (for the documentation).

    Parameters
    ----------
    rows : sequence of mapping
        As for :func:`write_report_csv`.

    Returns
    -------
    str
        Header, separator and one line per camera, newline-terminated.
    """
    header = ("| camera | detector | mark (squares from its corner) | order (source) | "
              "first square seen | RMS (px) | centre x, y, z (mm) | distance (mm) |")
    lines = [header, "|" + "---|" * 8]
    for r in rows:
        mark = r["marker"] if r["marker"] != "found" else \
            f"found ({float(r['marker_distance_squares']):.2f})"
        lines.append(
            f"| {r['camera']} | {r['detector']} | {mark} | {r['corner_order']} "
            f"({r['order_source']}) | {r['first_square_seen']} | {float(r['rms_px']):.3f} | "
            f"{float(r['center_x_mm']):.1f}, {float(r['center_y_mm']):.1f}, "
            f"{float(r['center_z_mm']):.1f} | {float(r['distance_to_board_origin_mm']):.1f} |")
    return "\n".join(lines) + "\n"
