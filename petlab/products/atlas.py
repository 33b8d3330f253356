"""Where do Theorems 2 and 3 certify a finite η?  An atlas over systems and graphs.

The lower bounds on η (eq:eta, eq:etadel) are ``η > K_i V_M(η)`` with ``V_M = max{V(0), Nη/β}``,
so some η satisfies them iff the slope ``s = max_i K_i N/β < 1`` (:class:`petlab.bounds.EtaCondition`).
This module minimises s over every choice the paper leaves open and evaluates it over families
of systems (A, B) and graphs.

How the minimisation is organised
---------------------------------
* **h, d, b.**  Both right-hand sides contain the z̆ term, ``≥ 4c₁‖PBBᵀP‖λ_max(ℒ)²/λ_min(L̂)``,
  approached as ``h, d, b → 0`` (every other term vanishes there, in both readings), so the
  infimum of s over (h, d, b) is :func:`petlab.bounds.eta_slope_floor` exactly, and it is
  not attained.  For finite choices the slopes are also minimised on the grid
  :data:`H_GRID` × :data:`P_GRID` × :data:`B_GRID` (``d = p h``), as printed and corrected
  (:func:`petlab.bounds.eta_slopes`).
* **c, α, P.**  With β from :func:`petlab.bounds.beta_from_blocks` the floor separates into
  ``4N(λ_max/λ₂)³ · Φ(P, cλ₂)`` (:func:`petlab.bounds.slope_graph_factor`,
  :func:`petlab.bounds.slope_design_factor`): the graph enters through one number, the design
  through ``Φ``, which depends on (A, B, P, γ = cλ₂) only.  α enters only eq:LMI: a P is
  admissible iff ``PA + AᵀP − 2PBBᵀP < 0`` (then every ``0 < α < max_alpha(P)`` works).
* **A not Hurwitz** (an eigenvalue with Re ≥ 0): ``Φ ≥ κ(P) ≥ 1`` for every admissible P and
  γ, so ``s > 4N(λ_max/λ₂)³ ≥ 8``: no η exists, whatever the graph and the design.  The atlas
  minimises Φ by Nelder-Mead over (Cholesky factor of P, γ) from several starts (a documented
  local search: an upper bound on the infimum), and bounds it below by ``κ_LMI``, the smallest
  condition number of any P satisfying the closure of eq:LMI (one convex problem in
  ``W = P⁻¹``, :func:`lmi_condition_bound`), so ``4N(λ_max/λ₂)³κ_LMI ≤ s_min`` is certified
  up to the solver's tolerance.
* **A Hurwitz**: with ``P = εP₀`` (``AᵀP₀ + P₀A = −I``) eq:LMI holds for every ε > 0 and
  ``s = O(ε)``: the infimum is 0 and a finite η exists on every graph.  The atlas records
  a *witness*: the largest ε (bisection) with every finite-choice slope ≤ 1/2, its β, and
  β / (2|max Re λ(A)|), the certified decay rate of V relative to the rate at which V decays
  when nobody communicates (``x_i(t) = e^{At}x_i(0)``).

``python -m petlab.products.atlas`` (``make atlas``) writes ``data/atlas/atlas.csv`` and ``meta.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt

from .. import bounds
from .._validate import PetlabValueError
from ..design import LMI_MARGIN, max_alpha
from ..graph import Graph
from ..paths import in_repository, output_path
from ..precision import ROUNDOFF_TEXT, fmt_bound, rounded_tree, table_csv
from ..precision import fmt_g as _g
from ..precision import fmt_gl as _gl
from .claims import claim_group

__all__ = [
    "ATLAS_CSV",
    "ATLAS_META",
    "ATLAS_SEED",
    "H_GRID",
    "P_GRID",
    "B_GRID",
    "WITNESS_SLOPE",
    "GraphCase",
    "SystemCase",
    "graph_cases",
    "system_cases",
    "lmi_condition_bound",
    "minimise_design_factor",
    "SystemDesign",
    "design_system",
    "finite_slopes",
    "atlas_rows",
    "build_atlas",
    "write_atlas",
    "read_atlas",
    "atlas_summary",
    "atlas_claims",
    "CertifiedRun",
    "certified_run",
]

# where `make atlas` writes, relative to the repository (callers pass their paths)
ATLAS_CSV = Path("data", "atlas", "atlas.csv")
ATLAS_META = Path("data", "atlas", "meta.json")
ATLAS_SEED = 15
#: Sampling periods (s), delay multiples p = d/h and values of b of the finite-choice search.
H_GRID = (1e-4, 3e-4, 1e-3, 2e-3, 5e-3, 1e-2, 3e-2, 1e-1)
P_GRID = (1, 2, 3, 5, 7)
B_GRID = tuple(float(x) for x in np.logspace(-5, 2, 36))
#: The slope every finite-choice reading must stay below at a Hurwitz witness.
WITNESS_SLOPE = 0.5
#: max Re λ(A) below −HURWITZ_TOL counts as Hurwitz.
HURWITZ_TOL = 1e-9

A_PAPER = np.array([[0.2, -0.8], [0.26, 0.05]])
B_PAPER = np.array([[0.7], [-1.1]])
P_PAPER = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])


# -- the families ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GraphCase:
    """A connected graph reduced to what the slopes depend on."""

    family: str
    name: str
    N: int
    lambda2: float
    lambda_max: float
    max_degree: int
    rho_adjacency: float  # spectral radius of 𝒜 (λ̄ = ρ²‖PBBᵀP‖)
    edges: int

    @classmethod
    def from_graph(cls, family: str, name: str, g: Graph) -> "GraphCase":
        rho = float(np.max(np.abs(np.linalg.eigvalsh(g.adjacency))))
        return cls(family, name, g.N, float(g.lambda2), float(g.lambda_max), int(g.neighbor_counts.max()), rho,
                   int(len(g.edges)))


@dataclass(frozen=True)
class SystemCase:
    """An agent model (A, B), optionally with a given P (the paper's)."""

    family: str
    name: str
    A: np.ndarray
    B: np.ndarray
    P_given: np.ndarray | None = None

    @property
    def max_re_eig(self) -> float:
        return float(np.max(np.linalg.eigvals(self.A).real))

    @property
    def hurwitz(self) -> bool:
        return self.max_re_eig < -HURWITZ_TOL


def _adjacency_from_pairs(N, pairs) -> np.ndarray:
    adj = np.zeros((N, N))
    for i, j in pairs:
        adj[i, j] = adj[j, i] = 1.0
    return adj


def _connected(adj) -> bool:
    import scipy.sparse.csgraph as csgraph

    return csgraph.connected_components(adj, directed=False)[0] == 1


def graph_cases(seed: int = ATLAS_SEED) -> list[GraphCase]:
    """Path, ring, star and complete graphs for N = 2…50, Erdős–Rényi and random geometric graphs (seeded)."""
    out = []
    sizes = (2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 25, 30, 40, 50)
    for N in sizes:
        out.append(("path", f"path-{N}", _adjacency_from_pairs(N, [(i, i + 1) for i in range(N - 1)])))
        if N >= 3:
            out.append(("ring", f"ring-{N}", _adjacency_from_pairs(N, [(i, (i + 1) % N) for i in range(N)])))
            out.append(("star", f"star-{N}", _adjacency_from_pairs(N, [(0, i) for i in range(1, N)])))
            out.append(("complete", f"complete-{N}", np.ones((N, N)) - np.eye(N)))
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    for N in (6, 8, 10, 15, 20, 30, 40, 50):
        for k in range(2):
            pr = min(1.0, 1.5 * np.log(N) / N)
            while True:  # redraw until connected (the theorems assume a connected graph)
                upper = np.triu(rng.random((N, N)) < pr, 1)
                adj = (upper | upper.T).astype(float)
                if _connected(adj):
                    break
            out.append(("erdos-renyi", f"er-{N}-{k}", adj))
            r = 1.3 * np.sqrt(2 * np.log(N) / (np.pi * N))
            while True:
                pts = rng.random((N, 2))
                dist = np.linalg.norm(pts[:, None] - pts[None, :], axis=-1)
                adj = ((dist < r) & ~np.eye(N, dtype=bool)).astype(float)
                if _connected(adj):
                    break
            out.append(("geometric", f"geo-{N}-{k}", adj))
    return [GraphCase.from_graph(fam, name, Graph(adj)) for fam, name, adj in out]


def _controllable(A, B) -> bool:
    n = A.shape[0]
    C = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    sv = np.linalg.svd(C, compute_uv=False)
    return bool(sv[-1] > 1e-6 * sv[0]) if len(sv) >= n else False


def system_cases(seed: int = ATLAS_SEED) -> list[SystemCase]:
    """The paper's (A, B); single and double integrators; harmonic oscillators; the paper's A shifted
    to Hurwitz (a range of stability margins) and further unstable; random controllable (A, B) with
    n = 1…4, m = 1…n, raw and shifted to Hurwitz (seeded)."""
    I2 = np.eye(2)
    e2 = np.array([[0.0], [1.0]])
    out = [
        SystemCase("paper", "paper", A_PAPER, B_PAPER, P_PAPER),
        SystemCase("single-integrator", "single-integrator", np.zeros((1, 1)), np.ones((1, 1))),
        SystemCase("double-integrator", "double-integrator", np.array([[0.0, 1.0], [0.0, 0.0]]), e2),
    ]
    for w in (0.5, 1.0, 2.0, 5.0):
        out.append(SystemCase("oscillator", f"oscillator-w{w:g}", np.array([[0.0, w], [-w, 0.0]]), e2))
    a0 = float(np.max(np.linalg.eigvals(A_PAPER).real))
    for margin in (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0):
        out.append(SystemCase("hurwitz", f"paper-shift-margin{margin:g}", A_PAPER - (a0 + margin) * I2, B_PAPER))
    for extra in (0.1, 0.3, 1.0, 3.0):
        out.append(SystemCase("unstable", f"paper-plus{extra:g}", A_PAPER + extra * I2, B_PAPER))
    out.append(SystemCase("unstable", "real-unstable-1-2", np.diag([1.0, 2.0]), np.ones((2, 1))))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    for n in range(1, 5):
        for m in range(1, n + 1):
            for k in range(6):
                while True:
                    A = rng.standard_normal((n, n)) / np.sqrt(n)
                    B = rng.standard_normal((n, m))
                    if _controllable(A, B):
                        break
                if k < 3:
                    out.append(SystemCase("random", f"random-n{n}m{m}-{k}", A, B))
                else:  # shifted so that max Re λ(A) = −margin, margin log-uniform in [0.01, 1]
                    margin = float(10 ** rng.uniform(-2, 0))
                    shift = float(np.max(np.linalg.eigvals(A).real)) + margin
                    out.append(SystemCase("random-hurwitz", f"random-hurwitz-n{n}m{m}-{k}", A - shift * np.eye(n), B))
    return out


# -- the design: P, c (γ = cλ₂), α -----------------------------------------------------------------
def _lmi_admissible(A, B, P) -> bool:
    """eq:LMI holds for some α > 0 iff ``PA + AᵀP − 2PBBᵀP < 0``."""
    S = P @ A + A.T @ P - 2 * P @ B @ B.T @ P
    return bool(np.linalg.eigvalsh((S + S.T) / 2)[-1] < 0)


def lmi_condition_bound(A, B, *, margin: float = 0.0, solver: str = "CLARABEL") -> tuple[float, np.ndarray | None]:
    """Smallest condition number ``κ(P)`` over P satisfying eq:LMI (its closure when ``margin = 0``).

    In ``W = P⁻¹`` eq:LMI reads ``AW + WAᵀ − 2BBᵀ + 2αW < 0``; its feasible set (α → 0) is
    convex and closed under ``W → sW`` for ``0 < s ≤ 1`` (P → P/s), which keeps κ; so every
    admissible P has a multiple with ``W ⪯ I``, and ``max t`` subject to
    ``tI ⪯ W ⪯ I``, ``AW + WAᵀ − 2BBᵀ ⪯ −margin·I`` gives ``min κ = 1/t`` (cvxpy).

    ``margin = 0`` relaxes the strict inequality, so the value is a lower bound on κ(P) of
    every admissible P (up to the solver's tolerance); ``margin > 0`` returns an admissible P.
    Returns ``(κ, P)`` (``(inf, None)`` when the solver finds nothing).
    """
    import cvxpy as cp

    n = A.shape[0]
    W = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    lhs = A @ W + W @ A.T - 2 * B @ B.T
    cons = [W << np.eye(n), W >> t * np.eye(n), t >= 0, (lhs + lhs.T) / 2 << -margin * np.eye(n)]
    prob = cp.Problem(cp.Maximize(t), cons)
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError:
        return float("inf"), None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or t.value is None or t.value <= 0:
        return float("inf"), None
    Wv = (W.value + W.value.T) / 2
    if np.linalg.eigvalsh(Wv)[0] <= 0:
        return 1.0 / float(t.value), None
    P = np.linalg.inv(Wv)
    return 1.0 / float(t.value), (P + P.T) / 2


def _unpack(theta, n):
    L = np.zeros((n, n))
    L[np.tril_indices(n)] = theta[:-1]
    L[np.diag_indices(n)] = np.exp(L[np.diag_indices(n)])
    return L @ L.T, 1.0 + theta[-1] ** 2  # P, γ ≥ 1


def _pack(P, gamma) -> np.ndarray:
    L = np.linalg.cholesky(P)
    L[np.diag_indices(len(P))] = np.log(np.diag(L))
    return np.append(L[np.tril_indices(len(P))], np.sqrt(max(gamma - 1.0, 0.0)))


def _log_phi(theta, A, B, BBt):
    # log Φ(P, γ) of petlab.bounds.slope_design_factor, with the eq:LMI test, in one batched eigvalsh
    P, gamma = _unpack(theta, A.shape[0])
    PA = P @ A
    S = PA + PA.T
    Q = P @ BBt @ P
    Q = (Q + Q.T) / 2
    w = np.linalg.eigvalsh(np.stack([S - 2 * Q, 2 * gamma * Q - S, Q, P]))
    if w[0, -1] >= 0 or w[1, 0] <= 0 or w[3, 0] <= 0:
        return 1e3  # eq:LMI fails for every α > 0
    return float(np.log(2 * gamma * w[2, -1] * w[3, -1] / (w[3, 0] * w[1, 0])))


def _riccati_P(A, B, q: float, alpha: float = 1e-3):
    """``P`` with ``PA + AᵀP − 2PBBᵀP + 2αP = −qI`` (``scipy.linalg.solve_continuous_are``)."""
    n, m = B.shape
    P = sla.solve_continuous_are(A + alpha * np.eye(n), B, q * np.eye(n), np.eye(m) / 2)
    return (P + P.T) / 2


def minimise_design_factor(A, B, starts, *, maxiter: int = 2000) -> tuple[np.ndarray, float, float]:
    """Minimise ``Φ(P, γ)`` (:func:`petlab.bounds.slope_design_factor`) over admissible P and γ ≥ 1.

    Nelder-Mead on ``(log-Cholesky factor of P, sqrt(γ − 1))`` from each start ``(P, γ)``;
    inadmissible points (eq:LMI fails) are rejected.  A local search: the value returned is
    an upper bound on the infimum (attained by the returned design).  Returns ``(P, γ, Φ)``.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    BBt = B @ B.T
    best = (None, None, np.inf)
    for P0, g0 in starts:
        x0 = _pack(P0, g0)
        if _log_phi(x0, A, B, BBt) >= 1e3:
            continue
        res = sopt.minimize(_log_phi, x0, args=(A, B, BBt), method="Nelder-Mead",
                            options={"maxiter": maxiter, "maxfev": maxiter, "xatol": 1e-7, "fatol": 1e-10})
        P, g = _unpack(res.x, A.shape[0])
        phi = bounds.slope_design_factor(A, B, P, g)
        if _lmi_admissible(A, B, P) and phi < best[2]:
            best = (P, g, float(phi))
    if best[0] is None:
        raise PetlabValueError("no start satisfies eq:LMI; is (A, B) controllable?")
    return best


@dataclass
class SystemDesign:
    """The graph-independent part of a system's atlas rows."""

    case: SystemCase
    hurwitz: bool
    max_re_eig: float
    kappa_lmi: float  # lower bound on κ(P) over eq:LMI (inf when not computed)
    P: np.ndarray  # minimiser of Φ (not Hurwitz) or the Lyapunov shape P₀ (Hurwitz, λ_min = 1)
    gamma: float
    phi: float  # Φ at (P, γ); 0 for Hurwitz (the infimum)
    norms: bounds.SlopeNorms
    norms_given: bounds.SlopeNorms | None
    seconds: float


def design_system(case: SystemCase) -> SystemDesign:
    """Minimise the design factor Φ for ``case`` (see the module docstring) and tabulate its norms."""
    t0 = time.perf_counter()
    A, B = np.asarray(case.A, float), np.asarray(case.B, float)
    n = A.shape[0]
    hur = case.hurwitz
    kappa_lb, _ = lmi_condition_bound(A, B, margin=0.0)
    if hur:
        P0 = sla.solve_continuous_lyapunov(A.T, -np.eye(n))
        P0 = (P0 + P0.T) / 2
        P, gamma, phi = P0 / np.linalg.eigvalsh(P0)[0], 1.0, 0.0
    else:
        starts = []
        _, Pc = lmi_condition_bound(A, B, margin=LMI_MARGIN)
        for cand in ([Pc] if Pc is not None else []) + [_riccati_P(A, B, q) for q in (1e-2, 1.0)] + (
                [np.asarray(case.P_given, float)] if case.P_given is not None else []):
            if _lmi_admissible(A, B, cand):
                starts.append((cand, 1.0))
        P, gamma, phi = minimise_design_factor(A, B, starts)
    norms = bounds.slope_norms(A, B, P, H_GRID, P_GRID)
    ng = bounds.slope_norms(A, B, case.P_given, H_GRID, P_GRID) if case.P_given is not None else None
    return SystemDesign(case, hur, case.max_re_eig, kappa_lb, P, gamma, phi, norms, ng, time.perf_counter() - t0)


# -- the slopes of one (system, graph) -----------------------------------------------------------------
_READINGS = (("eta", "printed"), ("eta", "corrected"), ("etadel", "printed"), ("etadel", "corrected"))


def finite_slopes(A, B, P, norms: bounds.SlopeNorms, c: float, g: GraphCase) -> dict:
    """Smallest slope of eq:eta / eq:etadel, as printed and corrected, on the grid (h, p, b) at (P, c).

    Returns ``{(equation, reading): (slope, h, p, b)}`` (``p = 0`` for eq:eta) and ``"beta"``.
    """
    beta = bounds.beta_from_blocks(A, B, P, c, g.lambda2, g.lambda_max)
    out = {"beta": beta}
    if not np.isfinite(beta):
        return out
    for corrected in (False, True):
        s2, s3 = bounds.eta_slopes(norms, B_GRID, c=c, beta=beta, N=g.N, lambda2=g.lambda2, lambda_max=g.lambda_max,
                                   max_degree=g.max_degree, rho_adjacency=g.rho_adjacency, corrected=corrected)
        reading = "corrected" if corrected else "printed"
        i, k = np.unravel_index(int(np.argmin(s2)), s2.shape)
        out[("eta", reading)] = (float(s2[i, k]), H_GRID[i], 0, B_GRID[k])
        i, j, k = np.unravel_index(int(np.argmin(s3)), s3.shape)
        out[("etadel", reading)] = (float(s3[i, j, k]), H_GRID[i], P_GRID[j], B_GRID[k])
    return out


def _worst_finite(A, B, P, norms, c, g) -> float:
    fs = finite_slopes(A, B, P, norms, c, g)
    return max(fs[r][0] for r in _READINGS) if np.isfinite(fs["beta"]) else float("inf")


def _hurwitz_witness(d: SystemDesign, g: GraphCase, c: float) -> float:
    """Largest scale ε of P₀ (bisection in log ε) with every finite-choice slope ≤ WITNESS_SLOPE."""
    A, B = d.case.A, d.case.B
    lo, hi = -120.0, 10.0  # log ε; s = O(ε), so ε = e^-120 is far inside
    f = lambda le: _worst_finite(A, B, np.exp(le) * d.P, d.norms.scaled(np.exp(le)), c, g)  # noqa: E731
    if f(lo) > WITNESS_SLOPE:
        return float("nan")
    if f(hi) <= WITNESS_SLOPE:
        return float(np.exp(hi))
    for _ in range(32):  # log ε to 130/2^32
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if f(mid) <= WITNESS_SLOPE else (lo, mid)
    return float(np.exp(lo))


def _fmt_decayed(v: float) -> str:
    """A squared disagreement that may have decayed to nothing: below :data:`ROUNDOFF_TEXT` only its bound is known."""
    return fmt_bound(v, ROUNDOFF_TEXT) if v < ROUNDOFF_TEXT else _g(v, 3)


def _fmt_matrix(P) -> str:
    """P as a JSON list of rows, rounded as the other columns (:func:`petlab.precision.rounded`)."""
    return json.dumps(rounded_tree(np.asarray(P, float)))


def atlas_rows(design: SystemDesign, graphs: list[GraphCase]) -> list[dict]:
    """One atlas row per graph for a designed system (see ``data/README.md`` for the columns)."""
    case, A, B = design.case, design.case.A, design.case.B
    n, m = B.shape
    rows = []
    for g in graphs:
        gf = float(bounds.slope_graph_factor(g.N, g.lambda2, g.lambda_max))
        c = design.gamma / g.lambda2
        if design.hurwitz:
            eps = _hurwitz_witness(design, g, c)
            if not np.isfinite(eps):
                raise PetlabValueError(f"{case.name} on {g.name}: no witness scale found down to e^-120")
            P, norms = eps * design.P, design.norms.scaled(eps)
            slope_min, slope_lower, slope_free = 0.0, 0.0, 0.0
        else:
            eps, P, norms = 1.0, design.P, design.norms
            slope_min = gf * design.phi
            slope_lower, slope_free = gf * design.kappa_lmi, gf
        fs = finite_slopes(A, B, P, norms, c, g)
        if case.P_given is not None:  # the paper's own P and c = 1/λ₂ compete on the same grid
            fg = finite_slopes(A, B, case.P_given, design.norms_given, 1.0 / g.lambda2, g)
            for r in _READINGS:
                if fg[r][0] < fs[r][0]:
                    fs[r] = fg[r]
        beta = fs["beta"]
        wP = np.linalg.eigvalsh(P)
        q = float(np.linalg.eigvalsh(P @ B @ B.T @ P)[-1])
        a = design.max_re_eig
        row = {
            "family": case.family, "system": case.name, "n": n, "m": m, "graph_family": g.family, "graph": g.name,
            "N": g.N, "edges": g.edges, "max_degree": g.max_degree, "max_re_eig_A": a, "hurwitz": design.hurwitz,
            "lambda2": g.lambda2, "lambda_max": g.lambda_max, "lambda_ratio": g.lambda_max / g.lambda2,
            "graph_factor": gf, "kappa_lmi_lower": design.kappa_lmi, "design_factor": design.phi,
            "c": c, "gamma": design.gamma, "alpha_max": max_alpha(P, A, B), "lambda_min_P": float(wP[0]),
            "kappa_P": float(wP[-1] / wP[0]), "P": _fmt_matrix(P), "P_scale": eps, "beta": beta,
            "floor_at_design": gf * bounds.slope_design_factor(A, B, P, design.gamma),
            "slope_min": slope_min, "slope_lower_bound": slope_lower, "slope_P_free_bound": slope_free,
        }
        for eq, reading in _READINGS:
            s, h, p, b = fs[(eq, reading)]
            key = f"{eq}_{reading}"
            row.update({f"slope_{key}": s, f"h_{key}": h, f"b_{key}": b})
            if eq == "etadel":
                row[f"p_{key}"] = p
        row["eta_exists"] = bool(slope_min < 1)
        row["eta_exists_finite"] = bool(min(row[f"slope_{e}_{r}"] for e, r in _READINGS) < 1)
        if design.hurwitz:  # certified rate of V relative to no communication, and the coupling's share
            row["beta_over_open_loop"] = beta / (2 * abs(a))
            row["coupling_ratio"] = design.gamma * q / (abs(a) * float(wP[-1]))
        else:
            row["beta_over_open_loop"] = float("nan")
            row["coupling_ratio"] = float("nan")
        rows.append(row)
    return rows


def _system_task(args) -> tuple[list[dict], float]:
    case, graphs = args
    t0 = time.process_time()
    rows = atlas_rows(design_system(case), graphs)
    return rows, time.process_time() - t0  # CPU seconds of this worker


def build_atlas(seed: int = ATLAS_SEED, *, workers: int | None = None, scheduler=None, systems=None, graphs=None,
                progress: bool = False):
    """Evaluate every (system, graph) pair; returns ``(DataFrame, seconds per system)``.

    One task per system (its design is graph-independent), run by :func:`petlab.parallel.map_cases`
    in local processes or on a dask scheduler; rows in a fixed order whatever ran them.  With
    ``progress`` a tqdm bar counts the systems done (they are then handed out in rounds of one per
    worker, so that the bar moves; quiet by default, so in tests and notebooks).
    """
    import pandas as pd

    from ..parallel import default_workers, map_cases

    systems = system_cases(seed) if systems is None else systems
    graphs = graph_cases(seed) if graphs is None else graphs
    tasks = [(s, graphs) for s in systems]
    if not progress:
        out = map_cases(_system_task, tasks, workers=workers, scheduler=scheduler)
    else:
        from tqdm.auto import tqdm

        step = 4 * (default_workers() if workers is None else max(1, int(workers)))
        out = []
        with tqdm(total=len(tasks), desc="atlas", unit="system", mininterval=0.5) as bar:
            for k in range(0, len(tasks), step):
                out += map_cases(_system_task, tasks[k:k + step], workers=workers, scheduler=scheduler)
                bar.update(len(tasks[k:k + step]))
    rows = [r for rs, _ in out for r in rs]
    df = pd.DataFrame(rows)
    df.insert(0, "case", np.arange(1, len(df) + 1))
    return df, [sec for _, sec in out]


def write_atlas(df, path, meta_path, extra_meta: dict | None = None) -> dict:
    """Write the atlas CSV (floats with :data:`petlab.precision.SIGNIFICANT` digits) and its meta.json."""
    from ..io import package_versions, write_bytes_atomic

    data = table_csv(df)
    write_bytes_atomic(path, data)
    meta = {
        "file": "data/atlas/atlas.csv", "sha256": hashlib.sha256(data).hexdigest(), "rows": int(len(df)),
        "made_by": "python -m petlab.products.atlas (make atlas)", "seed": ATLAS_SEED,
        "grid": {"h": list(H_GRID), "p": list(P_GRID), "b": "logspace(-5, 2, 36)"},
        "versions": {k: v for k, v in package_versions().items() if v is not None}, **(extra_meta or {}),
    }
    write_bytes_atomic(meta_path, (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())
    return meta


def read_atlas(path=None):
    """The atlas as a DataFrame (default: the committed one, in the checkout around the current folder)."""
    import pandas as pd

    return pd.read_csv(in_repository(ATLAS_CSV) if path is None else path)


# -- what the atlas says -----------------------------------------------------------------------------
def atlas_summary(df) -> dict:
    """The numbers the notebook and the report state."""
    nh = df[~df.hurwitz]
    hu = df[df.hurwitz]
    return {
        "rows": int(len(df)), "systems": int(df.system.nunique()), "graphs": int(df.graph.nunique()),
        "non_hurwitz_rows": int(len(nh)), "hurwitz_rows": int(len(hu)),
        "non_hurwitz_feasible": int(nh.eta_exists.sum()), "non_hurwitz_finite_feasible": int(nh.eta_exists_finite.sum()),
        "non_hurwitz_min_slope": float(nh.slope_min.min()) if len(nh) else float("nan"),
        "non_hurwitz_min_design_factor": float(nh.design_factor.min()) if len(nh) else float("nan"),
        "hurwitz_feasible": int(hu.eta_exists.sum()), "hurwitz_finite_feasible": int(hu.eta_exists_finite.sum()),
        "hurwitz_max_beta_ratio": float(hu.beta_over_open_loop.max()) if len(hu) else float("nan"),
        "hurwitz_max_coupling_ratio": float(hu.coupling_ratio.max()) if len(hu) else float("nan"),
        "bound_violations": int((df.slope_P_free_bound > df.slope_min * (1 + 1e-6)).sum()
                                + (df.slope_lower_bound > df.slope_min * (1 + 1e-5)).sum()),
        "paper_slope_min": float(df[(df.system == "paper") & (df.graph == "path-4")].slope_min.iloc[0]),
        "paper_design_factor": float(df[df.system == "paper"].design_factor.iloc[0]),
    }


def atlas_claims(df=None, certified: "CertifiedRun | None" = None) -> list[tuple[str, ...]]:
    """Rows for the reproduction report: ``(key, claim, where, paper, reproduced, status, explanation)``."""
    df = read_atlas() if df is None else df
    s = atlas_summary(df)
    nh_ok, nh_all = s["non_hurwitz_feasible"], s["non_hurwitz_rows"]
    # the paper claims an η for general linear dynamics: every non-Hurwitz case (the paper's own A is one) must admit one
    nh_status = "match" if nh_ok == nh_all else "differs" if nh_ok == 0 else "depends on the system"
    nh_why = ("proved: if A has an eigenvalue with Re λ ≥ 0, the slope exceeds 4N(λ_max/λ₂)³κ(P) ≥ 8 for every P "
              "satisfying eq:LMI, c, α, h, d, b (notebook 12); the atlas minimises the rest" if nh_ok == 0 else
              f"the atlas finds an η on {nh_ok} of the {nh_all} non-Hurwitz cases, which the lower bound "
              "4N(λ_max/λ₂)³κ(P) ≥ 8 on the slope rules out (notebook 12): see the bound row")
    rows = [
        ("atlas_non_hurwitz", "some η satisfies eq:eta / eq:etadel for A not Hurwitz (any graph, any free choice)",
         "eq:eta, eq:etadel (atlas, data/atlas/atlas.csv)",
         "general linear dynamics, single and double integrators included (Remark after th:Decent); η = 10.85 "
         "computed for the unstable example",
         f"{nh_ok} of {nh_all} (system, graph) cases; smallest minimised slope "
         f"{_g(s['non_hurwitz_min_slope'])}; on the paper's A and graph {_g(s['paper_slope_min'])}",
         nh_status, nh_why),
        ("atlas_hurwitz", "some η satisfies eq:eta / eq:etadel for Hurwitz A", "eq:eta, eq:etadel (atlas)",
         "general linear dynamics (Remark after th:Decent)", f"{s['hurwitz_finite_feasible']} of {s['hurwitz_rows']} cases at finite h, d, b "
         f"(the slope is O(ε) for P = εP₀)", "match" if s["hurwitz_finite_feasible"] == s["hurwitz_rows"] else "differs",
         f"only by shrinking P (and the gain F = −BᵀP); at every witness the certified decay rate β of V is at most "
         f"{_g(s['hurwitz_max_beta_ratio'], 3)} × the rate 2|max Re λ(A)| at which V decays with no communication"),
        ("atlas_bound", "s ≥ 4c₁‖PBBᵀP‖λ_max(ℒ)²N/(λ_min(L̂)β) never exceeds the minimised slope",
         "eq:eta, eq:etadel", "—", f"{s['bound_violations']} violations over {s['rows']} rows",
         "match" if s["bound_violations"] == 0 else "differs",
         "checked per row: 4N(λ_max/λ₂)³ (not Hurwitz) and 4N(λ_max/λ₂)³κ_LMI ≤ minimised slope"),
    ]
    if certified is not None:
        rows += certified.claims()
    return rows


@claim_group("atlas", statuses=("match", "differs", "depends on the system"))
def _atlas_report_rows(ctx):
    """The report's rows on the atlas and its certified run (none without ``atlas_rows`` or the table)."""
    table = output_path(ATLAS_CSV)
    if not ctx.atlas_rows or table is None or not table.exists():
        return None
    return atlas_claims(certified=certified_run(horizon=ctx.cfg.horizon))


# -- a certified run ----------------------------------------------------------------------------------
@dataclass
class CertifiedRun:
    """A Hurwitz case with s < 1, simulated with the printed rules of Theorems 2 and 3."""

    name: str
    system: object
    x0: np.ndarray
    h: float
    d: float
    b: float
    eta: float
    slopes: dict
    results: dict  # strategy -> SimulationResult
    checks: dict  # strategy -> ConsensusCheck
    open_loop_disagreement: float  # max ‖x_i − x_j‖ at T with no communication at all
    max_re_eig: float

    def claims(self) -> list[tuple[str, ...]]:
        out = []
        for strat, res in self.results.items():
            chk = self.checks[strat]
            bound = self.d if strat == "theorem3" else self.h
            mie = res.min_inter_event_time
            label = "eq:tkdelay" if strat == "theorem3" else "eq:tk"
            out.append((f"cert_tk_{strat}", f"certified run ({self.name}, {strat}): inter-event times > "
                        + ("d" if strat == "theorem3" else "h"), label, f"> {_g(bound)} s",
                        (f"min {_gl(mie, 3)} s" if np.any(np.isfinite(mie)) else
                         "no broadcast after the initial exchange at t = 0 (no interval to measure)")
                        + f"; broadcasts {res.broadcast_counts.tolist()}",
                        "match" if np.all(mie > bound) else "differs",
                        f"η = {_g(self.eta)} satisfies eq:eta and eq:etadel in both readings (slopes "
                        f"{', '.join(_g(v, 3) for v in self.slopes.values())})"))
            out.append((f"cert_V_{strat}", f"certified run ({self.name}, {strat}): V(t) under eq:Voft", "eq:Voft",
                        "V(t) ≤ (V(0) − Nη/β)e^{−βt} + Nη/β", f"max V/envelope {_g(chk.max_V_ratio, 3)} over "
                        f"{len(chk.t)} instants", "match" if chk.V_under_envelope else "differs",
                        "intersample instants included"))
            lim_ok = bool(chk.sq_disagreement[-1] <= chk.limit_bound) and chk.max_adjacent_ratio <= 1 + 1e-9
            out.append((f"cert_dis_{strat}", f"certified run ({self.name}, {strat}): lim ‖x_i − x_j‖² ≤ Nη/(βλ_min(P))",
                        "eq:disagreement", f"bound {_g(chk.limit_bound)}",
                        f"all pairs at T = {_g(res.t[-1])} s: {_fmt_decayed(chk.sq_disagreement[-1])}; neighbours at every t: "
                        f"max ‖x_i − x_j‖²λ_min(P)/envelope {_g(chk.max_adjacent_ratio, 3)}; all pairs at every t: max "
                        f"ratio to the bound {_g(chk.max_limit_ratio, 3)}", "match" if lim_ok else "differs",
                        f"A is Hurwitz (max Re λ = {_g(self.max_re_eig)}): with no communication at all the "
                        f"disagreement at T is {_g(self.open_loop_disagreement, 3)}; non-neighbours may exceed the bound "
                        "at t = 0 (see the row on any two agents)"))
        return out


def certified_run(margin: float = 1.0, *, horizon: float = 20.0, h: float = 0.002, d: float = 0.014,
                  seed: int = 0) -> CertifiedRun:
    """The paper's example with A shifted to ``max Re λ(A) = −margin``, certified and simulated.

    Same B, graph (path of 4), x(0), h = 0.002 s and d = 0.014 s as Section VI, delays random from
    {0.010, 0.012, 0.014} s; P = εP₀ (``AᵀP₀ + P₀A = −I``) with the largest ε for which the
    four slopes (eq:eta, eq:etadel; printed, corrected) at these h, d and the best b of
    :data:`B_GRID` are ≤ WITNESS_SLOPE, c = 1/λ₂, and ``η = 2βV(0)/N`` (so ``V_M = Nη/β`` and
    ``η > K_iV_M`` holds because the slopes are < 1).
    """
    from ..config import load_paper_example
    from ..consensus import MultiAgentSystem
    from ..simulate import simulate

    cfg = load_paper_example()
    graph = cfg.graph()
    A = A_PAPER - (float(np.max(np.linalg.eigvals(A_PAPER).real)) + margin) * np.eye(2)
    B = B_PAPER
    P0 = sla.solve_continuous_lyapunov(A.T, -np.eye(2))
    P0 = (P0 + P0.T) / 2
    P0 = P0 / np.linalg.eigvalsh(P0)[0]
    g = GraphCase.from_graph("path", "path-4", graph)
    c = 1.0 / g.lambda2
    p = int(round(d / h))
    base = bounds.slope_norms(A, B, P0, [h], [p])

    def worst(le):
        eps = np.exp(le)
        beta = bounds.beta_from_blocks(A, B, eps * P0, c, g.lambda2, g.lambda_max)
        vals = []
        for corr in (False, True):
            s2, s3 = bounds.eta_slopes(base.scaled(eps), B_GRID, c=c, beta=beta, N=g.N, lambda2=g.lambda2,
                                       lambda_max=g.lambda_max, max_degree=g.max_degree,
                                       rho_adjacency=g.rho_adjacency, corrected=corr)
            vals.append(np.maximum(s2[0], s3[0, 0]))
        return np.max(vals, axis=0)  # per b: the worst of the four readings

    lo, hi = -40.0, 10.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if worst(mid).min() <= WITNESS_SLOPE else (lo, mid)
    eps = float(np.exp(lo))
    kb = int(np.argmin(worst(lo)))
    b = B_GRID[kb]
    system = MultiAgentSystem((A, B), graph, P=eps * P0, c=c)
    x0 = cfg.x0
    V0 = bounds.V0(system, x0)
    eta = 2 * system.beta * V0 / system.N
    c2 = bounds.eta_condition_theorem2(system, x0, h, b)
    c3 = bounds.eta_condition_theorem3(system, x0, h, d, b)
    c3l = bounds.eta_condition_theorem3(system, x0, h, d, b, include_lambda_bar=True)
    slopes = {"eq:eta": c2.slope, "eq:etadel": c3.slope, "eq:etadel with λ̄": c3l.slope}
    for cond in (c2, c3, c3l):
        if not cond.holds(eta):
            raise PetlabValueError(f"{cond.equation}: η = {eta:g} does not satisfy the condition (slope {cond.slope:g})")
    results, checks = {}, {}
    common = dict(sampling_period=h, horizon=horizon, eta=eta, sigma=cfg.sigma, b=b, seed=seed)
    results["theorem2"] = simulate(system, x0, strategy="theorem2", **common)
    results["theorem3"] = simulate(system, x0, strategy="theorem3", delay_bound=d, delays=cfg.delay_set, **common)
    for k, r in results.items():
        checks[k] = bounds.consensus_check_result(r, 5)
    xT = np.einsum("ij,aj->ai", sla.expm(A * horizon), x0)
    from ..consensus import disagreement

    return CertifiedRun("paper A shifted to max Re λ = " + f"{-margin:g}", system, x0, h, d, b, eta, slopes,
                        results, checks, float(disagreement(xT)), float(np.max(np.linalg.eigvals(A).real)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m petlab.products.atlas", description="Write data/atlas/atlas.csv.")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: all CPUs)")
    ap.add_argument("--scheduler", default=None, help="dask scheduler address tcp://host:port")
    ap.add_argument("--out", default="data/atlas/atlas.csv", help="relative to the repository root")
    ap.add_argument("--progress", action="store_true", help="show a progress bar (tqdm) over the systems")
    args = ap.parse_args(argv)
    try:
        t0 = time.perf_counter()
        df, secs = build_atlas(workers=args.workers, scheduler=args.scheduler, progress=args.progress)
        wall = time.perf_counter() - t0
        out = Path(args.out) if Path(args.out).is_absolute() else in_repository(args.out)
        write_atlas(df, out, out.with_name("meta.json"))
    except PetlabValueError as exc:
        print(f"petlab.products.atlas: {exc}", file=sys.stderr)
        return 2
    print(f"{len(df)} rows ({df.system.nunique()} systems x {df.graph.nunique()} graphs) in {wall:.1f} s wall; "
          f"CPU per system {min(secs):.2f}-{max(secs):.2f} s, per case {sum(secs) / len(df) * 1e3:.1f} ms; "
          f"written to {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
