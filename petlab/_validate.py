"""The one validation layer of petlab.

Every public entry point (Python API, command line, TOML files, papermill parameters)
converts and checks what it is given through the helpers here, so that a mistake is
reported before any work is done, with a message that names the parameter, what was
wrong and what is allowed.  The exceptions subclass the built-ins, so callers can catch
``ValueError`` / ``TypeError`` as usual, or :class:`PetlabError` for all of ours.
"""

from __future__ import annotations

import numbers
from typing import Any, Iterable

import numpy as np

__all__ = [
    "PetlabError",
    "PetlabValueError",
    "PetlabTypeError",
    "NonFiniteStateError",
    "as_matrix",
    "as_scalar",
    "as_int",
    "as_choice",
    "as_bool",
    "as_system",
    "check_scheduler",
]


class PetlabError(Exception):
    """Base class of every error petlab raises on purpose."""


class PetlabValueError(PetlabError, ValueError):
    """A parameter has the right type but a value that is not allowed."""


class PetlabTypeError(PetlabError, TypeError):
    """A parameter has a type that cannot be used."""


class NonFiniteStateError(PetlabError, FloatingPointError):
    """A simulated state overflowed or became NaN (names the step and time)."""


def _shape_text(shape) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


def as_matrix(
    name: str,
    value: Any,
    shape: tuple | None = None,
    *,
    ndim: int | None = None,
    finite: bool = True,
    symmetric: bool = False,
    nonnegative: bool = False,
    positive_definite: bool = False,
    symmetry_tol: float = 1e-9,
) -> np.ndarray:
    """Convert ``value`` to a float array and check it.

    Parameters
    ----------
    name : str
        Parameter name used in every message (e.g. ``"B"``).
    value : array_like
        What the user gave.
    shape : tuple of int or None, optional
        Expected shape; ``None`` entries accept any size.
    ndim : int, optional
        Expected number of dimensions when ``shape`` is not given.
    finite, symmetric, nonnegative, positive_definite : bool
        Extra checks.
    symmetry_tol : float
        Relative tolerance of the symmetry check.

    Returns
    -------
    array : ndarray of float
        A fresh copy; the caller's object is never modified.

    Raises
    ------
    PetlabTypeError
        When ``value`` is not numeric.
    PetlabValueError
        When a shape or property check fails.
    """
    if value is None:
        raise PetlabTypeError(f"{name} is missing; expected a numeric array")
    if isinstance(value, (str, bytes)):
        raise PetlabTypeError(f"{name} must be a numeric array, not the string {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PetlabTypeError(
            f"{name} must be a numeric array (nested lists of numbers of equal length); "
            f"could not convert it: {exc}"
        ) from None
    if shape is not None:
        if arr.ndim != len(shape):
            raise PetlabValueError(
                f"{name} has {arr.ndim} dimension(s) {arr.shape}; expected shape {_shape_text(shape)}"
            )
        for axis, (got, want) in enumerate(zip(arr.shape, shape)):
            if want is not None and got != want:
                what = {0: "rows", 1: "columns"}.get(axis, f"entries along axis {axis}")
                raise PetlabValueError(
                    f"{name} has the wrong number of {what}; expected {want} instead of {got} "
                    f"(shape {arr.shape}, expected {_shape_text(shape)})"
                )
    elif ndim is not None and arr.ndim != ndim:
        raise PetlabValueError(f"{name} must have {ndim} dimension(s); got shape {arr.shape}")
    if arr.size == 0:
        raise PetlabValueError(f"{name} is empty (shape {arr.shape}); expected at least one entry")
    if finite and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise PetlabValueError(
            f"{name} has a non-finite entry {arr[bad]} at index {bad}; every entry must be finite"
        )
    if nonnegative and np.any(arr < 0):
        bad = tuple(int(i) for i in np.argwhere(arr < 0)[0])
        raise PetlabValueError(f"{name} has a negative entry {arr[bad]} at index {bad}; entries must be >= 0")
    if symmetric or positive_definite:
        if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
            raise PetlabValueError(f"{name} must be a square matrix; got shape {arr.shape}")
        scale = max(1.0, float(np.max(np.abs(arr))))
        asym = float(np.max(np.abs(arr - arr.T)))
        if asym > symmetry_tol * scale:
            i, j = (int(k) for k in np.unravel_index(np.argmax(np.abs(arr - arr.T)), arr.shape))
            raise PetlabValueError(
                f"{name} must be symmetric; entry ({i}, {j}) = {arr[i, j]:.6g} but ({j}, {i}) = {arr[j, i]:.6g}"
            )
        arr = (arr + arr.T) / 2
    if positive_definite:
        lam_min = float(np.linalg.eigvalsh(arr)[0])
        if lam_min <= 0:
            raise PetlabValueError(
                f"{name} must be positive definite; its smallest eigenvalue is {lam_min:.6g} (must be > 0)"
            )
    return arr


