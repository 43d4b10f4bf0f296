"""Digests of the code each workflow job runs, for Snakemake's rerun triggers and cache.

Snakemake's code trigger and its between-workflow cache key only see a rule's own
``script:`` text, not the vessel4d modules the script calls. Each rule therefore passes
:func:`code_digest` of its script as a param: a SHA-256 over the script and every
vessel4d module in its *import closure*, read from the sources with :mod:`ast` (nothing
is imported). The closure follows every ``import`` statement, also those inside
functions (the lazy imports run when the stage runs), the package ``__init__`` modules
an import executes, and the names a lazy package exports (``_LAZY_EXPORTS``), so it is
exactly what a job can execute. Editing ``graph/coherence.py`` thus changes the digest of
``track`` and of no job upstream of it; editing a paper figure changes no digest of a
stage that draws none. ``tests/test_provenance.py`` compares the closure with the
modules a stage really loads.

Imports under ``if TYPE_CHECKING:`` are skipped (they never run). Dynamic imports
(``importlib.import_module``) are not followed; the package uses none, and the test
would catch one.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import os
from functools import lru_cache
from pathlib import Path

PACKAGE = "vessel4d"


@lru_cache(maxsize=None)
def _package_root() -> Path:
    # find_spec of a top-level package does not import it.
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(f"cannot locate the {PACKAGE} package")
    return Path(next(iter(spec.submodule_search_locations)))


def module_file(name: str) -> Path | None:
    """Source file of package module ``name`` (``vessel4d.a.b``), or None if none exists."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    base = _package_root().joinpath(*parts[1:])
    candidates = [base / "__init__.py"] + ([base.with_suffix(".py")] if len(parts) > 1 else [])
    return next((path for path in candidates if path.is_file()), None)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


class _Imports(ast.NodeVisitor):
    """(module, names) of every import statement that can run, relative ones resolved."""

    def __init__(self, package: str):
        self.package = package
        self.found: list[tuple[str, tuple[str, ...]]] = []

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.found.append((alias.name, ()))

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = node.module or ""
        if node.level:
            anchor = self.package.split(".")
            anchor = anchor[: len(anchor) - node.level + 1]
            base = ".".join(anchor + ([base] if base else []))
        self.found.append((base, tuple(alias.name for alias in node.names)))


@lru_cache(maxsize=None)
def _source(path: Path) -> bytes:
    # Read once per process: Snakemake digests ~30 rules over the same modules at start-up.
    return path.read_bytes()


@lru_cache(maxsize=None)
def _parse(path: Path) -> ast.Module:
    return ast.parse(_source(path), filename=str(path))


def _is_module(entry: str | os.PathLike) -> bool:
    """Whether ``entry`` names a package module (else it is a script's path)."""
    return isinstance(entry, str) and entry.split(".")[0] == PACKAGE and \
        module_file(entry) is not None


@lru_cache(maxsize=None)
def lazy_exports(name: str) -> dict[str, str]:
    """``{attribute: module}`` of a package that loads its exports on first access.

    Read from a module-level ``_LAZY_EXPORTS = {...}`` dict literal in the package's
    ``__init__.py``; empty for every other module.
    """
    path = module_file(name)
    if path is None or path.name != "__init__.py":
        return {}
    for node in _parse(path).body:
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == "_LAZY_EXPORTS" for t in targets):
                return dict(ast.literal_eval(node.value))
    return {}


def _with_parents(name: str) -> list[str]:
    # Importing a.b.c runs a/__init__ and a/b/__init__ first.
    parts = name.split(".")
    return [".".join(parts[: k + 1]) for k in range(len(parts))]


def _imported_modules(path: Path, package: str) -> set[str]:
    """Package modules one source file can import."""
    visitor = _Imports(package)
    visitor.visit(_parse(path))
    modules: set[str] = set()
    for base, names in visitor.found:
        if base.split(".")[0] != PACKAGE:
            continue
        targets = [base]
        lazy = lazy_exports(base)
        if not names:
            # ``import vessel4d.graph``: any attribute may be used later.
            targets += lazy.values()
        for attr in names:
            if attr == "*":
                targets += lazy.values()
            elif module_file(f"{base}.{attr}") is not None:
                targets.append(f"{base}.{attr}")
            elif attr in lazy:
                targets.append(lazy[attr])
        for target in targets:
            if module_file(target) is None:
                raise ImportError(f"{path}: imports {target}, which is not a module of "
                                  f"{PACKAGE}")
            modules.update(_with_parents(target))
    return modules


def _own_package(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


@lru_cache(maxsize=None)
def _closure_of_module(name: str) -> frozenset[str]:
    seen: set[str] = set()
    todo = [name]
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        path = module_file(current)
        if path is None:
            raise ImportError(f"cannot locate module {current}")
        todo.extend(_imported_modules(path, _own_package(current, path)) - seen)
        todo.extend(set(_with_parents(current)) - seen)
    return frozenset(seen)


def import_closure(entry: str | os.PathLike) -> tuple[str, ...]:
    """Sorted names of the vessel4d modules that ``entry`` can execute.

    Parameters
    ----------
    entry : str or path-like
        A module name (``"vessel4d.stages.track"``) or the path of a script outside
        the package (a rule's ``workflow/scripts/*.py``).
    """
    if _is_module(entry):
        return tuple(sorted(_closure_of_module(entry)))
    path = Path(entry)
    modules: set[str] = set()
    for name in _imported_modules(path, ""):
        modules |= _closure_of_module(name)
    return tuple(sorted(modules))


def code_digest(entry: str | os.PathLike) -> str:
    """SHA-256 (hex, first 16 characters) over ``entry`` and its import closure.

    ``entry`` as in :func:`import_closure`; a script's own bytes are part of the digest.
    """
    digest = hashlib.sha256()
    if not _is_module(entry):
        digest.update(b"script\0" + Path(entry).read_bytes() + b"\0")
    for name in import_closure(entry):
        digest.update(name.encode() + b"\0" + _source(module_file(name)) + b"\0")
    return digest.hexdigest()[:16]
