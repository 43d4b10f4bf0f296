"""Agreement between paired ROI summaries: OLS regression and Bland-Altman.

Each pair is one ROI summary (e.g. a temporal-maximum displacement in mm or
stress proxy in MPa) from the reference (ground truth) and from the measurement
(reconstruction). Results carry the unit of the inputs.
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["bland_altman", "linear_agreement"]

# Two-sided 95 % normal quantile for the Bland-Altman limits of agreement.
_LOA_Z = 1.96


def _as_pairs(reference, measured) -> tuple[np.ndarray, np.ndarray]:
    """Validated float64 1-D arrays of equal length ``>= 2``."""
    out = []
    for name, values in (("reference", reference), ("measured", measured)):
        try:
            x = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a 1-D array of numbers: {exc}") from None
        if x.ndim != 1:
            raise ValueError(f"{name} must be a 1-D array, got shape {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError(f"{name} contains NaN or inf")
        out.append(x)
    x, y = out
    if x.size != y.size:
        raise ValueError(
            f"reference and measured must be paired (same length), got {x.size} and {y.size}"
        )
    if x.size < 2:
        raise ValueError(f"at least 2 paired values are needed, got {x.size}")
    return x, y


def linear_agreement(reference, measured) -> tuple[float, float, float]:
    """Ordinary least squares of ``measured`` on ``reference``.

    Fits ``measured ~ slope * reference + intercept`` and reports
    ``r2 = 1 - SS_res / SS_tot`` (equal to the squared Pearson correlation for
    OLS with an intercept). Perfect agreement gives ``(1, 0, 1)``.

    Parameters
    ----------
    reference : array_like, shape (n,)
        Reference (ground-truth) values.
    measured : array_like, shape (n,)
        Measured (reconstructed) values, same unit.

    Returns
    -------
    slope : float
        Dimensionless.
    intercept : float
        Unit of ``measured``.
    r2 : float
        Coefficient of determination.

    Raises
    ------
    ValueError
        On fewer than 2 pairs, unequal lengths, NaN / inf, a constant
        ``reference`` (slope undefined) or a constant ``measured``
        (``SS_tot = 0``, r2 undefined; raising keeps the result NaN-free).
    """
    x, y = _as_pairs(reference, measured)
    # Exact-constant tests: a float mean of equal values may not reproduce them,
    # so centred sums alone could be tiny non-zeros instead of 0.
    if np.ptp(x) == 0:
        raise ValueError("reference is constant: the regression slope is undefined")
    if np.ptp(y) == 0:
        raise ValueError("measured is constant: SS_tot = 0, so r2 is undefined")
    xm = x - x.mean()
    ym = y - y.mean()
    slope = float(np.dot(xm, ym) / np.dot(xm, xm))
    intercept = float(y.mean() - slope * x.mean())
    residual = y - (intercept + slope * x)
    r2 = 1.0 - float(np.dot(residual, residual) / np.dot(ym, ym))
    return slope, intercept, r2


def bland_altman(reference, measured, *, ddof: int = 1) -> tuple[float, float, float]:
    """Bland-Altman bias and 95 % limits of agreement.

    With ``d = measured - reference``: ``bias = mean(d)`` and limits
    ``bias -/+ 1.96 * SD(d)``.

    Parameters
    ----------
    reference : array_like, shape (n,)
        Reference (ground-truth) values.
    measured : array_like, shape (n,)
        Measured (reconstructed) values, same unit.
    ddof : int, keyword-only
        Delta degrees of freedom of ``SD(d)``: 1 (default) is the textbook
        sample SD; 0 is the population SD, which reproduces the numbers
        reported in the paper. Must satisfy ``0 <= ddof < n``.

    Returns
    -------
    bias, lower, upper : float
        Unit of the inputs; ``lower = bias - 1.96 SD``, ``upper = bias + 1.96 SD``.

    Raises
    ------
    ValueError
        On fewer than 2 pairs, unequal lengths, NaN / inf or an invalid ``ddof``.
    """
    x, y = _as_pairs(reference, measured)
    if not isinstance(ddof, numbers.Integral) or isinstance(ddof, bool) or not 0 <= ddof < x.size:
        raise ValueError(f"ddof must be an integer in [0, {x.size - 1}], got {ddof!r}")
    d = y - x
    bias = float(d.mean())
    half_width = _LOA_Z * float(d.std(ddof=int(ddof)))
    return bias, bias - half_width, bias + half_width
