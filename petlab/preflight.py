"""Checks made before a run: the sampled loop, derived counts, and memory.

Three questions are answered before any simulation work is done, each with one clear
:class:`~petlab.PetlabValueError` when the answer is no:

* **Does the sampled loop converge at all?**  With every agent broadcasting at every sample
  and no delay (the ``periodic`` baseline), eq:newinputs with ``y_ji = x_j`` gives
  ``u_i = c₁F Σ_j a_ij (x_i − x_j)``, i.e. ``u = c₁(ℒ ⊗ F)x``, and with eq:agents held over
  ``[t_μ, t_{μ+1})`` the closed loop is ``x⁺ = (I_N ⊗ G + ℒ ⊗ c₁ΓF) x`` with ``G = e^{Ah}``
  (eq:models) and Γ the zero-order-hold input matrix.  ℒ is symmetric, so in its eigenbasis
  the loop splits into one n × n block ``G + λ_k c₁ΓF`` per eigenvalue λ_k.  λ₁ = 0 is the
  consensus motion (G itself, not a disagreement); the disagreement converges iff every block
  with k ≥ 2 has spectral radius < 1.  When it does not, no event-triggered rule can do
  better than broadcasting at every sample, so every strategy diverges from consensus
  (:func:`sampled_loop`, :func:`require_stable_sampled_loop`).
* **Are the counts derived from floats sane?**  ``steps = ⌈T/h⌉`` and ``p = ⌈d/h⌉`` are
  checked for finiteness and size before any ``int()`` or allocation (:func:`check_count`).
* **Does what the run records fit in memory?**  :func:`check_memory` compares an estimate
  with a limit (by default :data:`MEMORY_FRACTION` of the memory the machine has available).

The simulator (``petlab.simulate``) and the configuration layer (``petlab.run_config``)
call these; they are public so that a notebook can ask the same questions directly.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_scalar
from .consensus import check_system
from .system import c2d_zoh

__all__ = [
    "SampledLoopReport",
    "sampled_loop",
    "largest_stable_sampling_period",
    "require_stable_sampled_loop",
    "divergence_hint",
    "check_count",
    "estimate_available_memory",
    "parse_memory_limit",
    "memory_limit_bytes",
    "check_memory",
    "format_bytes",
    "MEMORY_FRACTION",
    "MAX_STEPS",
    "MAX_DELAY_STEPS",
    "DENSE_SPECTRUM_MAX_N",
    "B_RANGE",
    "SPECTRUM_GRID_POINTS",
]

#: Default memory limit: this fraction of the memory available when the run starts
#: (``MemAvailable`` of ``/proc/meminfo``), leaving room for the rest of the machine and for
#: the copies that writing the results makes.
MEMORY_FRACTION = 0.5
#: Largest ``steps = ⌈T/h⌉`` accepted: 10¹⁰ sampling instants would take hours even in a
#: compiled kernel, so such a run is refused rather than left to hang.
MAX_STEPS = 10**10
#: Largest delay bound in sampling periods, ``p = ⌈d/h⌉``: the delay buffers and the powers
#: ``G^p`` of Theorem 3 grow with p; 10⁷ periods is far beyond any delay the paper studies.
MAX_DELAY_STEPS = 10**7
#: Accepted range of b of eq:kekz / eq:deltadel: b enters as ``(1 + b)²`` and ``(1 + 1/b)``, which
#: overflow a float for b beyond about 1e154 or below 1e-154; 1e-100 … 1e100 keeps a wide margin.
B_RANGE = (1e-100, 1e100)
#: Up to this many agents the Laplacian spectrum is computed densely (``Graph.laplacian_eigenvalues``,
#: which the design already needs for λ₂); above it λ₂ and λ_max come from sparse Lanczos estimates.
DENSE_SPECTRUM_MAX_N = 4000
#: Points of the grid of ``[λ₂, λ_max]`` checked when the spectrum is not computed densely.
SPECTRUM_GRID_POINTS = 2049
#: Relative tolerance of the ceilings in :func:`check_count` (the one of ``seconds_to_steps``:
#: 0.014 / 0.002 is 7 periods, not 8).
_CEIL_TOL = 1e-9


# -- the sampled loop ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SampledLoopReport:
    """Spectral radii of the periodic sampled loop, one per Laplacian eigenvalue (see :func:`sampled_loop`).

    Attributes
    ----------
    sampling_period : float
        h.
    c1 : float
        ``c₁ = 2c`` of eq:newinputs.
    method : {"dense", "grid"}
        ``"dense"``: ``lambdas`` are the distinct eigenvalues λ₂ … λ_N of ℒ (exact check).
        ``"grid"``: ``lambdas`` is a grid of ``[λ₂, λ_max]`` from sparse estimates of both ends.
    lambdas : (K,) ndarray
        The λ values checked, increasing.
    radii : (K,) ndarray
        ``ρ(G + λ c₁ΓF)`` for each of them.
    worst_lambda : float
        The λ with the largest spectral radius.
    worst_radius : float
        That spectral radius.
    stable : bool
        ``worst_radius < 1``: the disagreement of the periodic loop decays.
    """

    sampling_period: float
    c1: float
    method: str
    lambdas: np.ndarray
    radii: np.ndarray
    worst_lambda: float
    worst_radius: float
    stable: bool


def _mode_radii(G: np.ndarray, c1GF: np.ndarray, lambdas: np.ndarray) -> np.ndarray:
    """``ρ(G + λ c₁ΓF)`` for every λ (one batched eigenvalue call on the stack of blocks)."""
    with np.errstate(over="ignore", invalid="ignore"):  # reported just below
        blocks = G[None, :, :] + lambdas[:, None, None] * c1GF[None, :, :]
    if not np.all(np.isfinite(blocks)):
        raise PetlabValueError(
            "the sampled loop G + λ c₁ΓF overflows (entries of A, B, P, the gain c or sampling_period too large)"
        )
    return np.max(np.abs(np.linalg.eigvals(blocks)), axis=1)


def _disagreement_lambdas(graph) -> tuple[str, np.ndarray]:
    """The λ values of the disagreement modes to check, and how they were obtained."""
    if graph.N <= DENSE_SPECTRUM_MAX_N:
        lam = np.asarray(graph.laplacian_eigenvalues[1:], dtype=float)
        scale = max(float(lam[-1]), 1.0)
        # repeated eigenvalues (a ring has pairs) give the same block; check each once
        keep = np.r_[True, np.diff(lam) > 1e-12 * scale]
        return "dense", lam[keep]
    lam2, lmax = float(graph.lambda2), float(graph.lambda_max)
    return "grid", np.unique(np.r_[np.linspace(lam2, lmax, SPECTRUM_GRID_POINTS), lam2, lmax])


def _loop_matrices(system, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``G = e^{Ah}`` and ``c₁ΓF`` (eq:models, eq:newinputs, eq:F) for sampling period h."""
    G, Gamma = c2d_zoh(system.A, system.B, h)
    with np.errstate(over="ignore", invalid="ignore"):
        c1GF = system.c1 * Gamma @ system.F
    return G, c1GF


