"""What a number may print: the precision policy of every table, report, notebook output and figure label.

A low module (it imports nothing of petlab): every writer under :mod:`petlab.products`, the sweeps,
the figures' ``meta.json`` and the notebooks format their numbers here, and the lint test
(``tests/test_precision.py``) and ``make reproduce`` (:mod:`petlab.products.reproduce`) check them
with the same rules.

The policy
----------
**Results** are written with at most :data:`SIGNIFICANT` = 6 significant digits in tables (CSV and
JSON: :func:`table_csv`, :func:`rounded`) and :data:`TEXT_DIGITS` = 4 in text people read (report rows,
notebook outputs, figure labels: :func:`fmt_g`).  The last bits of a result are a property of the
machine: the same ``environment.lock`` gives the same OpenBLAS, but the wheel is a DYNAMIC_ARCH build
that picks its kernels by CPU (SSE, AVX, AVX2 with fused multiply-adds), and numba compiles the
simulation kernel for the CPU it runs on.  ``benchmarks/precision_probe.py`` measured, on one machine
imitating others (``OPENBLAS_CORETYPE=Haswell|Sandybridge|Prescott``, ``NUMBA_CPU_NAME=generic``), the
largest relative change of each kind of result:

========================================================  ==========================
simulations of the paper's example (the compiled kernel,   none: bit-identical
with and without FMA), their event counts
eigenvalues, Lyapunov values, quadratures, the sweeps      ≤ 1.2e-14
solver and search results that converged (the LMI          ≤ 1.4e-7
design of a double integrator, β, κ(P), the slopes)
========================================================  ==========================

so a result carries :data:`MEASURED_RTOL` = 1e-6 (the largest of these, with a margin).  Written
with 4 digits, such a value changes between machines only if it lies within that distance of a
rounding boundary — for the exact computations (1e-14) about once in 10^9 numbers, which is why
nbval can compare notebook outputs as text; written with 6 digits it may move by one unit in
its last place, which is why ``make reproduce`` compares tables with :func:`agree` (the quantity's
tolerance plus half a unit in the last written place of each side), never with ``==``.  A few
quantities move more, and have tolerances of their own, stated with their measurement
(:data:`petlab.products.reproduce.TOLERANCES`): the SDP solver's margins (7e-3) and the bounds
computed from its solutions (4e-5); the runs of the comparison's unstable system, whose closed loop
amplifies its design's round-off (broadcasts 0.2 %, disagreement 4 %: event counts are decisions, and
a threshold crossing within round-off flips one); and the atlas's designs of the random systems,
a local search stopped at its evaluation budget, whose values depend on the machine (reported, not
judged).  The decisions built on all of them (statuses, whether η exists) were the same on every
imitated machine.

**Round-off-level quantities** — residuals, asymmetries, quadrature error estimates, differences
between two exact computations of the same number — are written as bounds, ``< 1e-12``
(:func:`fmt_bound`), never as values: their digits are noise (the null-space residual of L̄ of the
paper's example is 1.1e-14 with AVX2, 7.0e-15 with AVX).

**Counts, decisions and statuses** are exact (integers, booleans, status words); so are the inputs a
product was run with (they are written as given).

**Timings and machine facts** (wall times, CPU names, load) are not results: they are kept out of the
results tables, in files of their own (``data/certificates/timings.csv``, ``data/bench/``).

The check
---------
:func:`violations` reads a text (a notebook output, a table, the report) and lists every number the
policy does not allow: more than :data:`SIGNIFICANT` significant digits, or a value of magnitude
below :data:`ROUNDOFF_TEXT` (or a zero in exponent notation) not written as a bound.
"""

from __future__ import annotations

import math
import re

__all__ = ["SIGNIFICANT", "TEXT_DIGITS", "ROUNDOFF", "ROUNDOFF_TEXT", "MEASURED_RTOL", "fmt_g", "fmt_gl",
           "fmt_bound", "rounded", "rounded_tree", "table_csv", "significant_digits", "violations", "numbers",
           "agree", "agree_text", "last_place"]

#: Significant digits of a result in a table (CSV, JSON).
SIGNIFICANT = 6
#: Significant digits of a result in text read by people (report rows, notebook outputs, figure labels).
TEXT_DIGITS = 4
#: The default bound of a round-off-level quantity of size about 1 (:func:`fmt_bound`).
ROUNDOFF = 1e-12
#: Below this magnitude a number in text is round-off unless written as a bound (:func:`violations`).
ROUNDOFF_TEXT = 1e-10
#: The largest relative change of a result between the imitated machines (``benchmarks/precision_probe.py``).
MEASURED_RTOL = 1e-6

