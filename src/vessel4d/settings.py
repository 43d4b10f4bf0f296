"""One source for each stage's tuning parameters: settings dataclasses.

Every tunable stage has a frozen dataclass of its parameters with the paper's values as
defaults and a one-line help per field (:func:`setting`). From it come

- the keyword defaults of the stage functions (``alpha: float = CoherenceSettings.alpha``),
- the CLI flags (:func:`add_arguments`, :func:`from_arguments`),
- the defaults of the config sections (:data:`CONFIG_SECTIONS`, filled in by
  :func:`vessel4d.study.validate_config`), and ``tests/test_settings.py`` checks that
  ``config/config.yaml`` states the same values and the config schema the same choices.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
from collections.abc import Callable
from typing import Any

#: Config section -> settings dataclass (module:Class; imported when needed).
CONFIG_SECTIONS: dict[str, str] = {
    "calibration": "vessel4d.calibrate.settings:CalibrationSettings",
    "filter": "vessel4d.graph.filtering:FilterSettings",
    "cluster": "vessel4d.graph.clustering:ClusterSettings",
    "graph": "vessel4d.graph.delaunay:GraphSettings",
    "coherence": "vessel4d.graph.coherence:CoherenceSettings",
    "stress": "vessel4d.metrics:StressSettings",
    "onset": "vessel4d.metrics:OnsetSettings",
}

#: The sections of the analysis (trajectories -> metrics), in pipeline order: the flags of
#: ``vessel4d analyze``.
ANALYSIS_SECTIONS: tuple[str, ...] = ("filter", "cluster", "graph", "coherence", "stress",
                                      "onset")


def setting(default: Any, help: str, *, choices: tuple | None = None,
            parse: Callable[[str], Any] | None = None, flag: str | None = None) -> Any:
    """A dataclass field with a default and what its CLI flag needs.

    Parameters
    ----------
    default : object
        The paper's value.
    help : str
        One line for the flag's help.
    choices : tuple, optional
        The allowed values (the config schema states the same enum, tested).
    parse : callable, optional
        Text -> value for the flag (default: the type of ``default``; needed where the
        default is None or a tuple).
    flag : str, optional
        The flag's name where it is not ``--field-name``.
    """
    metadata = {"help": help, "choices": choices, "parse": parse, "flag": flag}
    return dataclasses.field(default=default, metadata=metadata)


def section_class(section: str) -> type:
    """The settings dataclass of config ``section``."""
    module, _, name = CONFIG_SECTIONS[section].partition(":")
    return getattr(importlib.import_module(module), name)


def defaults(cls: type) -> dict[str, Any]:
    """``{field: default}`` of a settings dataclass."""
    return {f.name: f.default for f in dataclasses.fields(cls)}


def config_defaults(cls: type) -> dict[str, Any]:
    """:func:`defaults` as a config states them (YAML has lists, not tuples)."""
    return {name: list(value) if isinstance(value, tuple) else value
            for name, value in defaults(cls).items()}


def add_arguments(parser: argparse.ArgumentParser, cls: type, *, title: str | None = None
                  ) -> None:
    """One ``--field-name`` flag per field of ``cls`` (booleans: ``--x`` / ``--no-x``),
    default and help from the dataclass."""
    group = parser.add_argument_group(title or cls.__name__)
    for f in dataclasses.fields(cls):
        flag = f.metadata.get("flag") or "--" + f.name.replace("_", "-")
        help_text = f"{f.metadata.get('help', '')} (default: %(default)s)"
        if isinstance(f.default, bool):
            group.add_argument(flag, dest=f.name, default=f.default, help=help_text,
                               action=argparse.BooleanOptionalAction)
            continue
        choices = f.metadata.get("choices")
        parse = f.metadata.get("parse") or type(f.default)
        if f.default is None or isinstance(f.default, tuple):
            if f.metadata.get("parse") is None:
                raise TypeError(f"{cls.__name__}.{f.name}: a None or tuple default needs "
                                "parse= for its flag")
        group.add_argument(flag, dest=f.name, default=f.default, help=help_text,
                           type=parse, choices=choices,
                           metavar=None if choices else f.name.upper())


def from_arguments(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The keyword arguments of ``cls``'s fields from parsed flags."""
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}
