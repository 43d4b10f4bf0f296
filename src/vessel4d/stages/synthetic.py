"""Synthetic phantom trials: renders, calibration stills, ROIs and ground truth."""

from __future__ import annotations

from vessel4d.errors import InputError
from vessel4d.stages.common import PathLike


def synthesize_trial(out_dir: PathLike, *, progress: bool = True, **options) -> None:
    """Generate a synthetic trial (recording, calibration stills, ROIs, ``gt.h5``).

    ``options`` are the fields of :class:`vessel4d.synthetic.generate.SynthesisConfig`
    (``condition``, ``magnitude_mm``, ``n_frames``, ``fps``, ``scale``, ``seed``, ...).
    """
    from vessel4d.synthetic.generate import SynthesisConfig, synthesize

    try:
        config = SynthesisConfig(**options).resolved()
    except (TypeError, ValueError) as exc:
        raise InputError(f"synthetic trial options: {exc}") from None
    synthesize(out_dir, config, progress=progress)