def sampled_loop(system, h: float) -> SampledLoopReport:
    """Spectral radius of every disagreement mode of the periodic sampled loop at sampling period h.

    With every agent broadcasting at every sample and no delay, eq:newinputs reads
    ``u_i(t_μ) = c₁F z_i``, ``z_i = Σ_j a_ij (x_i − x_j)``, and eq:agents over one sampling
    period gives ``x⁺ = (I_N ⊗ G + ℒ ⊗ c₁ΓF) x`` (``G = e^{Ah}`` of eq:models, Γ the
    zero-order-hold input matrix of :func:`~petlab.system.c2d_zoh`, ``F = −BᵀP`` of eq:F).
    Along the eigenvectors of the symmetric ℒ this is one n × n block ``G + λ_k c₁ΓF``
    per eigenvalue; the disagreement (k ≥ 2) decays iff each block has spectral radius < 1.

    Parameters
    ----------
    system : MultiAgentSystem
    h : float
        Sampling period, > 0.

    Returns
    -------
    SampledLoopReport

    Notes
    -----
    Which λ are checked:

    * ``N <=`` :data:`DENSE_SPECTRUM_MAX_N` (``method="dense"``): the distinct eigenvalues
      λ₂ … λ_N of ℒ from the dense ``eigvalsh`` the graph already computed for λ₂.  This is
      exact: ``stable`` is the stability of the periodic loop up to eigenvalue round-off.
    * larger N (``method="grid"``): λ₂ and λ_max from sparse Lanczos estimates
      (``Graph.lambda2``, ``Graph.lambda_max``) and :data:`SPECTRUM_GRID_POINTS` equally spaced
      points between them.  Every eigenvalue of ℒ lies in ``[λ₂, λ_max]`` and both ends are
      eigenvalues, so a radius ≥ 1 at an end is certain divergence; inside, the grid samples the
      continuous function ``ρ(λ)`` (a radius ≥ 1 at a grid point means any eigenvalue there
      diverges, and ``stable`` can miss an unstable window narrower than the grid spacing).  The
      usual failure (h too large for the gain) is worst at λ_max, an end point.
    """
    check_system(system)
    h = as_scalar("sampling_period", h, low=0, low_open=True)
    cache = system.__dict__.setdefault("_sampled_loop_reports", {})  # a design is immutable: once per h
    key = (h, DENSE_SPECTRUM_MAX_N, SPECTRUM_GRID_POINTS)
    if key not in cache:
        cache[key] = _sampled_loop(system, h)
    return cache[key]


