"""The bundled deforming-tube example (``results/examples/*.npy``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vessel4d.io import atomic_path
from vessel4d.stages.common import PathLike, log


def make_example(out: PathLike, *, condition: str = "pull", magnitude_mm: float = 2.0,
                 n_frames: int = 12, seed: int = 0) -> None:
    """Write the bundled deforming-tube example as a (T, N, 6) XYZRGB ``.npy`` file."""
    from vessel4d.examples import make_tube_example

    array = make_tube_example(condition=condition, magnitude_mm=magnitude_mm,
                              n_frames=n_frames, seed=seed)
    out = Path(out)
    with atomic_path(out) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, array, allow_pickle=False)
    log.info("wrote %s: %s example, %.1f mm, %s", out, condition, magnitude_mm, array.shape)
