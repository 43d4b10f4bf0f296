"""One source for each stage's tuning parameters: settings dataclasses.

Every tunable stage has a frozen dataclass of its parameters with the paper's values as
defaults and a one-line help per field (:func:`setting`). From it come

- the keyword defaults of the stage functions (``alpha: float = CoherenceSettings.alpha``),
- the CLI flags (:func:`add_arguments`, :func:`from_arguments`),
- the defaults of the config sections (:data:`CONFIG_SECTIONS`, filled in by
  :func:`vessel4d.study.validate_config`), and ``tests/test_settings.py`` checks that
  ``config/config.yaml`` states the same values.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
from typing import Any

#: Config section -> settings dataclass (module:Class; imported when needed).
CONFIG_SECTIONS: dict[str, str] = {
    "filter": "vessel4d.graph.filtering:FilterSettings",
    "cluster": "vessel4d.graph.clustering:ClusterSettings",
    "graph": "vessel4d.graph.delaunay:GraphSettings",
    "coherence": "vessel4d.graph.coherence:CoherenceSettings",
    "stress": "vessel4d.metrics:StressSettings",
}


def setting(default: Any, help: str) -> Any:
    """A dataclass field with a default and the help text of its CLI flag."""
    return dataclasses.field(default=default, metadata={"help": help})


def section_class(section: str) -> type:
    """The settings dataclass of config ``section``."""
    module, _, name = CONFIG_SECTIONS[section].partition(":")
    return getattr(importlib.import_module(module), name)


def defaults(cls: type) -> dict[str, Any]:
    """``{field: default}`` of a settings dataclass."""
    return {f.name: f.default for f in dataclasses.fields(cls)}


def add_arguments(parser: argparse.ArgumentParser, cls: type, *, title: str | None = None
                  ) -> None:
    """One ``--field-name`` flag per field of ``cls`` (booleans: ``--x`` / ``--no-x``),
    default and help from the dataclass."""
    group = parser.add_argument_group(title or cls.__name__)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        help_text = f"{f.metadata.get('help', '')} (default: %(default)s)"
        if isinstance(f.default, bool):
            group.add_argument(flag, dest=f.name, default=f.default, help=help_text,
                               action=argparse.BooleanOptionalAction)
        else:
            group.add_argument(flag, dest=f.name, default=f.default, help=help_text,
                               type=type(f.default), metavar=f.name.upper())


def from_arguments(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The keyword arguments of ``cls``'s fields from parsed flags."""
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}
