"""On-disk formats: HDF5 artifacts, importers, ROI and curation files.

This package is the only place in vessel4d that touches h5py or parses files.
"""

from vessel4d.io.artifact import (
    Artifact,
    ArtifactWriter,
    atomic_path,
    open_artifact,
    read_artifact,
    sha256_path,
    write_artifact,
)
from vessel4d.io.formats import FORMATS, get_format

__all__ = [
    "Artifact",
    "ArtifactWriter",
    "FORMATS",
    "atomic_path",
    "get_format",
    "open_artifact",
    "read_artifact",
    "sha256_path",
    "write_artifact",
]