def _sampled_loop(system, h: float) -> SampledLoopReport:
    method, lambdas = _disagreement_lambdas(system.graph)
    G, c1GF = _loop_matrices(system, h)
    radii = _mode_radii(G, c1GF, lambdas)
    k = int(np.argmax(radii))
    return SampledLoopReport(
        sampling_period=h, c1=float(system.c1), method=method, lambdas=lambdas, radii=radii,
        worst_lambda=float(lambdas[k]), worst_radius=float(radii[k]), stable=bool(radii[k] < 1),
    )


def _stable_at(system, lambdas: np.ndarray, h: float) -> bool:
    try:
        G, c1GF = _loop_matrices(system, h)
        return bool(np.max(_mode_radii(G, c1GF, lambdas)) < 1)
    except PetlabValueError:  # G overflowed: certainly not a stable loop
        return False


def largest_stable_sampling_period(system, h_hi: float, *, rtol: float = 1e-4) -> float:
    """Largest sampling period below ``h_hi`` for which the periodic loop of :func:`sampled_loop` is stable.

    Bisection between a stable period (found by halving ``h_hi``; as h → 0 the loop tends to the
    continuous protocol eq:ContInput with gain c₁, stable by Theorem 1) and ``h_hi``.

    Parameters
    ----------
    system : MultiAgentSystem
    h_hi : float
        An upper end, > 0 (typically a sampling period found unstable).
    rtol : float
        Relative width of the final bracket.

    Returns
    -------
    h_max : float
        ``h_hi`` itself when the loop is stable there.  Otherwise a period at which the loop is
        stable, with the loop unstable at ``h_max·(1 + rtol)``, and stable at 64 equally spaced
        periods in ``(0, h_max]`` (checked; if one of them is not, the search restarts below it,
        so the returned value is the first boundary seen from h = 0 on that grid).  Stability need
        not be monotone in h (an oscillatory A has pathological sampling periods), which is why
        the grid is checked rather than assumed.

    Raises
    ------
    PetlabValueError
        When no stable period is found down to ``h_hi·2⁻⁶⁰``.
    """
    check_system(system)
    h_hi = as_scalar("h_hi", h_hi, low=0, low_open=True)
    rtol = as_scalar("rtol", rtol, low=0, high=1, low_open=True, high_open=True)
    _, lambdas = _disagreement_lambdas(system.graph)
    if _stable_at(system, lambdas, h_hi):
        return h_hi
    for _ in range(8):  # each restart lowers h_hi to an unstable grid point; a handful is plenty
        lo = h_hi
        for _ in range(60):
            lo /= 2
            if _stable_at(system, lambdas, lo):
                break
        else:
            raise PetlabValueError(
                f"the periodic sampled loop is unstable for every sampling period tried down to {lo:.3g} "
                "(check A, B, P and c)"
            )
        hi = min(2 * lo, h_hi)
        while hi - lo > rtol * lo:
            mid = 0.5 * (lo + hi)
            if _stable_at(system, lambdas, mid):
                lo = mid
            else:
                hi = mid
        bad = [g for g in np.linspace(lo / 64, lo, 64) if not _stable_at(system, lambdas, g)]
        if not bad:
            return float(lo)
        h_hi = float(bad[0])
    raise PetlabValueError(
        f"the stability of the periodic sampled loop changes back and forth below sampling_period = {h_hi:.3g}; "
        "no largest stable period was found (check A for lightly damped or oscillatory modes)"
    )


