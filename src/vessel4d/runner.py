"""Run a stage with logging and user-facing errors (shared by rules and the CLI)."""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from typing import Callable

from vessel4d.errors import InputError

_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def configure_logging(log_path: str | None = None, *, level: int = logging.INFO) -> None:
    """Log vessel4d messages to stderr and, if given, to ``log_path``."""
    logger = logging.getLogger("vessel4d")
    logger.setLevel(level)
    logger.handlers.clear()
    handlers = [logging.StreamHandler(sys.stderr)]
    if log_path:
        handlers.append(logging.FileHandler(log_path, mode="w", encoding="utf-8"))
    for handler in handlers:
        handler.setFormatter(logging.Formatter(_FORMAT))
        logger.addHandler(handler)


def run_stage(func: Callable, *args, log_path: str | None = None, rule: str | None = None,
              **kwargs) -> None:
    """Call ``func(*args, **kwargs)``; on bad input log one clear message and exit 1.

    Programming errors are not caught: their traceback is the useful report.
    """
    configure_logging(log_path)
    start = time.perf_counter()
    try:
        func(*args, **kwargs)
    except InputError as exc:
        logging.getLogger("vessel4d").error("%s", exc)
        raise SystemExit(1) from None
    # Cached rules cannot have a benchmark file, so the wall time is in every log.
    logging.getLogger("vessel4d").info("%s finished in %.1f s", getattr(func, "__name__", func),
                                       time.perf_counter() - start)
    _audit_imports(func, rule)


def _audit_imports(func: Callable, rule: str | None = None) -> None:
    # The code digests (vessel4d.provenance) are derived from the sources; with
    # VESSEL4D_IMPORT_AUDIT=FILE every stage run appends the vessel4d modules it really
    # loaded, for the test that checks the derived closures against them.
    path = os.environ.get("VESSEL4D_IMPORT_AUDIT")
    if not path:
        return
    loaded = sorted(name for name in sys.modules if name.split(".")[0] == "vessel4d")
    record = {"stage": getattr(func, "__name__", str(func)), "rule": rule, "modules": loaded}
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")


def run_snakemake_stage(smk, func: Callable, *args, **kwargs) -> None:
    """:func:`run_stage` for a Snakemake ``script:`` adapter (logs to the rule's log)."""
    run_stage(func, *args, log_path=smk.log[0] if len(smk.log) else None, rule=smk.rule,
              **kwargs)
