"""Number formatting of the tables and reports (a low module: it imports nothing of petlab).

Every module that writes numbers into a report row, a table or a message may use it; it sits at the
bottom of the package so that no low module has to import a high one (such as :mod:`petlab.products.report`)
for a formatting helper.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fmt_g", "fmt_gl"]


def fmt_g(x, sig: int = 4) -> str:
    """A number with ``sig`` significant digits, exponent without '+' and leading zeros.

    Parameters
    ----------
    x : float
        The number (NaN and ±inf are written ``nan``, ``inf``, ``-inf``).
    sig : int
        Significant digits.

    Returns
    -------
    str
    """
    x = float(x)
    if np.isnan(x):
        return "nan"
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    s = f"{x:.{sig}g}"
    if "e" in s:
        m, e = s.split("e")
        s = f"{m}e{int(e)}"
    return s


def fmt_gl(xs, sig: int = 4) -> str:
    """A list of numbers, ``[a, b, …]``, each as :func:`fmt_g` writes it.

    Parameters
    ----------
    xs : array_like
        Flattened in C order.
    sig : int
        Significant digits.

    Returns
    -------
    str
    """
    return "[" + ", ".join(fmt_g(x, sig) for x in np.ravel(xs)) + "]"