def _floor_sig(x: float, digits: int = 3) -> str:
    """``x`` rounded down to ``digits`` significant digits, so that "stable for h < text" stays true."""
    e = math.floor(math.log10(x)) - digits + 1
    return f"{math.floor(x / 10.0**e) * 10.0**e:.{digits}g}"


def require_stable_sampled_loop(system, h: float, allow_unstable: bool = False) -> SampledLoopReport:
    """Refuse a sampling period at which even periodic sampling diverges (see :func:`sampled_loop`).

    Parameters
    ----------
    system : MultiAgentSystem
    h : float
        Sampling period.
    allow_unstable : bool
        Return the report without raising (``[run] allow_unstable = true``, ``--allow-unstable``:
        fault studies that want to watch the divergence).

    Returns
    -------
    SampledLoopReport

    Raises
    ------
    PetlabValueError
        One line naming ``sampling_period``, the worst mode (spectral radius and λ), the largest
        stable sampling period (:func:`largest_stable_sampling_period`) and ``c₁``.
    """
    if not isinstance(allow_unstable, (bool, np.bool_)):
        raise PetlabTypeError(f"allow_unstable must be true or false; got {allow_unstable!r}")
    rep = sampled_loop(system, h)
    if rep.stable or allow_unstable:
        return rep
    raise PetlabValueError(_unstable_loop_message(system, rep))


def _unstable_loop_message(system, rep: SampledLoopReport) -> str:
    h = rep.sampling_period
    try:
        h_max = f"it is stable for sampling_period < {_floor_sig(largest_stable_sampling_period(system, h))}"
    except PetlabValueError:
        h_max = "no stable sampling period was found"
    return (
        f"sampling_period = {h:g} is too large for this design: even periodic sampling diverges "
        f"(spectral radius {rep.worst_radius:.3g} at λ = {rep.worst_lambda:.4g}); {h_max} "
        f"(c₁ = {rep.c1:.3g}); lower sampling_period (or the gain c, P), or set [run] allow_unstable = true "
        "(--allow-unstable) to run anyway"
    )


