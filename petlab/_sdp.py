"""What the certificates without and with delays share: the margins, the re-check's and the attack's answers, the bound between samples.

:mod:`petlab.certify` (without delays) and :mod:`petlab.delayed` (with) both import from here, so
that neither imports the other's internals (no import circle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["RATE_FLOOR", "SOLVER_MARGIN", "VERIFY_RTOL", "C_ROUND_UP", "INTERSAMPLE_POINTS", "Verification",
           "AttackReport", "intersample_factor"]

#: Smallest decay rate κ (1/s, λ = 1 − hκ) searched: below it a certificate says nothing useful.
RATE_FLOOR = 1e-3
#: Margin of the strict inequalities given to the solver, relative to each inequality's a-priori
#: scale (``t ≥ trace P ≥ ‖P‖`` a variable in :mod:`petlab.certify`, ``t ≥ ‖P_m‖`` in :mod:`petlab.delayed`):
#: ``L_S ⪯ −SOLVER_MARGIN·a_S·t·I`` with ``a_S = (‖Δ_S‖² + 2‖Δ_S‖)/h + κ``,
#: ``P ⪰ SOLVER_MARGIN·t·I``, ``P − C_ijᵀC_ij ⪰ SOLVER_MARGIN·t·I``: a hundred times the margin the
#: re-check asks for (:data:`VERIFY_RTOL`), so that the solver's own tolerance does not eat it.
SOLVER_MARGIN = 1e-7
#: Margin of the floating-point re-check, relative to each inequality's scale (the sum of the
#: norms of its terms): largest eigenvalue ≤ −VERIFY_RTOL·scale (far above rounding, ~1e-14).
VERIFY_RTOL = 1e-9
#: The constant c of a certificate is the smallest the multipliers admit times (1 + C_ROUND_UP).
C_ROUND_UP = 1e-12
#: Points of the grid of [0, h] on which the bound between samples is evaluated (then bounded in between).
INTERSAMPLE_POINTS = 65


@dataclass(frozen=True)
class Verification:
    """The floating-point re-check of a certificate (:func:`verify_certificate`).

    Attributes
    ----------
    ok : bool
        Every inequality holds with its margin.
    margins : dict
        See :attr:`Certificate.margins`.
    failures : tuple of str
        One line per inequality that does not hold.
    """

    ok: bool
    margins: dict
    failures: tuple


@dataclass(eq=False)
class AttackReport:
    """Simulations that try to break a certificate (:func:`attack_certificate`).

    Attributes
    ----------
    runs : int
        Simulated runs.
    steps : int
        Sampling periods per run.
    max_ratio : float
        Largest ``V(ξ_μ) / envelope`` over every run and instant μ ≥ 2 (≤ 1: the envelope held).
    max_pair_ratio : float
        Largest ``‖x_i(t) − x_j(t)‖² / (factor(τ)·envelope)`` over pairs, runs, instants and the
        points between samples.
    worst : dict
        The run and instant of ``max_ratio`` (initial state kind, size, μ).
    held : bool
        Both ratios ≤ 1 + 1e-9 (rounding).
    """

    runs: int
    steps: int
    max_ratio: float
    max_pair_ratio: float
    worst: dict
    held: bool


def intersample_factor(loop, P: np.ndarray) -> tuple:
    """``max_{τ∈[0,h]} max_{i<j} ‖C_ij(τ) P^{-1/2}‖²``, bounded from above (not only sampled).

    On a grid of :data:`INTERSAMPLE_POINTS` points the largest value is evaluated exactly; every τ
    lies within ``δ = h/(2(K−1))`` of a grid point and ``‖dC_ij/dτ P^{-1/2}‖ ≤ √2 e^{‖A‖h}
    (‖A‖ ‖X P^{-1/2}‖ + ‖B‖ ‖U P^{-1/2}‖)`` (X, U: ``x(t_{μ−1})`` and ``u(t_{μ−1})`` from ξ; the flow of
    eq:agents), so ``(√grid max + δ · that)²`` bounds the whole period.  Returns (grid max, bound).
    """
    w, v = np.linalg.eigh(P)
    Pmh = (v / np.sqrt(w)) @ v.T  # P^{-1/2}
    h, A, B = loop.h, loop.system.A, loop.system.B
    grid = 0.0
    n = loop.n
    for tau_s in np.linspace(0.0, h, INTERSAMPLE_POINTS):
        F = loop.flow_matrix(min(tau_s, h)) @ Pmh
        for i in range(loop.N):
            for j in range(i + 1, loop.N):
                grid = max(grid, float(np.linalg.norm(F[i * n:(i + 1) * n] - F[j * n:(j + 1) * n], 2)) ** 2)
    nA = float(np.linalg.norm(A, 2))
    slope = math.sqrt(2) * math.exp(nA * h) * (nA * float(np.linalg.norm(loop.x_prev @ Pmh, 2))
                                               + float(np.linalg.norm(B, 2)) * float(np.linalg.norm(loop.u_prev @ Pmh, 2)))
    delta = h / (2 * (INTERSAMPLE_POINTS - 1))
    return grid, (math.sqrt(grid) + delta * slope) ** 2
