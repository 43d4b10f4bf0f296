"""vessel4d: 4D reconstruction and analysis of benchtop thrombectomy experiments.

The analysis core (:mod:`vessel4d.graph`, :mod:`vessel4d.metrics`) works on arrays
only; every file is read and written through :mod:`vessel4d.io`.
"""

__version__ = "0.1.0"