def divergence_hint(system, h: float, *, faults=None, delay_bound: float | None = None) -> str:
    """A short clause naming the likely cause of a diverged run, for the simulator's overflow error.

    In order: the periodic sampled loop at h is unstable (:func:`sampled_loop`: the sampling
    period is too large for the gain c₁ and ``F = −BᵀP``); communication was lost or blacked out
    (``faults``); A is unstable and the event-triggered rule communicated too little (a threshold
    η too large) or the delays are too long for it; else the divergence is not explained by the
    zero-delay analysis (suspect the delays).

    Parameters
    ----------
    system : MultiAgentSystem
    h : float
        Sampling period of the run.
    faults : petlab.Faults, optional
        The run's injected faults.
    delay_bound : float, optional
        The run's delay bound d in seconds.

    Returns
    -------
    str
        E.g. ``"the sampled loop is unstable: even periodic sampling diverges at this sampling_period
        (spectral radius 3.05 at λ = 4; stable for sampling_period < 0.000986, c₁ = 507)"``.
    """
    try:
        rep = sampled_loop(system, h)
    except PetlabValueError as exc:
        return f"the sampled loop could not be analysed ({exc})"
    if not rep.stable:
        try:
            h_max = f"stable for sampling_period < {_floor_sig(largest_stable_sampling_period(system, h))}, "
        except PetlabValueError:
            h_max = ""
        return (
            "the sampled loop is unstable: even periodic sampling diverges at this sampling_period "
            f"(spectral radius {rep.worst_radius:.3g} at λ = {rep.worst_lambda:.4g}; {h_max}c₁ = {rep.c1:.3g})"
        )
    lost = faults is not None and (getattr(faults, "loss_probability", 0) > 0 or getattr(faults, "blackouts", ()))
    re_max = float(np.max(np.linalg.eigvals(system.A).real))
    if lost:
        return (
            f"loss of communication (faults: message loss or blackouts); the periodic loop itself is stable "
            f"(spectral radius {rep.worst_radius:.3g}) and A has max Re λ = {re_max:.3g}"
        )
    if re_max > 0:
        delay = f", or the delays (delay_bound = {delay_bound:g} s) are too long" if delay_bound else ""
        return (
            f"A is unstable (max Re λ(A) = {re_max:.3g}) and the agents communicated too little "
            f"(threshold eta too large{delay}); periodic sampling at this sampling_period is stable "
            f"(spectral radius {rep.worst_radius:.3g})"
        )
    return (
        "not the sampling period (periodic sampling is stable, spectral radius "
        f"{rep.worst_radius:.3g}) nor A (max Re λ(A) = {re_max:.3g}); suspect the delays"
    )


# -- counts ---------------------------------------------------------------------------------------
def check_count(name: str, value: float, *, max_value: float, hint: str = "") -> int:
    """``⌈value⌉`` as an int, after checking that ``value`` is finite, >= 0 and at most ``max_value``.

    For counts derived from floats, e.g. ``steps = ⌈T/h⌉`` or ``p = ⌈d/h⌉`` (Section V), before
    any ``int()`` or allocation: ``int(inf)`` raises OverflowError and ``np.empty(5e11)`` a
    MemoryError, neither naming the input.  The ceiling has the relative tolerance 1e-9 of
    :func:`~petlab.delays.seconds_to_steps` (0.014/0.002 gives 7).

    Parameters
    ----------
    name : str
        What the count is, as the user wrote it, e.g. ``"horizon / sampling_period"``.
    value : float
        The quotient before rounding.
    max_value : float
        Largest accepted count (e.g. :data:`MAX_STEPS`, :data:`MAX_DELAY_STEPS`).
    hint : str, optional
        Appended to the message (what to change).

    Returns
    -------
    int

    Raises
    ------
    PetlabValueError
        ``"horizon / sampling_period = 5e+10 is too large a count (at most 1e+10); ..."``.
    """
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise PetlabTypeError(f"{name} must be a number; got {value!r}") from None
    tail = f"; {hint}" if hint else ""
    if not math.isfinite(v):
        raise PetlabValueError(f"{name} = {v} is not a finite count{tail}")
    if v < 0:
        raise PetlabValueError(f"{name} = {v:g} is negative; a count must be >= 0{tail}")
    if v > max_value:
        raise PetlabValueError(f"{name} = {v:.3g} is too large a count (at most {max_value:.3g}){tail}")
    return int(math.ceil(v - _CEIL_TOL))


# -- memory ---------------------------------------------------------------------------------------
_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9, "gb": 10**9,
          "t": 10**12, "tb": 10**12, "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}


