"""Numba compilation of the CPU kernels (rasterizer, HexPlane, registration), optional.

The kernels are plain Python loops decorated with :func:`compiled`: with numba
installed (``vessel4d[reconstruct]``) they are compiled at their first call and cached
on disk; without it they stay Python (correct, far too slow to train with), and the
code that would train with them asks for numba through :func:`require_numba`.
"""

from __future__ import annotations

from vessel4d.errors import InputError

try:
    from numba import njit
except ImportError:
    njit = None

__all__ = ["compiled", "numba_available", "require_numba"]


def numba_available() -> bool:
    """Whether numba imports here (the compiled CPU kernels can run)."""
    return njit is not None


def compiled(fn):
    """``fn`` compiled by numba (lazily, at its first call; cached on disk) when it is
    installed, else ``fn`` itself."""
    return fn if njit is None else njit(cache=True, nogil=True)(fn)


def require_numba(what: str, fallback: str) -> None:
    """Raise an InputError naming ``what`` needs numba, how to install it, and ``fallback``."""
    if njit is None:
        raise InputError(f'{what} needs the numba package: pip install -c constraints.txt -e '
                         f'".[reconstruct]", or use {fallback}')
