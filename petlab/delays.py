"""Communication delay models (Section V).

A delay model turns one broadcast of agent ``i`` at step μ into a delay, in sampling
periods, for each neighbour.  Delays are given in seconds; a delay that is not a multiple
of h is used at the next sampling instant (Section V), i.e. ``p = ⌈delay/h⌉``.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_choice, as_matrix, as_scalar

__all__ = ["DelayModel", "NoDelay", "FixedDelay", "RandomDelay", "TraceDelay", "seconds_to_steps", "make_delay_model"]

_TOL = 1e-9


def seconds_to_steps(seconds, h: float) -> np.ndarray:
    """``p = ⌈delay / h⌉`` sampling periods (Section V).

    A tolerance of 1e-9 periods absorbs rounding, so 0.014/0.002 is 7, not 8.

    Parameters
    ----------
    seconds : float or array_like
        Delays in seconds.
    h : float, > 0
        Sampling period.

    Returns
    -------
    ndarray of int
        Same shape as ``seconds``.
    """
    h = as_scalar("h", h, low=0, low_open=True)
    return _ceil_steps(as_matrix("seconds", seconds, finite=False), h)


def _ceil_steps(seconds: np.ndarray, h: float) -> np.ndarray:
    """:func:`seconds_to_steps` without the checks (per broadcast, on checked delays)."""
    return np.ceil(seconds / h - _TOL).astype(int)


class DelayModel:
    """Base class of the delay models.  Subclasses implement :meth:`draw_seconds`.

    Attributes
    ----------
    mode : {"same", "per-neighbour"}
        ``"same"``: one delay per broadcast to every neighbour (Section V);
        ``"per-neighbour"``: one delay per (broadcast, neighbour) (end of Section V).
    max_seconds : float
        Largest delay the model can produce (inf if unknown).
    """

    mode = "same"

    def draw_seconds(self, sender: int, receivers: np.ndarray, step: int, rng: np.random.Generator) -> np.ndarray:
        """Delays in seconds of one broadcast, one per receiver.

        Parameters
        ----------
        sender : int
            Broadcasting agent (0-based).
        receivers : (k,) ndarray of int
            Its neighbours (0-based).
        step : int
            Sampling step μ of the broadcast.
        rng : numpy.random.Generator
            The run's seeded generator.

        Returns
        -------
        (k,) ndarray of float
        """
        raise NotImplementedError

    def draw_steps(self, sender, receivers, step, rng, h) -> np.ndarray:
        """Delays in sampling periods, ``p = ⌈delay/h⌉``, one per receiver.

        Parameters
        ----------
        sender, receivers, step, rng
            As in :meth:`draw_seconds` (0-based agents).
        h : float
            Sampling period.

        Returns
        -------
        (k,) ndarray of int
        """
        d = np.asarray(self.draw_seconds(sender, receivers, step, rng), dtype=float)
        d = np.broadcast_to(d, (len(receivers),)) if d.ndim == 0 or d.size == 1 else d
        if d.shape != (len(receivers),) or not np.all(np.isfinite(d)) or np.any(d < 0):
            raise PetlabValueError(
                f"the delay model returned {d!r} for agent {sender + 1} at step {step}; "
                f"expected {len(receivers)} finite delays >= 0 in seconds"
            )
        return _ceil_steps(d, h)

    @property
    def max_seconds(self) -> float:
        """Largest delay the model can produce (inf if unknown)."""
        return float("inf")

    def describe(self) -> dict:
        """The model as plain data (written into result files).

        Returns
        -------
        dict
            ``{"kind": ...}`` and the model's parameters.
        """
        return {"kind": type(self).__name__}


class NoDelay(DelayModel):
    """Negligible delays (Section IV, Theorem 2)."""

    def draw_seconds(self, sender, receivers, step, rng):
        return np.zeros(len(receivers))

    @property
    def max_seconds(self) -> float:
        return 0.0

    def describe(self):
        return {"kind": "none"}


class FixedDelay(DelayModel):
    """The same delay for every message.

    Parameters
    ----------
    seconds : float, >= 0
        The delay.
    """

    def __init__(self, seconds: float):
        self.seconds = as_scalar("delay", seconds, low=0)

    def draw_seconds(self, sender, receivers, step, rng):
        return np.full(len(receivers), self.seconds)

    @property
    def max_seconds(self) -> float:
        return self.seconds

    def describe(self):
        return {"kind": "fixed", "seconds": self.seconds}


class RandomDelay(DelayModel):
    """Delays drawn uniformly from a finite set (the paper's {0.010, 0.012, 0.014} s).

    Draws use the run's seeded ``numpy.random.Generator``, agents in increasing order
    within a step, so a run is reproducible from its seed.

    Parameters
    ----------
    values : sequence of float
        The possible delays in seconds (each >= 0).
    mode : {"same", "per-neighbour"}
        One draw per broadcast, or one per (broadcast, neighbour).
    """

    def __init__(self, values: Sequence[float], mode: str = "same"):
        v = as_matrix("delays.set", values, ndim=1)
        if np.any(v < 0):
            raise PetlabValueError(f"delays.set has a negative delay {v[v < 0][0]:g}; delays must be >= 0")
        self.values = v
        self.mode = as_choice("delays.mode", mode, ("same", "per-neighbour"))

    def draw_seconds(self, sender, receivers, step, rng):
        k = 1 if self.mode == "same" else len(receivers)
        idx = rng.integers(0, len(self.values), size=k)
        return np.broadcast_to(self.values[idx], (len(receivers),)).copy()

    @property
    def max_seconds(self) -> float:
        return float(self.values.max())

    def describe(self):
        return {"kind": "random", "set": self.values.tolist(), "mode": self.mode}


class TraceDelay(DelayModel):
    """User-supplied delays: ``func(sender, receivers, step, rng) -> seconds``.

    Parameters
    ----------
    func : callable
        Called as ``func(sender, receivers, step, rng)`` with 1-based agent numbers, as in
        the paper, ``step`` = μ and the run's generator; returns one delay in seconds per
        receiver (or one for all).
    max_seconds : float, optional
        Largest delay ``func`` returns, if known (the simulator checks it against
        ``delay_bound``).
    mode : {"per-neighbour", "same"}
        Recorded with the model; ``func`` decides what it returns.
    """

    def __init__(self, func: Callable, max_seconds: float | None = None, mode: str = "per-neighbour"):
        if not callable(func):
            raise PetlabTypeError(f"func must be a callable (sender, receivers, step, rng) -> seconds; got {type(func).__name__}")
        self.func = func
        self._max = float("inf") if max_seconds is None else as_scalar("max_seconds", max_seconds, low=0)
        self.mode = as_choice("mode", mode, ("same", "per-neighbour"))

    def draw_seconds(self, sender, receivers, step, rng):
        return self.func(sender + 1, np.asarray(receivers) + 1, step, rng)

    @property
    def max_seconds(self) -> float:
        return self._max

    def describe(self):
        return {"kind": "trace", "function": getattr(self.func, "__name__", repr(self.func))}

    @classmethod
    def from_sequence(cls, seconds, mode: str = "same") -> "TraceDelay":
        """Replay a recorded delay trace.

        The k-th draw (broadcasts in simulation order, agents in increasing order within a
        step) takes ``seconds[k]``; the trace must be long enough.

        Parameters
        ----------
        seconds : sequence of float
            The recorded delays (each >= 0).
        mode : {"same", "per-neighbour"}
            One entry per broadcast, or one per (broadcast, neighbour).

        Returns
        -------
        TraceDelay
        """
        trace = as_matrix("delay trace", seconds, ndim=1)
        if np.any(trace < 0):
            raise PetlabValueError("a delay trace must hold delays >= 0 (seconds)")
        mode = as_choice("delays.mode", mode, ("same", "per-neighbour"))
        state = {"k": 0}

        def replay(sender, receivers, step, rng):
            k = 1 if mode == "same" else len(receivers)
            if state["k"] + k > len(trace):
                raise PetlabValueError(
                    f"the delay trace has {len(trace)} entries, too few for broadcast of agent {sender} at step {step}"
                )
            vals = trace[state["k"]: state["k"] + k]
            state["k"] += k
            return np.broadcast_to(vals, (len(receivers),)).copy()

        replay.__name__ = f"trace[{len(trace)}]"
        return cls(replay, max_seconds=float(trace.max()), mode=mode)


def make_delay_model(spec) -> DelayModel:
    """The delay model a ``delays=`` argument names.

    Parameters
    ----------
    spec : DelayModel, None, float, sequence of float or callable
        A model; ``None`` or 0 (no delay); a number (fixed delay in seconds); a sequence
        (random from that set, :class:`RandomDelay`); a callable (:class:`TraceDelay`).

    Returns
    -------
    DelayModel
    """
    if spec is None:
        return NoDelay()
    if isinstance(spec, DelayModel):
        return spec
    if callable(spec):
        return TraceDelay(spec)
    if np.ndim(spec) == 0:
        v = as_scalar("delays", spec, low=0)
        return NoDelay() if v == 0 else FixedDelay(v)
    return RandomDelay(spec)