def estimate_available_memory() -> int | None:
    """Bytes of memory available to a new allocation, or None when it cannot be read.

    ``MemAvailable`` of ``/proc/meminfo`` (Linux: free memory plus reclaimable caches), else
    ``os.sysconf("SC_AVPHYS_PAGES") × SC_PAGE_SIZE`` (free pages only), else None.
    """
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def format_bytes(n: float) -> str:
    """``1.82 TiB``-style text of a byte count."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{n:.0f} B"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def parse_memory_limit(name: str, value) -> int | None:
    """A memory limit in bytes from a number of bytes or a string with a unit (``"2 GiB"``, ``"500MB"``).

    ``None`` means the default (:func:`memory_limit_bytes`).  Units: B, kB, MB, GB, TB (powers
    of 1000) and KiB, MiB, GiB, TiB (powers of 1024), case-insensitive.
    """
    if value is None:
        return None
    if isinstance(value, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", value)
        if not m or m.group(2).lower() not in _UNITS:
            raise PetlabValueError(
                f"{name} = {value!r} is not a memory size; write a number of bytes or a number with a unit "
                "(B, kB, MB, GB, TB, KiB, MiB, GiB, TiB), e.g. \"2 GiB\""
            )
        value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    v = as_scalar(name, value, low=0, low_open=True)
    if v > 2.0**62:
        raise PetlabValueError(f"{name} = {v:.3g} bytes is out of range; allowed: {name} <= 4.6e18 bytes")
    return int(v)


def memory_limit_bytes(limit=None) -> int:
    """The limit :func:`check_memory` applies: ``limit`` if given (bytes or ``"2 GiB"``), else
    :data:`MEMORY_FRACTION` of :func:`estimate_available_memory` (4 GiB when that is unknown)."""
    given = parse_memory_limit("memory_limit", limit)
    if given is not None:
        return given
    avail = estimate_available_memory()
    return int(MEMORY_FRACTION * avail) if avail else 4 * 2**30


_WAYS_OUT = (
    'record="summary" (keeps no per-step arrays)',
    "record every k-th sample (decimation)",
    "a shorter horizon or a larger sampling_period",
    "a higher memory_limit ([run] memory_limit, --memory-limit)",
)


def check_memory(estimated_bytes: float, *, limit_bytes=None, what: str = "this run",
                 ways_out: tuple | list | None = None) -> int:
    """Refuse work whose estimated memory exceeds the limit, before allocating it.

    Parameters
    ----------
    estimated_bytes : float
        The caller's estimate (e.g. steps × agents × recorded fields × 8 bytes).  May be
        ``inf`` (a count that overflowed), which is refused.
    limit_bytes : int, float, str or None
        Bytes, or a size with a unit (``"2 GiB"``, see :func:`parse_memory_limit`); ``None``:
        :data:`MEMORY_FRACTION` of the available memory (:func:`memory_limit_bytes`).
    what : str
        What needs the memory, for the message (``"recording 5e10 samples of 4 agents"``).
    ways_out : sequence of str, optional
        What the user can change; by default summary recording, decimation, a shorter horizon
        and a higher limit.

    Returns
    -------
    limit : int
        The limit applied, in bytes.

    Raises
    ------
    PetlabValueError
        ``"this run needs about 1.82 TiB, above the memory limit of 7.5 GiB (half the available
        memory); ways out: ..."``.
    """
    try:
        est = float(estimated_bytes)
    except (TypeError, ValueError, OverflowError):
        raise PetlabTypeError(f"estimated_bytes must be a number; got {estimated_bytes!r}") from None
    if math.isnan(est) or est < 0:
        raise PetlabValueError(f"estimated_bytes must be a number >= 0; got {est}")
    limit = memory_limit_bytes(limit_bytes)
    if est <= limit:
        return limit
    source = "memory_limit" if limit_bytes is not None else f"{MEMORY_FRACTION:g} of the available memory"
    need = format_bytes(est) if math.isfinite(est) else "more memory than can be counted"
    ways = "; ".join(_WAYS_OUT if ways_out is None else ways_out)
    raise PetlabValueError(
        f"{what} needs about {need}, above the memory limit of {format_bytes(limit)} ({source}); ways out: {ways}"
    )