def as_scalar(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    allow_inf: bool = False,
) -> float:
    """Convert ``value`` to a float and check it lies in the allowed interval.

    Parameters
    ----------
    name : str
        Parameter name used in every message.
    value : real number
        What the user gave (a bool is refused).
    low, high : float, optional
        Ends of the allowed interval.
    low_open, high_open : bool
        Exclude the corresponding end, so ``as_scalar("sigma", s, low=0, high=1,
        low_open=True, high_open=True)`` means ``0 < sigma < 1``.
    allow_inf : bool
        Accept ±inf.

    Returns
    -------
    float

    Raises
    ------
    PetlabTypeError
        When ``value`` is not a real number.
    PetlabValueError
        When it is NaN, infinite (unless allowed) or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        if isinstance(value, np.ndarray) and value.ndim == 0:
            value = value.item()
        else:
            raise PetlabTypeError(f"{name} must be a real number; got {type(value).__name__} {value!r}")
    v = float(value)
    if np.isnan(v) or (np.isinf(v) and not allow_inf):
        raise PetlabValueError(f"{name} must be a finite number; got {v}")
    lo_txt = "" if low is None else (f"{name} > {low:g}" if low_open else f"{name} >= {low:g}")
    hi_txt = "" if high is None else (f"{name} < {high:g}" if high_open else f"{name} <= {high:g}")
    allowed = " and ".join(t for t in (lo_txt, hi_txt) if t)
    if low is not None and (v < low or (low_open and v == low)):
        raise PetlabValueError(f"{name} = {v:g} is out of range; allowed: {allowed}")
    if high is not None and (v > high or (high_open and v == high)):
        raise PetlabValueError(f"{name} = {v:g} is out of range; allowed: {allowed}")
    return v


def as_int(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """Convert ``value`` to an int (no silent truncation of 2.5) and check its range.

    Parameters
    ----------
    name : str
        Parameter name used in every message.
    value : int or whole float
        What the user gave (a bool is refused).
    low, high : int, optional
        Allowed range, ends included.

    Returns
    -------
    int

    Raises
    ------
    PetlabTypeError
        When ``value`` is not a whole number.
    PetlabValueError
        When it is out of range.
    """
    if isinstance(value, bool):
        raise PetlabTypeError(f"{name} must be an integer; got a bool {value!r}")
    if isinstance(value, (numbers.Integral, np.integer)):
        v = int(value)
    elif isinstance(value, (numbers.Real, np.floating)) and float(value).is_integer():
        v = int(value)
    else:
        raise PetlabTypeError(f"{name} must be an integer; got {type(value).__name__} {value!r}")
    if low is not None and v < low:
        raise PetlabValueError(f"{name} = {v} is out of range; allowed: {name} >= {low}"
                               + (f" and {name} <= {high}" if high is not None else ""))
    if high is not None and v > high:
        raise PetlabValueError(f"{name} = {v} is out of range; allowed: {name} <= {high}"
                               + (f" and {name} >= {low}" if low is not None else ""))
    return v


def as_bool(name: str, value: Any) -> bool:
    """Accept only a real boolean (a TOML ``true``/``false``).

    Parameters
    ----------
    name : str
        Parameter name used in the message.
    value : bool

    Returns
    -------
    bool

    Raises
    ------
    PetlabTypeError
        For anything but ``True``/``False`` (also 0 and 1).
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise PetlabTypeError(f"{name} must be true or false; got {type(value).__name__} {value!r}")


def as_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Check that ``value`` is one of ``choices`` (strings).

    Parameters
    ----------
    name : str
        Parameter name used in the message.
    value : str
        What the user gave.
    choices : iterable of str
        The allowed values.

    Returns
    -------
    str
        ``value``.

    Raises
    ------
    PetlabTypeError
        When ``value`` is not a string.
    PetlabValueError
        When it is not one of ``choices``.
    """
    choices = list(choices)
    if not isinstance(value, str):
        raise PetlabTypeError(
            f"{name} must be a string, one of {', '.join(repr(c) for c in choices)}; got {type(value).__name__} {value!r}"
        )
    if value not in choices:
        raise PetlabValueError(f"unknown {name} {value!r}; allowed: {', '.join(repr(c) for c in choices)}")
    return value


def as_system(A: Any, B: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate the pair ``(A, B)`` of eq:agents: ``A`` square (n, n), ``B`` (n, m), finite.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
        A flat ``B`` of length n is read as a single input column.

    Returns
    -------
    A : (n, n) ndarray
    B : (n, m) ndarray
    """
    A = as_matrix("A", A, ndim=2)
    if A.shape[0] != A.shape[1]:
        raise PetlabValueError(f"A must be square; got shape {A.shape}")
    n = A.shape[0]
    B = as_matrix("B", B)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    B = as_matrix("B", B, shape=(n, None))
    return A, B


def check_scheduler(scheduler: Any):
    """Check a dask scheduler argument: an address ``"tcp://host:port"`` or a connected ``distributed.Client``.

    Every function that takes ``scheduler=`` checks it here, so the same bad value raises the same error
    everywhere (a wrong type: :class:`PetlabTypeError`).

    Parameters
    ----------
    scheduler : str or distributed.Client
        What the user gave.

    Returns
    -------
    str or distributed.Client
        ``scheduler`` itself.

    Raises
    ------
    PetlabTypeError
        For anything else.
    """
    if isinstance(scheduler, str):
        return scheduler
    from distributed import Client  # in the lock; imported only when a scheduler is given

    if isinstance(scheduler, Client):
        return scheduler
    raise PetlabTypeError(f"scheduler must be a dask scheduler address 'tcp://host:port' or a distributed.Client; "
                          f"got {type(scheduler).__name__}")
