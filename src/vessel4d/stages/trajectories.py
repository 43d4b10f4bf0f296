"""Import stage: an external export of per-frame primitives -> ``trajectories.h5``."""

from __future__ import annotations

from vessel4d.io import write_artifact
from vessel4d.io.importers import export_record_path, load_trajectories
from vessel4d.stages.common import PathLike, log


def import_trajectories(
    source: PathLike,
    out: PathLike,
    *,
    source_format: str,
    mm_per_unit: float | None = None,
    fps: float | None = None,
    export_record: PathLike | None = None,
) -> None:
    """Import a reconstruction export into a ``trajectories`` artifact.

    Parameters
    ----------
    source : path-like
        File or folder, as ``source_format`` requires.
    out : path-like
        Destination ``trajectories.h5``.
    source_format : {"trajectories-h5", "ply-4dgs", "npy-xyzrgb"}
    mm_per_unit : float, optional
        World units -> mm (default 1, or the export record's).
    fps : float, optional
        Frame rate (Hz); required by the formats that carry no frame times.
    export_record : path-like, optional
        ``ply-4dgs``: the ``vessel4d_export.yaml`` of the ``export-dnerf`` folder the
        model was trained on; gives the frame times and the scale.
    """
    data = load_trajectories(source, source_format, mm_per_unit=mm_per_unit, fps=fps,
                             export_record=export_record)
    n_frames, n_points, _ = data["positions"].shape
    log.info("imported %s (%s): %d frames x %d primitives", source, source_format,
             n_frames, n_points)
    write_artifact(
        out, "trajectories", data,
        params={"source_format": source_format, "mm_per_unit": mm_per_unit, "fps": fps},
        inputs={"source": source} | ({} if export_record is None else
                                     {"export_record": export_record_path(export_record)}),
        attrs={"source_format": source_format},
    )