# a number: not part of a word, a hash, a version string, an identifier (arXiv:1301.2182) or a path
_NUMBER = re.compile(r"(?<!\w)(?<!\w\.)(?<!\w:)(?<!/)[-+−]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?!\w|\.\w)")
_BOUND_BEFORE = re.compile(r"(?:<|≤|<=|below|under)\s*$")


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------
def fmt_g(x, sig: int = TEXT_DIGITS) -> str:
    """A result with ``sig`` significant digits, exponent without '+' and leading zeros (``2.783e5``).

    Parameters
    ----------
    x : float
        The number (NaN and ±inf are written ``nan``, ``inf``, ``-inf``).
    sig : int
        Significant digits (default :data:`TEXT_DIGITS`).

    Returns
    -------
    str
    """
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    s = f"{x:.{sig}g}"
    if "e" in s:
        m, e = s.split("e")
        s = f"{m}e{int(e)}"
    return s


def fmt_gl(xs, sig: int = TEXT_DIGITS) -> str:
    """A list of results, ``[a, b, …]``, each as :func:`fmt_g` writes it.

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
    import numpy as np

    return "[" + ", ".join(fmt_g(x, sig) for x in np.ravel(xs)) + "]"


def fmt_bound(x, bound: float = ROUNDOFF) -> str:
    """A round-off-level quantity as the bound it meets: ``"< 1e-12"``.

    The text does not depend on ``x`` as long as ``|x| < bound``, so it is the same on every
    machine.  Above the bound the value is written (two digits) with the bound it exceeds: the
    quantity is then not at round-off level, and whoever reads it must know.

    Parameters
    ----------
    x : float
        The quantity (a residual, an asymmetry, a difference of two exact computations).
    bound : float
        A power of ten above the quantity's round-off level (relative to its scale).

    Returns
    -------
    str
    """
    b = fmt_g(bound, 1)
    x = float(x)
    if abs(x) < bound:
        return f"< {b}"
    return f"{fmt_g(x, 2)} (not below the round-off bound {b})"


def rounded(x, sig: int = SIGNIFICANT) -> float:
    """``x`` rounded to ``sig`` significant digits, as a float (its ``repr`` has at most ``sig`` digits)."""
    x = float(x)
    if not math.isfinite(x) or x == 0:
        return x
    return float(f"{x:.{sig}g}")


def rounded_tree(obj, sig: int = SIGNIFICANT):
    """``obj`` (dicts, lists, tuples, numpy arrays and scalars) with every float :func:`rounded`.

    Integers and booleans are kept; used for the results a ``meta.json`` records.
    """
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is in the lock
        np = None
    if isinstance(obj, dict):
        return {k: rounded_tree(v, sig) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded_tree(v, sig) for v in obj]
    if np is not None and isinstance(obj, np.ndarray):
        return rounded_tree(obj.tolist(), sig)
    if isinstance(obj, bool) or (np is not None and isinstance(obj, np.bool_)):
        return bool(obj)
    if isinstance(obj, int) or (np is not None and isinstance(obj, np.integer)):
        return int(obj)
    if isinstance(obj, float) or (np is not None and isinstance(obj, np.floating)):
        return rounded(obj, sig)
    return obj


def table_csv(df, sig: int = SIGNIFICANT) -> bytes:
    """A results table as CSV bytes: floats with ``sig`` significant digits, ``\\n`` line ends, no index."""
    return df.to_csv(index=False, float_format=f"%.{sig}g", lineterminator="\n").encode()


# ------------------------------------------------------------------------------------------------
# checking
# ------------------------------------------------------------------------------------------------
def numbers(text: str):
    """The numbers of ``text``: ``(start, end, token)`` for each (words, hashes, versions skipped)."""
    return [(m.start(), m.end(), m.group()) for m in _NUMBER.finditer(text)]


def significant_digits(token: str) -> int | None:
    """Significant digits a number token claims (trailing zeros do not count); None for an integer.

    An integer (no point, no exponent) is a count or an input and is exact whatever its length.
    """
    t = token.lstrip("+-−")
    mant, _, exp = t.lower().partition("e")
    if "." not in mant and not exp:
        return None
    digits = mant.replace(".", "").lstrip("0").rstrip("0")
    return max(len(digits), 1)


def _value(token: str) -> float:
    return float(token.replace("−", "-"))


def violations(text: str, *, digits: int = SIGNIFICANT, roundoff: float | None = ROUNDOFF_TEXT) -> list[str]:
    """The numbers of ``text`` the policy does not allow, each with its context.

    Parameters
    ----------
    text : str
    digits : int
        The most significant digits a number may have.
    roundoff : float or None
        A nonzero number below this magnitude (or a zero in exponent notation) must be a bound
        (preceded by ``<``, ``≤``, ``below``, ``under``); None skips the check (tables whose
        columns have their own scales, such as the atlas's scaled Lyapunov matrices).

    Returns
    -------
    list of str
        One line per offending number: what is wrong and the text around it.
    """
    out = []
    for start, end, tok in numbers(text):
        if text[start - 1:start] == '"' == text[end:end + 1]:
            continue  # a whole JSON string, such as a hash "992196518947e215": a number would not be quoted
        ctx = text[max(0, start - 40):end + 20].replace("\n", "⏎")
        sd = significant_digits(tok)
        if sd is not None and sd > digits:
            out.append(f"{tok}: {sd} significant digits (at most {digits}) … {ctx}")
            continue
        if roundoff is None or sd is None:
            continue
        v = _value(tok)
        stated = re.fullmatch(r"[-+]?1(?:\.0*)?e[-+−]?\d+", tok.lower()) is not None  # 1e-12: a stated bound or tolerance
        tiny = (v != 0 and abs(v) < roundoff and not stated) or (v == 0 and "e" in tok.lower())
        if tiny and not _BOUND_BEFORE.search(text[max(0, start - 12):start]):
            out.append(f"{tok}: a round-off-level value printed as a value (write it as a bound, '< 1e-12') … {ctx}")
    return out


def last_place(token: str, digits: int | None = None) -> float:
    """Half a unit in the last place a number token was rounded at (``"0.0257"`` → 5e-5); 0 for an integer.

    ``%g`` and ``repr`` drop trailing zeros (``2.06`` may be 2.06000 rounded to 6 digits), so with
    ``digits`` the place is the finer of the token's last digit and its ``digits``-th significant one.
    """
    t = token.lstrip("+-−")
    mant, _, exp = t.lower().partition("e")
    if "." not in mant and not exp:
        return 0.0
    decimals = len(mant.partition(".")[2])
    half = 0.5 * 10.0 ** (-decimals + (int(exp) if exp else 0))
    v = abs(_value(token))
    if digits is not None and v > 0 and math.isfinite(v):
        half = min(half, 0.5 * 10.0 ** (math.floor(math.log10(v)) - digits + 1))
    return half


def agree(committed: str, here: str, rtol: float = MEASURED_RTOL, atol: float = 0.0,
          digits: int = SIGNIFICANT) -> bool:
    """Whether two written values are the same result: equal words, or numbers within the tolerance.

    Numbers agree when ``|a − b| ≤ rtol·max(|a|, |b|) + atol`` plus half a unit in the place each was
    rounded at (:func:`last_place` with ``digits``: each side was rounded once); integers (counts)
    get no such slack, words must be equal, and ``nan`` equals ``nan``.
    """
    committed, here = str(committed).strip(), str(here).strip()
    if committed == here:
        return True
    try:
        a, b = _value(committed), _value(here)
    except ValueError:
        return False
    if math.isnan(a) or math.isnan(b) or math.isinf(a) or math.isinf(b):
        return a == b or (math.isnan(a) and math.isnan(b))
    slack = last_place(committed, digits) + last_place(here, digits)
    return abs(a - b) <= rtol * max(abs(a), abs(b)) + atol + slack


def agree_text(committed: str, here: str, rtol: float = MEASURED_RTOL, digits: int = TEXT_DIGITS) -> tuple[bool, str]:
    """Two texts agree: the same words, and their numbers pairwise :func:`agree` (at ``digits``).

    Returns ``(agrees, first difference)`` (an empty string when they agree).
    """
    na, nb = numbers(committed), numbers(here)
    words_a = [committed[e0:s1] for (_, e0, _), (s1, _, _) in zip([(0, 0, "")] + na, na + [(len(committed), 0, "")])]
    words_b = [here[e0:s1] for (_, e0, _), (s1, _, _) in zip([(0, 0, "")] + nb, nb + [(len(here), 0, "")])]
    if len(na) != len(nb) or words_a != words_b:
        return committed == here, "" if committed == here else "the words differ"
    for (_, _, ta), (_, _, tb) in zip(na, nb):
        if not agree(ta, tb, rtol, digits=digits):
            return False, f"{ta} here {tb}"
    return True, ""
