"""Edge-stretch noise stage: ``tables/stretch_noise.csv`` from the tracks and ground
truths of the seed sweep (config ``validation.seeds``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from vessel4d.errors import InputError
from vessel4d.stages.common import PathLike, log, write_csv


def stretch_noise_table(tracks: Sequence[PathLike], gts: Sequence[PathLike],
                        trials: Sequence[str], seeds: Mapping[str, int], out_csv: PathLike, *,
                        coherence: Mapping | None = None, stress: Mapping | None = None,
                        iterations: Sequence[int] = (0, 1, 3, 10, 30)) -> None:
    """``tables/stretch_noise.csv``: the edge-stretch error of each trial's raw and
    SCF-filtered tracks against its true motion
    (:func:`vessel4d.validation.stretch_noise.stretch_noise`), one row per trial and SCF
    iteration count, with the trial's condition (Table 1's label from the ground truth's
    condition and magnitude: ``Bulk``, ``3 mm``) and reconstruction seed.

    ``tracks``, ``gts`` and ``trials`` are parallel (a seed run's ground truth is its base
    trial's); ``coherence`` and ``stress`` are the study's config sections.
    """
    from vessel4d.graph.coherence import CoherenceSettings
    from vessel4d.tables import condition_label
    from vessel4d.io import open_artifact
    from vessel4d.metrics import StressSettings
    from vessel4d.validation.stretch_noise import stretch_noise
    from vessel4d.validation.trial import true_trajectories

    scf = CoherenceSettings(**(coherence or {}))
    material = StressSettings(**(stress or {}))
    parts = []
    for trial, tracks_h5, gt_h5 in zip(trials, tracks, gts, strict=True):
        with open_artifact(tracks_h5, "tracks") as track:
            vertices, edges, present = (track[k][()] for k in ("raw/vertices", "edges",
                                                               "present"))
        with open_artifact(gt_h5, "synthetic-gt") as truth:
            surface = truth["surface/points"][()]
            condition, magnitude = str(truth.attrs["condition"]), float(truth.attrs["magnitude_mm"])
        label = condition_label(condition, magnitude)
        moved = true_trajectories(vertices[0], condition, magnitude, surface)
        if moved is None:
            raise InputError(f"{gt_h5}: the known motion of condition {condition!r} "
                             f"({magnitude:g} mm) does not reproduce its surface samples: "
                             "the true stretch of the graph's edges is unknown")
        try:
            table = stretch_noise(vertices, edges, moved, present=present,
                                  iterations=iterations, coherence=scf, stress=material)
        except ValueError as exc:
            raise InputError(f"{tracks_h5} against {gt_h5}: {exc}") from exc
        table.insert(0, "seed", int(seeds[trial]))
        table.insert(0, "condition", label)
        table.insert(0, "trial", trial)
        parts.append(table)
    result = pd.concat(parts, ignore_index=True)
    log.info("stretch noise of %d trials at SCF iterations %s", len(parts), list(iterations))
    write_csv(result, out_csv)
