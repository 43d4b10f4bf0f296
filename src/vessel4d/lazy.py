"""Packages whose exports load on first access (PEP 562).

A package ``__init__`` that re-exports its submodules' names eagerly makes every
``import vessel4d.graph.clustering`` also execute (and depend on) every other
submodule, which blurs the code digests of :mod:`vessel4d.provenance`. The packages
therefore list their exports in a module-level ``_LAZY_EXPORTS = {name: module}``
dict literal (which :mod:`vessel4d.provenance` reads from the source) and install
:func:`lazy_exports`' two functions.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy_exports(package: str, exports: Mapping[str, str]
                 ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``, importing ``exports[name]`` on access."""

    def __getattr__(name: str) -> object:
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        return getattr(importlib.import_module(module), name)

    def __dir__() -> list[str]:
        return sorted(set(vars(importlib.import_module(package))) | set(exports))

    return __getattr__, __dir__
