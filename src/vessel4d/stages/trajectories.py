"""Import stage: an external export of per-frame primitives -> ``trajectories.h5``."""

from __future__ import annotations

from vessel4d.io import write_artifact
from vessel4d.io.importers import load_trajectories
from vessel4d.stages.common import PathLike, log


def import_trajectories(
    source: PathLike,
    out: PathLike,
    *,
    source_format: str,
    mm_per_unit: float = 1.0,
    fps: float | None = None,
) -> None:
    """Import a reconstruction export into a ``trajectories`` artifact.

    Parameters
    ----------
    source : path-like
        File or folder, as ``source_format`` requires.
    out : path-like
        Destination ``trajectories.h5``.
    source_format : {"trajectories-h5", "ply-4dgs", "npy-xyzrgb"}
    mm_per_unit : float
        World units -> mm.
    fps : float, optional
        Frame rate (Hz); required by the formats that carry no frame times.
    """
    data = load_trajectories(source, source_format, mm_per_unit=mm_per_unit, fps=fps)
    n_frames, n_points, _ = data["positions"].shape
    log.info("imported %s (%s): %d frames x %d primitives", source, source_format,
             n_frames, n_points)
    write_artifact(
        out, "trajectories", data,
        params={"source_format": source_format, "mm_per_unit": mm_per_unit, "fps": fps},
        inputs={"source": source},
        attrs={"source_format": source_format},
    )
