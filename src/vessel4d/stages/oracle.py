"""The oracle source: primitives sampled on a synthetic trial's ground truth (a diagnostic,
not a reconstruction) -> ``trajectories.h5``."""

from __future__ import annotations

from vessel4d.errors import InputError
from vessel4d.io import read_artifact, write_artifact
from vessel4d.stages.common import PathLike, log


def oracle_source(gt_path: PathLike, out: PathLike, *, n_primitives: int = 60_000,
                  noise_mm: float = 0.01, seed: int = 0) -> None:
    """Write the ``oracle`` diagnostic source of a synthetic trial as ``trajectories.h5``.

    Primitives sampled on the ground-truth surface follow the true motion (plus
    ``noise_mm``): a diagnostic of the analysis' own error, never a reconstruction.
    """
    from vessel4d.synthetic.oracle import oracle_trajectories

    gt = read_artifact(gt_path, "synthetic-gt")
    bead_radius = gt.params.get("bead_radius_mm")
    if bead_radius is None:
        raise InputError(f"{gt_path}: params hold no bead_radius_mm (not written by synthesize?)")
    data = oracle_trajectories(
        gt["mesh/vertices"], gt["mesh/faces"], gt["beads/positions"][0], gt["beads/colors"],
        gt["time_s"], bead_radius_mm=bead_radius, n_primitives=n_primitives,
        noise_mm=noise_mm, seed=seed)
    log.info("oracle (diagnostic) source from %s: %d primitives, noise %.3f mm", gt_path,
             n_primitives, noise_mm)
    write_artifact(out, "trajectories", data,
                   params={"source_format": "oracle", "n_primitives": n_primitives,
                           "noise_mm": noise_mm, "seed": seed},
                   inputs={"gt": gt_path}, attrs={"source_format": "oracle"})
