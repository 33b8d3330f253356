"""The numbers every certificate shares (margins, floors, solver options) and the one SDP solve-and-status helper.

Every problem kind of :mod:`petlab.certificates.problems` solves through :func:`solve_sdp`, so the
solver's options (:data:`SOLVER_OPTIONS`), the warnings it may print and the reading of its status
(an inaccurate infeasibility is not an answer) are decided once.
"""

from __future__ import annotations

import warnings

from .._validate import as_choice

__all__ = ["RATE_FLOOR", "SOLVER_MARGIN", "VERIFY_RTOL", "C_ROUND_UP", "INTERSAMPLE_POINTS", "SOLVER_OPTIONS",
           "SOLVERS", "SIGMA_FLOOR", "SEARCH_RTOL", "RATE_START", "STATUSES", "solve_sdp", "check_solver"]

#: Smallest decay rate κ (1/s, λ = 1 − hκ) searched: below it a certificate says nothing useful.
RATE_FLOOR = 1e-3
#: Margin of the strict inequalities given to the solver, relative to each inequality's a-priori
#: scale (``t ≥ trace P ≥ ‖P‖`` a variable, ``t ≥ ‖P_m‖`` with delays):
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
#: Options passed to the solver by name (cvxpy's keyword arguments), per solver.  Empty: on the paper's example
#: Clarabel's defaults were as fast as any setting tried (qdldl instead of faer, one thread, no chordal
#: decomposition, no equilibration, no iterative refinement, tolerances 1e-7), within the machine's noise.
SOLVER_OPTIONS = {}
#: The SDP solvers a certificate may name.
SOLVERS = ("CLARABEL", "SCS")
#: :func:`petlab.max_sigma` gives up (``sigma_max`` None) when no σ down to this fraction of ``sigma_hi`` has a
#: certificate.
SIGMA_FLOOR = 1e-6
#: The rate search stops when the two inner points of its golden section give V_inf within this relative distance.
SEARCH_RTOL = 0.01
#: First rate tried (1/s): the search grows or shrinks it by 10 until it brackets the largest feasible rate.
RATE_START = 0.1
#: The outcomes of :func:`petlab.certify`.
STATUSES = ("certified", "infeasible", "inconclusive")


def check_solver(solver) -> str:
    """The solver's name, one of :data:`SOLVERS`.

    Parameters
    ----------
    solver : str
        What the user gave.

    Returns
    -------
    str
    """
    return as_choice("solver", solver, SOLVERS)


def solve_sdp(problem, solver: str) -> str:
    """Solve a compiled cvxpy problem with the named solver and read its status.

    Parameters
    ----------
    problem : cvxpy.Problem
        The SDP (its parameters already set).
    solver : str
        One of :data:`SOLVERS`; its :data:`SOLVER_OPTIONS` are passed.

    Returns
    -------
    str
        ``"optimal"`` (optimal, or optimal within the solver's reduced accuracy: the re-check decides),
        ``"infeasible"`` (certainly; an inaccurate infeasibility is a failure), or ``"failed: …"``.
    """
    import cvxpy as cp

    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            problem.solve(solver=solver, **SOLVER_OPTIONS.get(solver, {}))
    except cp.error.SolverError as exc:
        return f"failed: {exc}"
    st = problem.status
    if st == cp.INFEASIBLE:  # an inaccurate infeasibility is not an answer: "failed" (inconclusive)
        return "infeasible"
    if st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return "optimal"
    return f"failed: solver status {st}"
