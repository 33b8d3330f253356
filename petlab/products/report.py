"""The reproduction report: every checkable claim of the paper, computed, with its status.

:func:`build_report` evaluates the paper's example (``data/paper_example.toml``) and
returns a :class:`Report`; :func:`write_report` writes ``data/reproduction/claims.csv``,
``figures/reproduction.md`` and ``data/reproduction/meta.json`` atomically and
deterministically (no timestamps; the same bytes on a second run at the same commit).
``make figures`` calls both from ``notebooks/07_reproduction_report.ipynb``.

Every row is computed: each claim is one function declared with :func:`petlab.products.claims.claim`
(its key, what the paper claims and where, the statuses its comparison can give) in the
module of its topic; :func:`build_report` evaluates them in order on one
:class:`ReportContext`.  The status is decided by a comparison in the claim's function.
The statuses and their meaning are :data:`petlab.products.claims.STATUS_LEGEND` (the report's legend
lists those in use):

``match``
    the reproduced value agrees with the paper's;
``differs``
    it does not (the explanation says how and why, as far as known);
``not certified``
    the paper's guarantee does not cover what was simulated (the theorem's premises
    fail or another rule was used), whatever was observed;
``holds empirically``
    the claimed property is observed in the simulation, without the theorem's certificate;
``depends on the system``
    it holds on some of the systems (or rules) compared and not on others.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .. import bounds
from ..config import Config, load_paper_example, run_config
from ..consensus import simulate_continuous
from ..design import max_alpha
from ..paths import checkout, output_path
from ..precision import fmt_bound
from ..precision import fmt_g as _g
from ..precision import fmt_gl as _gl
from .claims import STATUS_LEGEND, STATUSES, Claim, Outcome, claim, registered

__all__ = [
    "STATUSES",
    "CLAIMS_HEADER",
    "Claim",
    "Report",
    "ReportContext",
    "status_legend",
    "claim_modules",
    "DEFAULT_SENSITIVITY",
    "ETA_GRID_H",
    "ETA_GRID_B",
    "build_report",
    "write_report",
    "CLAIMS_CSV",
    "REPORT_MD",
    "REPORT_META",
]

CLAIMS_HEADER = ("claim", "where", "paper_value", "reproduced_value", "status", "explanation")
# where `make figures` writes the report, relative to the repository (write_report takes its paths)
CLAIMS_CSV = Path("data", "reproduction", "claims.csv")
REPORT_MD = Path("figures", "reproduction.md")
REPORT_META = Path("data", "reproduction", "meta.json")

#: Runs of the sensitivity table: (what is varied, value, Config.replace overrides).
#: ``"P"`` = ``None`` means: P solved from eq:LMI (cvxpy) for the config's α instead of the printed P.
DEFAULT_SENSITIVITY = (
    ("σ", "0.25", {"sigma": 0.25}),
    ("σ", "0.75", {"sigma": 0.75}),
    ("b", "0.5", {"b": 0.5}),
    ("b", "2", {"b": 2.0}),
    ("seed (delay sequence)", "1", {"seed": 1}),
    ("delay mode", "per-neighbour", {"delay_mode": "per-neighbour"}),
    ("c", "2/lambda2", {"c": "2/lambda2"}),
    ("P", "eq:LMI, cvxpy, alpha = 0.1", {"P": None}),
)
#: Sampling periods and values of b of the η table (``h = 0`` is the limit h → 0 of eq:eta).
ETA_GRID_H = (0.01, 0.005, 0.002, 0.001, 0.0005, 0.0001, 0.0)
ETA_GRID_B = (0.1, 0.5, 1.0, 2.0, 10.0)


@dataclass
class Report:
    """Everything the report shows.

    Attributes
    ----------
    claims : list of Claim
        The claims, in the report's order.
    constants : list of (quantity, where, value)
        The constants of Theorems 2 and 3 on the example.
    eta_fixed_point, eta_grid : list of tuple of str
        Rows of the tables about the lower bounds on η (eq:eta, eq:etadel).
    eta_grid_header, sensitivity_header : tuple of str
        Column titles of those tables.
    assumptions : list of (quantity, paper, used here, note)
        The values the paper leaves open.
    sensitivity : list of tuple of str
        Rows of the sensitivity table.
    versions : dict
        Versions of the numerical packages.
    values : dict
        The raw numbers, for notebooks and tests.
    """

    claims: list[Claim]
    constants: list[tuple[str, str, str]]  # (quantity, where, value)
    eta_fixed_point: list[tuple[str, ...]]
    eta_grid: list[tuple[str, ...]]
    eta_grid_header: tuple[str, ...]
    assumptions: list[tuple[str, str, str, str]]  # (quantity, paper, used here, note)
    sensitivity: list[tuple[str, ...]]
    sensitivity_header: tuple[str, ...]
    versions: dict
    values: dict = field(default_factory=dict)

    def claim(self, key: str) -> Claim:
        """The claim with this ``key``.

        Parameters
        ----------
        key : str

        Returns
        -------
        Claim
        """
        for c in self.claims:
            if c.key == key:
                return c
        raise KeyError(key)

    @property
    def not_matching(self) -> list[Claim]:
        """The claims whose status is not ``match``."""
        return [c for c in self.claims if c.status != "match"]

    # -- rendering (deterministic: fixed formats, no dates) --------------------------------------
    def to_csv(self) -> bytes:
        """``claims.csv`` (deterministic bytes).

        Returns
        -------
        bytes
        """
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CLAIMS_HEADER)
        for c in self.claims:
            w.writerow(c.row())
        return buf.getvalue().encode()

    def to_markdown(self) -> str:
        """``reproduction.md`` (deterministic text: fixed formats, no dates).

        Returns
        -------
        str
        """
        return "\n".join([*self._md_claims(), *self._md_eta(), *self._md_assumptions_and_sensitivity()])

    def _md_claims(self) -> list[str]:
        return [
            "# Reproduction report",
            "",
            "Garcia, Cao & Casbeer, *Periodic Event-Triggered Synchronization of Linear Multi-agent Systems with "
            "Communication Delays*, example of Section VI (`data/paper_example.toml`).",
            "Generated by `make figures` (notebook `notebooks/07_reproduction_report.ipynb`, library "
            "`petlab/products/report.py`); the same rows are in `data/reproduction/claims.csv`, provenance in "
            "`data/reproduction/meta.json`.",
            "Packages: " + ", ".join(f"{k} {v}" for k, v in sorted(self.versions.items())) + ".",
            "",
            status_legend(c.status for c in self.claims),
            "",
            "## Claims",
            "",
            _md_table(("claim", "where", "paper", "reproduced", "status", "explanation"),
                      [c.row() for c in self.claims]),
            "",
            "## Constants of Theorems 2 and 3 on the example",
            "",
            "h = 0.002 s, d = 0.014 s (p = 7), b = 1, η = 10.85; per-agent values in agent order 1–4.",
            "",
            _md_table(("quantity", "where", "value"), self.constants),
            "",
        ]

    def _md_eta(self) -> list[str]:
        return [
            "## The lower bounds on η as fixed-point conditions",
            "",
            "Both right-hand sides are K_i·V_M with V_M = max{V(0), Nη/β}, so η > RHS(η) has a solution iff the "
            "slope s = max_i K_i N/β (the limit of RHS/η as η → ∞) is below 1; then every η > max_i K_i V(0) "
            "works. Otherwise it fails for every η, at best by inf_η(RHS − η) = (βV(0)/N)(s − 1), at η = βV(0)/N. "
            "Both conditions are per agent (N_i, b_e): the maximum over agents is used.",
            "",
            _md_table(("", "eq:eta (Theorem 2)", "eq:etadel (Theorem 3)"), self.eta_fixed_point),
            "",
            "### As a function of h and b",
            "",
            "Slope s of eq:eta / eq:etadel (d = 0.014 s, used as ⌈d/h⌉h); s < 1 is needed for any η to work. "
            "h = 0 is the limit h → 0 of eq:eta (E = 0). "
            f"A floor valid for every h, d and b: s ≥ 4c₁‖PBBᵀP‖λ_max(ℒ)²N/(λ_min(L̂)β) = "
            f"{_g(self.values['slope_floor'])}.",
            "",
            _md_table(self.eta_grid_header, self.eta_grid),
            "",
        ]

    def _md_assumptions_and_sensitivity(self) -> list[str]:
        return [
            "## Assumptions (values the paper leaves open)",
            "",
            _md_table(("quantity", "paper", "used here", "note"), self.assumptions),
            "",
            "## Sensitivity (strategy theorem3-state on the example, 20 s unless stated)",
            "",
            "One parameter moved at a time from the defaults (σ = 0.5, b = 1, seed 0, delays the same to every "
            "neighbour, c = 1/λ₂, printed P). Broadcasts include the initial exchange at t = 0.",
            "",
            _md_table(self.sensitivity_header, self.sensitivity),
            "",
        ]


def status_legend(statuses) -> str:
    """The legend of the statuses in use, in the order of :data:`petlab.products.claims.STATUSES`, from
    :data:`petlab.products.claims.STATUS_LEGEND`.

    Parameters
    ----------
    statuses : iterable of str
        The statuses of the report's rows.

    Returns
    -------
    str
        ``"Statuses: **match** (agrees with the paper), …."``
    """
    used = set(statuses)
    return "Statuses: " + ", ".join(f"**{st}** ({STATUS_LEGEND[st]})" for st in STATUSES if st in used) + "."


# -- formatting (the numbers: petlab.precision, the policy every writer follows) ----------------------
def _md_cell(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def _md_table(header, rows) -> str:
    lines = ["| " + " | ".join(_md_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


# -- the computations the claims share ---------------------------------------------------------------
def _resolve_overrides(cfg: Config, overrides: dict) -> dict:
    out = dict(overrides)
    if out.get("c") == "2/lambda2":
        out["c"] = 2.0 / cfg.graph().lambda2
    return out


def _final_ratio(chk) -> float:
    """``V(T)/envelope(T)`` at the end of the run (at t = 0 the ratio is 1 by construction, and
    its maximum over t > 0 is approached as t → 0, so the final ratio is the informative one)."""
    return float(chk.V[-1] / chk.envelope[-1])


def _zbreve_term(cond) -> np.ndarray:
    """The z̆ term of eq:eta / eq:etadel (the one named ``z-breve …`` in ``cond.terms``)."""
    return next(v for k, v in cond.terms.items() if k.startswith("z-breve"))


def _rates(res, split: float) -> tuple[np.ndarray, np.ndarray]:
    """Broadcasts per second in (0, split] and (split, T] per agent (initial exchange excluded)."""
    T = res.t[-1]
    early, late = [], []
    for i in range(1, res.x.shape[1] + 1):
        ti = res.event_times(i)
        ti = ti[ti > 0]
        early.append(np.sum(ti <= split) / split)
        late.append(np.sum(ti > split) / (T - split))
    return np.array(early), np.array(late)


def _one_step_error(res) -> tuple[float, float, int]:
    """Measure eq:erroriDyn2 on a run with ``record_models``: after a broadcast at t_k,
    ``e_ii(t_k + h)`` against ``−E z_i(t_k)`` and ``−2E z_i(t_k)``.

    Returns ``(max ‖e + E z‖/‖E z‖, max ‖e + 2E z‖/‖E z‖, number of events used)``; ``z_i(t_k)``
    is the one the trigger used (no zero-delay message arrives after it in a delayed run).
    """
    E = bounds.E_matrix(res.system, res.h)
    r1, r2, n = 0.0, 0.0, 0
    for mu, i in zip(*np.nonzero(res.triggered[:-1])):
        e_next = res.y_self[mu + 1, i] - res.x[mu + 1, i]
        Ez = E @ res.z[mu, i]
        nz = np.linalg.norm(Ez)
        if nz < 1e-12:
            continue
        r1 = max(r1, np.linalg.norm(e_next + Ez) / nz)
        r2 = max(r2, np.linalg.norm(e_next + 2 * Ez) / nz)
        n += 1
    return float(r1), float(r2), n


class ReportContext:
    """What the claims of one report share: the example, its design, the runs (each computed once).

    A claim function (:func:`petlab.products.claims.claim`) reads what it needs from here; the expensive
    parts (Theorem 3's constants, the simulations) are computed on first use and kept.  Numbers a
    notebook or a test reads go into ``values``.

    Parameters
    ----------
    cfg : Config
        The example.
    substeps : int
        Exact intersample states per sampling period for eq:Voft / eq:disagreement.
    printed_rule : bool
        Also simulate the printed rule ``theorem3``.
    atlas_rows : bool
        Add the rows of the certificate atlas.

    Attributes
    ----------
    cfg, substeps, printed_rule, atlas_rows
        As given.
    s : MultiAgentSystem
        The example's system.
    values : dict
        The raw numbers (:attr:`Report.values`).
    """

    def __init__(self, cfg: Config, *, substeps: int = 10, printed_rule: bool = True, atlas_rows: bool = True):
        self.cfg, self.substeps, self.printed_rule, self.atlas_rows = cfg, substeps, printed_rule, atlas_rows
        self.s = cfg.system()
        self.values: dict = {}

    @cached_property
    def k3(self):
        """Theorem 3's constants on the example (:func:`petlab.bounds.theorem3_constants`)."""
        c = self.cfg
        return bounds.theorem3_constants(self.s, c.x0, c.sampling_period, c.delay_bound, c.b, c.eta, strict=False)

    @cached_property
    def eta_conditions(self):
        """(eq:eta, eq:etadel, eq:etadel with λ̄, the slope floor) on the example."""
        s, c = self.s, self.cfg
        x0, h, d, b = c.x0, c.sampling_period, c.delay_bound, c.b
        out = (bounds.eta_condition_theorem2(s, x0, h, b), bounds.eta_condition_theorem3(s, x0, h, d, b),
               bounds.eta_condition_theorem3(s, x0, h, d, b, include_lambda_bar=True), bounds.eta_slope_floor(s))
        self.values.update(eta_theorem2=out[0], eta_theorem3=out[1], slope_floor=out[3])
        return out

    @cached_property
    def max_alpha(self) -> float:
        """The largest α for which the printed P satisfies eq:LMI."""
        return max_alpha(self.s.P, self.s.A, self.s.B)

    @cached_property
    def constant_terms(self) -> np.ndarray:
        """The constant terms of the printed δ_i (eq:deltadd, eq:deltacur), per agent."""
        return self.k3.constant_terms(self.s.c1)

    @cached_property
    def main(self):
        """The run of the figures (``cfg.strategy``, models recorded)."""
        return run_config(self.cfg, record_models=True)

    @cached_property
    def main_check(self):
        """:func:`petlab.bounds.consensus_check_result` of :attr:`main`."""
        chk = bounds.consensus_check_result(self.main, self.substeps)
        self.values.update(main_summary=self.main.summary(), main_check=chk)
        return chk

    @cached_property
    def printed(self):
        """The run of the printed rule ``theorem3`` and its check, or None without ``printed_rule``."""
        if not self.printed_rule:
            return None
        pr = run_config(self.cfg, strategy="theorem3")
        pchk = bounds.consensus_check_result(pr, self.substeps)
        self.values.update(printed_summary=pr.summary(), printed_check=pchk)
        return pr, pchk


# -- the claims: Section VI / III, the example's design ----------------------------------------------
@claim("eig_A", claim="eigenvalues of A", where="sec:six (Example)")
def _eig_A(ctx):
    ev = ctx.s.dynamics.eigenvalues
    re, im = float(ev[0].real), float(abs(ev[0].imag))
    ctx.values["eig_A"] = (re, im)
    eig_ok = abs(re - 0.125) <= 0.0005 and abs(im - 0.5) <= 0.05  # half a unit of the last printed digit
    return Outcome("0.125 ± 0.5i", f"{_g(re)} ± {_g(im)}i", "match" if eig_ok else "differs",
                   "exact: tr A/2 ± i·sqrt(det A − (tr A/2)²) with det A = 0.218; the printed imaginary part 0.5 is "
                   f"not {_g(im)} rounded (that is 0.4); A itself is printed, so nothing downstream uses the printed "
                   "eigenvalues")


@claim("ctrb", claim="(A, B) is controllable", where="sec:three, Theorems 1-3")
def _ctrb(ctx):
    sv = ctx.s.dynamics.ctrb_singular_values
    rank = int(np.sum(sv > 1e-9 * sv[0]))
    return Outcome("assumed (A, B) controllable", f"rank ctrb(A, B) = {rank} of n = {ctx.s.n}; singular values "
                   f"{_gl(sv)}", "match" if rank == ctx.s.n else "differs",
                   "python-control ctrb, rank with relative tolerance 1e-9")


@claim("lmi", claim="the printed P satisfies eq:LMI", where="eq:LMI")
def _lmi(ctx):
    a_max = ctx.max_alpha
    P_pd = bool(np.linalg.eigvalsh(ctx.s.P)[0] > 0)
    ctx.values["max_alpha"] = a_max
    return Outcome("P = [[0.5859, -0.1575], [-0.1575, 0.4274]] (α not printed)",
                   f"P > 0; eq:LMI holds for 0 < α < {_g(a_max)}", "match" if (P_pd and a_max > 0) else "differs",
                   "largest admissible α from the generalised eigenvalues of (PA + AᵀP − 2PBBᵀP, P); "
                   f"the run uses α = {_g(ctx.s.alpha)} only to verify P (α enters nothing else)")


@claim("theorem1", claim="L̄ has n zero eigenvalues, the rest negative; its null space is span{1_N ⊗ ς}",
       where="th:consensus, eq:Lbar")
def _theorem1(ctx):
    s = ctx.s
    th1 = s.theorem1()
    return Outcome(f"n = {s.n} zero eigenvalues, others < 0",
                   f"{th1.n_zero} zero, largest non-zero {_g(th1.max_nonzero)}, null-space residual "
                   f"{fmt_bound(th1.null_space_residual)}", "match" if th1.holds else "differs",
                   f"dense eigh of L̄ (nN = {s.N * s.n}); c = 1/λ₂ = {_g(s.c)}")


@claim("lemma2", claim="dV/dt = xᵀL̄x along eq:ContInput", where="lm:ConsLin (Lemma 2)")
def _lemma2(ctx):
    dt = 1e-3
    cont = simulate_continuous(ctx.s, ctx.cfg.x0, np.arange(5001) * dt)
    Vt = cont.V
    dV = (-Vt[4:] + 8 * Vt[3:-1] - 8 * Vt[1:-3] + Vt[:-4]) / (12 * dt)  # 4th-order central difference
    err = float(np.max(np.abs(dV - cont.Vdot[2:-2])) / np.max(np.abs(cont.Vdot)))
    ctx.values["lemma2_rel_err"] = err
    return Outcome("dV/dt = xᵀL̄x",
                   f"max |dV/dt by finite differences − xᵀL̄x| / max |xᵀL̄x| {fmt_bound(err, 1e-9)} on [0, 5] s, Δt = 1 ms",
                   "match" if err < 1e-6 else "differs",
                   "exact trajectory e^{A_c t}x(0); 4th-order central difference, whose error is O(Δt⁴)")


# -- the claims: Theorem 3's constants and the η conditions ------------------------------------------
@claim("upsilon", claim="Υ < 1/b_e", where="th:DecentDelay")
def _upsilon(ctx):
    c, k3 = ctx.cfg, ctx.k3
    ucond = bounds.upsilon_condition(ctx.s, c.sampling_period, c.delay_bound, c.b)
    ctx.values["upsilon"] = k3.Upsilon.value
    ctx.values["upsilon_condition_holds"] = ucond.holds
    return Outcome("required (not evaluated in the paper)",
                   f"Υ = {_g(k3.Upsilon.value)} < min_i 1/b_e = {_g(ucond.inv_b_e.min())} (b = {_g(c.b)})",
                   "match" if ucond.holds else "differs",
                   f"Υ by adaptive Gauss-Kronrod (error estimate {fmt_bound(k3.Upsilon.abserr)}), cross-checked by "
                   "Gauss-Legendre in tests/test_bounds.py")


def _eta_claim_text(label: str):
    def text(ctx):
        c = ctx.cfg
        return (f"η = {_g(c.eta)} satisfies {label} (h = {_g(c.sampling_period)} s"
                + (f", d = {_g(c.delay_bound)} s" if label == "eq:etadel" else "") + f", b = {_g(c.b)})")

    return text


def _eta_outcome(ctx, cond) -> Outcome:
    """The row of one lower bound on η (eq:eta or eq:etadel) as a fixed-point condition."""
    eta = ctx.cfg.eta
    rhs = cond.rhs(eta)
    if cond.feasible:
        fp = f"the smallest admissible η is {_g(cond.eta_min)}"
    else:
        fp = (f"no η satisfies it: RHS/η → {_g(cond.slope)} as η → ∞, inf_η(RHS − η) = {_g(cond.gap)} "
              f"at η = {_g(cond.eta_star)}")
    return Outcome(f"η = {_g(eta)} ('we compute η = 10.85')",
                   f"RHS({_g(eta)}) = {_g(rhs.max())} (agent {cond.binding_agent}); {fp}",
                   "match" if cond.holds(eta) else "differs",
                   "RHS = K_i·V_M(η) is affine in η once Nη/β > V(0); "
                   + (f"the z̆ term carries {_g(100 * _zbreve_term(cond)[cond.binding_agent - 1] / cond.K, 3)}"
                      " % of K_i; " if np.isfinite(cond.K) else "Υ ≥ 1/b_e: the right-hand side is undefined; ")
                   + "how 10.85 was computed is not said and no reading found here gives it")


@claim("eta_etadel", claim=_eta_claim_text("eq:etadel"), where="eq:etadel (th:DecentDelay)")
def _eta_etadel(ctx):
    return _eta_outcome(ctx, ctx.eta_conditions[1])


@claim("eta_eta", claim=_eta_claim_text("eq:eta"), where="eq:eta (th:Decent)")
def _eta_eta(ctx):
    return _eta_outcome(ctx, ctx.eta_conditions[0])


@claim("remark_small_h", claim="η can be made arbitrarily small by choosing h small", where="Remark after th:Decent")
def _remark_small_h(ctx):
    h0 = bounds.eta_condition_theorem2(ctx.s, ctx.cfg.x0, 0.0, ctx.cfg.b)
    floor = ctx.eta_conditions[3]
    ctx.values["slope_h0"] = h0.slope
    return Outcome("E → 0 and I − G → 0 as h → 0, so δ_i(t_k + h) → 0",
                   f"slope of eq:eta at h → 0 (b = {_g(ctx.cfg.b)}): {_g(h0.slope)}; floor over all h, d, b: "
                   f"{_g(floor)}", "match" if floor < 1 else "differs",
                   "the z̆ term c₁(1+2bN_i)(2 + b_e‖E‖)²‖PBBᵀP‖z̄² tends to 4c₁(1+2bN_i)‖PBBᵀP‖z̄², not 0: eq:Lapy "
                   "bounds ‖ℒ_n x̆‖ by 2λ_max(ℒ)sqrt(V_M/λ_min(L̂)) whatever h is; so RHS ≥ that floor·V_M")


@claim("constant_terms", claim="the constant terms of the printed δ_i stay below η", where="eq:deltadd, eq:deltacur")
def _constant_terms(ctx):
    const, eta = ctx.constant_terms, ctx.cfg.eta
    ctx.values["constant_terms"] = const
    return Outcome(f"implied by η = {_g(eta)} with inter-event times > d", f"{_gl(const)} per agent vs η = {_g(eta)}",
                   "match" if const.max() < eta else "differs",
                   "c₁(1+1/b)λ̄(Υz̄_i)² + c₁(1+b)(1+1/b)λ̄((‖G−I‖Υ_h + ‖E‖)z̄_i)² with Theorem 3's z̄_i and "
                   "V_M = Nη/β; δ_i exceeds them even at e_ii = 0")


@claim("lambda_bar_etadel", claim="eq:etadel bounds the constant terms of eq:deltadd / eq:deltacur",
       where="eq:etadel vs eq:deltadd, eq:deltacur")
def _lambda_bar_etadel(ctx):
    k3, (_, c3, c3l, _) = ctx.k3, ctx.eta_conditions
    return Outcome("2nd and 3rd terms of eq:etadel without λ̄",
                   f"as printed: slope {_g(c3.slope)}; with λ̄ = {_g(k3.lambda_bar)} on those terms: {_g(c3l.slope)}",
                   "match" if k3.lambda_bar <= 1 else "differs",
                   "the terms they bound carry λ̄ = λ_max(𝒜² ⊗ PBBᵀP); with λ̄ > 1 the printed terms are smaller "
                   "than what they must bound. Computed as printed (the difference does not change any conclusion "
                   "here)")


@claim("lambda_min_Lhat", claim="λ_min(L̂) in z̄_i", where="eq:zibar, eq:Lapnx, eq:etadel",
       statuses=("match", "differs"))
def _lambda_min_Lhat(ctx):
    w = np.linalg.eigvalsh(ctx.s.Lhat)
    singular = abs(w[0]) <= 1e-12 * max(1.0, float(np.max(np.abs(w))))  # the printed λ_min(L̂) is 0: z̄_i = ∞
    return Outcome("λ_min(L̂)", f"λ_min(L̂) {fmt_bound(abs(w[0]))} (L̂ = ℒ ⊗ P is singular: {ctx.s.n} zero "
                   f"eigenvalues); used λ₂(ℒ)λ_min(P) = {_g(bounds.lambda_min_Lhat(ctx.s))}",
                   "differs" if singular else "match",
                   "read as the smallest non-zero eigenvalue: ‖ℒ_n x‖ only sees the disagreement part of x, on which "
                   "xᵀx ≤ V/λ_min≠0(L̂) holds; the literal reading makes z̄_i infinite")


# -- the claims: the simulations -----------------------------------------------------------------------
@claim("E_c_vs_c1", claim="one-step error after an event: e_i(t_k + h) = −E z_i(t_k)",
       where="eq:erroriDyn2 (E below eq:zibar)")
def _E_c_vs_c1(ctx):
    r1, r2, nev = _one_step_error(ctx.main)
    ctx.values["one_step_error"] = (r1, r2, nev)
    return Outcome("−E z_i with E = ∫₀ʰ e^{A(h−s)}cBF ds", f"over {nev} events: max ‖e + Ez‖/‖Ez‖ = {_g(r1)}, "
                   f"max ‖e + 2Ez‖/‖Ez‖ = {_g(r2, 2)}", "match" if r1 < 1e-6 else "differs",
                   "E is printed with c while the inputs use c₁ = 2c (Theorems 2-3), so the error is −2E z_i; the "
                   "bounds use E as printed")


@claim("tk_printed", claim="inter-event times > d with the printed δ_i (theorem3)", where="eq:tkdelay")
def _tk_printed(ctx):
    if ctx.printed is None:
        return None
    pr, d = ctx.printed[0], ctx.cfg.delay_bound
    pmie = pr.min_inter_event_time
    return Outcome(f"t_(k+1) − t_k > d = {_g(d)} s", f"min inter-event {_gl(pmie)} s; broadcasts "
                   f"{pr.broadcast_counts.tolist()} of {pr.steps + 1} samples", "match" if np.all(pmie > d) else "differs",
                   "the constant terms alone exceed η (row above), so δ_i > threshold at every sample: a broadcast "
                   "every h")


@claim("tk_state", claim="inter-event times > d with the rule used for the figures (theorem3-state)",
       where="eq:tkdelay, fig:comm_zoom", statuses=("holds empirically", "differs"))
def _tk_state(ctx):
    mie, d = ctx.main.min_inter_event_time, ctx.cfg.delay_bound
    return Outcome(f"t_(k+1) − t_k > d = {_g(d)} s", f"min inter-event {_gl(mie)} s over {_g(ctx.cfg.horizon)} s",
                   "holds empirically" if np.all(mie > d) else "differs",
                   "observed only: eq:etadel has no solution and theorem3-state drops δ_i's constant terms, so no "
                   "lower bound on inter-event times is certified")


@claim("figures_certified", claim="the simulated Fig. 5-6 are covered by Theorem 3", where="th:DecentDelay, sec:six",
       statuses=("match", "not certified"))
def _figures_certified(ctx):
    # covered only if the rule simulated is the one the theorem covers and η satisfies eq:etadel
    covered = ctx.cfg.strategy == "theorem3" and ctx.eta_conditions[1].holds(ctx.cfg.eta)
    return Outcome("figures produced with the thresholds of Theorem 3", f"figures use {ctx.cfg.strategy}, broadcasts "
                   f"{ctx.main.broadcast_counts.tolist()}; the printed rule broadcasts at every sample",
                   "match" if covered else "not certified",
                   "theorem3-state's δ_i is smaller than eq:deltadel's, so the proof's dV/dt ≤ −βV + Nη does not "
                   "cover it; no η satisfies eq:etadel either")


@claim("disagreement_state", claim="‖x_i − x_j‖² ≤ Nη/(βλ_min(P)) for any t (theorem3-state)",
       where="eq:disagreement", statuses=("holds empirically", "differs"))
def _disagreement_state(ctx):
    chk = ctx.main_check
    return Outcome(f"bound Nη/(βλ_min(P)) = {_g(chk.limit_bound)}",
                   f"max over t (sampled and {ctx.substeps} intersample points per h) and all pairs: "
                   f"{_g(chk.sq_disagreement.max())} (ratio {_g(chk.max_limit_ratio)}); at t = {_g(ctx.cfg.horizon)} "
                   f"s: {_g(chk.sq_disagreement[-1])}", "holds empirically" if chk.all_pairs_under_limit else "differs",
                   "observed on the run of the figures, not certified for theorem3-state (see above)")


@claim("Voft_state", claim="V(t) ≤ (V(0) − Nη/β)e^{−βt} + Nη/β (theorem3-state)", where="eq:Voft",
       statuses=("holds empirically", "differs"))
def _Voft_state(ctx):
    chk, s = ctx.main_check, ctx.s
    return Outcome(f"envelope with V(0) = {_g(chk.V[0])}, Nη/β = {_g(s.N * ctx.cfg.eta / s.beta)}",
                   f"V ≤ envelope at all {len(chk.t)} instants (intersample included): {chk.V_under_envelope}; "
                   f"V(T)/envelope(T) = {_g(_final_ratio(chk))}",
                   "holds empirically" if chk.V_under_envelope else "differs",
                   "V(0) < Nη/β, so the envelope rises from V(0) to Nη/β while V decays; observed, not certified")


@claim("disagreement_printed", claim="‖x_i − x_j‖² ≤ Nη/(βλ_min(P)) for any t (printed theorem3)",
       where="eq:disagreement")
def _disagreement_printed(ctx):
    if ctx.printed is None:
        return None
    pchk = ctx.printed[1]
    return Outcome(f"bound = {_g(pchk.limit_bound)}", f"max over t and pairs {_g(pchk.sq_disagreement.max())} "
                   f"(ratio {_g(pchk.max_limit_ratio)})", "match" if pchk.all_pairs_under_limit else "differs",
                   "the rule the theorem covers (it broadcasts every sample)")


@claim("Voft_printed", claim="V(t) under the envelope of eq:Voft (printed theorem3)", where="eq:Voft")
def _Voft_printed(ctx):
    if ctx.printed is None:
        return None
    pchk = ctx.printed[1]
    return Outcome("V(t) ≤ (V(0) − Nη/β)e^{−βt} + Nη/β", f"V ≤ envelope at all {len(pchk.t)} instants: "
                   f"{pchk.V_under_envelope}; V(T)/envelope(T) = {_g(_final_ratio(pchk))}",
                   "match" if pchk.V_under_envelope else "differs", "intersample instants included")


@claim("pair_bound_any_pair", claim="λ_min(P)‖x_i − x_j‖² ≤ (V(0) − Nη/β)e^{−βt} + Nη/β for any two agents",
       where="proof of th:Decent (after eq:Voft)")
def _pair_bound_any_pair(ctx):
    chk = ctx.main_check
    kt = int(np.argmax(chk.sq_disagreement / chk.pair_bound))
    xk = ctx.main.state_at(chk.t[kt])[0]
    dist = np.sum((xk[:, None, :] - xk[None, :, :]) ** 2, axis=-1)
    pi, pj = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return Outcome("any i, j", f"neighbours: max ratio {_g(chk.max_adjacent_ratio)}; all pairs: max ratio "
                   f"{_g(chk.max_pair_ratio)} (agents {min(pi, pj) + 1} and {max(pi, pj) + 1}, t = {_g(chk.t[kt])} s)",
                   "match" if chk.all_pairs_under_bound else "differs",
                   "(x_i − x_j)ᵀP(x_i − x_j) ≤ V only for neighbours; for any pair ‖x_i − x_j‖² ≤ 2V/(λ₂λ_min(P)) "
                   "would be needed. The limit bound eq:disagreement itself is met (rows above)")


@claim("sparser", claim="broadcasts become sparser as the agents converge", where="sec:six, fig:comm, fig:comm_zoom")
def _sparser(ctx):
    early, late = _rates(ctx.main, 3.0)
    ctx.values["rates"] = (early, late)
    return Outcome("denser in the first 3 s", f"broadcasts/s in (0, 3] s {_gl(early, 3)} vs (3, "
                   f"{_g(ctx.cfg.horizon)}] s {_gl(late, 3)}", "match" if np.all(early > late) else "differs",
                   "theorem3-state on the example, seed 0; the initial exchange at t = 0 is not counted")


# -- the tables ----------------------------------------------------------------------------------------
def _constants_table(ctx) -> list[tuple[str, str, str]]:
    s, k3, g = ctx.s, ctx.k3, ctx.s.graph
    N, eta, x0 = s.N, ctx.cfg.eta, ctx.cfg.x0
    return [
        ("c = 1/λ₂(ℒ), c₁ = 2c", "Theorems 1-3", f"{_g(s.c)}, {_g(s.c1)}"),
        ("λ₂(ℒ), λ_max(ℒ)", "sec:two", f"{_g(g.lambda2)}, {_g(g.lambda_max)}"),
        ("λ_min≠0(L̂) = λ₂λ_min(P), λ_max(L̂)", "eq:zibar, Theorem 2", f"{_g(bounds.lambda_min_Lhat(s))}, "
         f"{_g(s.lambda_max_Lhat)}"),
        ("β = λ_min≠0(−L̄)/λ_max(L̂)", "Theorem 2", _g(s.beta)),
        ("V(0)", "eq:Voft", _g(bounds.V0(s, x0))),
        ("Nη/β, V_M = max{V(0), Nη/β}", "Theorem 2", f"{_g(N * eta / s.beta)}, {_g(k3.V_M)}"),
        ("Nη/(βλ_min(P))", "eq:disagreement", _g(bounds.disagreement_bound(s, eta))),
        ("‖E‖, ‖PBBᵀP‖", "Theorem 2", f"{_g(k3.norm_E)}, {_g(np.linalg.norm(s.PBBP, 2))}"),
        ("Υ (quad error estimate)", "th:DecentDelay", f"{_g(k3.Upsilon.value)} ({fmt_bound(k3.Upsilon.abserr)})"),
        ("Υ_h (quad error estimate)", "th:DecentDelay", f"{_g(k3.Upsilon_h.value)} ({fmt_bound(k3.Upsilon_h.abserr)})"),
        ("λ̄ = λ_max(𝒜² ⊗ PBBᵀP)", "th:DecentDelay", _g(k3.lambda_bar)),
        ("b_e", "Theorems 2-3", _gl(k3.b_e)),
        ("1/b_e", "th:DecentDelay", _gl(1 / k3.b_e)),
        ("z̄_i, Theorem 2 (eq:zibar)", "eq:zibar", _g(bounds.zbar_theorem2(s, k3.V_M))),
        ("z̄_i, Theorem 3", "th:DecentDelay", _gl(k3.zbar)),
        ("constant terms of δ_i", "eq:deltadd, eq:deltacur", _gl(ctx.constant_terms)),
    ]


def _fixed_point_table(ctx) -> list[tuple[str, ...]]:
    c2, c3, _, _ = ctx.eta_conditions
    eta = ctx.cfg.eta
    rows = []
    for label, f in (
        ("K_i (RHS_i = K_i V_M)", lambda c: _gl(c.coefficients)),
        ("binding agent", lambda c: str(c.binding_agent)),
        ("slope s = max_i K_i N/β", lambda c: _g(c.slope)),
        ("some η satisfies it", lambda c: "yes" if c.feasible else "no"),
        ("smallest η (infimum)", lambda c: _g(c.eta_min) if c.feasible else "none"),
        ("inf_η (RHS − η), at η = βV(0)/N", lambda c: f"{_g(c.gap)} at {_g(c.eta_star)}"),
        (f"max_i RHS_i(η = {_g(eta)})", lambda c: _g(c.rhs(eta).max())),
        *((f"term: {name}", (lambda nm: lambda c: _gl(c.terms[nm]) if nm in c.terms else "—")(name))
          for name in (*c2.terms, *c3.terms)),
    ):
        rows.append((label, f(c2), f(c3)))
    return rows


def _eta_grid_table(ctx, eta_grid_h, eta_grid_b) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    s, x0, d = ctx.s, ctx.cfg.x0, ctx.cfg.delay_bound
    header = ("h (s)", *(f"b = {_g(bb)}" for bb in eta_grid_b))
    grid, slopes = [], {}
    for hh in eta_grid_h:
        row = [_g(hh) if hh > 0 else "→ 0"]
        for bb in eta_grid_b:
            s2 = bounds.eta_condition_theorem2(s, x0, hh, bb).slope
            s3 = bounds.eta_condition_theorem3(s, x0, hh, d, bb).slope if 0 < hh <= d else float("nan")
            slopes[(hh, bb)] = (s2, s3)
            row.append(f"{_g(s2, 3)} / {_g(s3, 3)}" if not np.isnan(s3) else f"{_g(s2, 3)} / —")
        grid.append(tuple(row))
    ctx.values["eta_grid"] = slopes
    return header, grid


def _assumptions_table(ctx) -> list[tuple[str, str, str, str]]:
    cfg, s = ctx.cfg, ctx.s
    return [
        ("σ", "0 < σ < 1, not printed", _g(cfg.sigma), "sensitivity below"),
        ("b", "b > 0, not printed", _g(cfg.b), "sensitivity below; also enters eq:eta / eq:etadel (η table)"),
        ("c", "c ≥ 1/λ₂, not printed", f"1/λ₂ = {_g(s.c)}", "the smallest admissible; c = 2/λ₂ below"),
        ("α", "not printed", f"{_g(s.alpha)}", f"the printed P admits 0 < α < {_g(ctx.max_alpha)}; α enters no "
         "simulation"),
        ("P", "printed to 4 decimals ('solving eq:LMI')", "the printed P", "verified against eq:LMI; the cvxpy "
         "design (best-conditioned P for α = 0.1) below"),
        ("η", "'we compute η = 10.85' (method not given)", _g(cfg.eta), "neither eq:eta nor eq:etadel has a "
         "solution on the example (fixed-point table)"),
        ("horizon", "not printed (Fig. 5-6)", f"{_g(cfg.horizon)} s", ""),
        ("delay sequence", "random from {0.010, 0.012, 0.014} s", f"numpy default_rng(SeedSequence({cfg.seed})), "
         f"mode '{cfg.delay_mode}'", "one delay per broadcast, the same to every neighbour; delays in samples "
         f"{cfg.delay_set_steps}; other seeds and per-neighbour delays below"),
        ("threshold of Fig. 6", "Theorem 3 (eq:deltadel)", f"{cfg.strategy}", "the printed rule broadcasts at "
         "every sample (claims table)"),
        ("initial exchange", "not described", "every agent sends x_i(0) at t = 0 with zero delay", ""),
        ("order within a sampling instant", "not described", "petlab.simulate module docstring", ""),
        ("dead time (certificates with delays)", "none: an agent may broadcast while its previous message is in "
         "flight", "p_max steps, only in the certificates with delays (petlab.delayed; rule option dead_time)",
         "the certified rule is simulated with the same dead time; every figure and claim above uses none"),
        *_rule_sources(),
    ]


def _rule_sources() -> list[tuple[str, str, str, str]]:
    """The literature's rules of the comparison (the model-based claim): source, what was used, what was read."""
    from ..literature import SOURCES

    return [(f"rule '{name}' (rule comparison)", src["source"], src["used"], src["read"])
            for name, src in SOURCES.items()]


SENSITIVITY_HEADER = ("varied", "value", "broadcasts", "total", "min inter-event (s)", "final max ‖x_i − x_j‖",
                      "V ≤ envelope (all t)", "V(T)/envelope(T)")


def _sensitivity_row(label, value, res, ck) -> tuple[str, ...]:
    return (label, value, str(res.broadcast_counts.tolist()), str(int(res.broadcast_counts.sum())),
            _gl(res.min_inter_event_time, 3), _g(res.disagreement[-1]), str(ck.V_under_envelope),
            _g(_final_ratio(ck)))


def _sensitivity_table(ctx, sensitivity) -> list[tuple[str, ...]]:
    rows = [_sensitivity_row("(defaults)", "", ctx.main, ctx.main_check)]
    sens_vals = []
    for label, value, overrides in sensitivity:
        res = run_config(ctx.cfg.replace(**_resolve_overrides(ctx.cfg, overrides)))
        ck = bounds.consensus_check_result(res, max(1, ctx.substeps // 5))
        rows.append(_sensitivity_row(label, value, res, ck))
        sens_vals.append((label, value, res.summary(), ck.V_under_envelope))
    ctx.values["sensitivity"] = sens_vals
    return rows


def claim_modules() -> tuple[str, ...]:
    """The modules whose claims the report collects, in the report's order.

    A module with claims of its own topic is imported here (a plain import, so that the pipeline's
    dependency scan sees it; those modules never import this one).

    Returns
    -------
    tuple of str
    """
    from . import atlas, certificate_claims, compare  # noqa: F401  (importing them declares their claims)

    return (__name__, "petlab.products.atlas", "petlab.products.compare", "petlab.products.certificate_claims")


def build_report(
    cfg: Config | None = None,
    *,
    substeps: int = 10,
    sensitivity=DEFAULT_SENSITIVITY,
    printed_rule: bool = True,
    eta_grid_h=ETA_GRID_H,
    eta_grid_b=ETA_GRID_B,
    atlas_rows: bool = True,
) -> Report:
    """Compute every row of the reproduction report.

    The claims are the functions declared with :func:`petlab.products.claims.claim` in the modules of
    :func:`claim_modules`, evaluated in order on one :class:`ReportContext`.

    Parameters
    ----------
    cfg : Config, optional
        The example (default: :func:`~petlab.load_paper_example`).  Its strategy is
        the one the figures use (``theorem3-state``).
    substeps : int
        Exact intersample states per sampling period for eq:Voft / eq:disagreement.
    sensitivity : sequence of (label, value, overrides)
        Runs of the sensitivity table (see :data:`DEFAULT_SENSITIVITY`); empty to skip.
    printed_rule : bool
        Also simulate the printed rule ``theorem3`` (eq:deltadel with its constant terms;
        about 5 s on the example).  Without it, the rows about it are computed from
        the constants alone.
    eta_grid_h, eta_grid_b : sequences
        The grid of the η table.
    atlas_rows : bool
        Add the rows of the certificate atlas (:func:`petlab.products.atlas.atlas_claims`, read from
        ``data/atlas/atlas.csv``) and of its certified run (simulated over ``cfg.horizon``).

    Returns
    -------
    Report
    """
    from ..io import package_versions

    ctx = ReportContext(cfg or load_paper_example(), substeps=substeps, printed_rule=printed_rule,
                        atlas_rows=atlas_rows)
    claims = [row for spec in registered(claim_modules()) for row in spec.evaluate(ctx)]
    grid_header, grid = _eta_grid_table(ctx, eta_grid_h, eta_grid_b)
    versions = {k: v for k, v in package_versions().items() if v is not None}
    return Report(claims=claims, constants=_constants_table(ctx), eta_fixed_point=_fixed_point_table(ctx),
                  eta_grid=grid, eta_grid_header=grid_header, assumptions=_assumptions_table(ctx),
                  sensitivity=_sensitivity_table(ctx, sensitivity), sensitivity_header=SENSITIVITY_HEADER,
                  versions=versions, values=ctx.values)


def write_report(report: Report, csv_path, md_path, meta_path) -> dict:
    """Write ``claims.csv``, ``reproduction.md`` and ``meta.json`` atomically.

    The CSV and the Markdown contain no date or commit, so they are byte-identical on
    every run; ``meta.json`` adds the SHA-256 of both files and :func:`petlab.io.provenance`
    (petlab and package versions, and the hashes of the inputs under ``make figures``; the git
    commit only when written outside ``data/`` and ``figures/``).  File paths are relative to
    the folder of ``data/`` (the checkout, or ``PETLAB_OUTPUTS``; outside both, to the folder of
    ``meta.json``), never absolute.

    Parameters
    ----------
    report : Report
        From :func:`build_report`.
    csv_path, md_path, meta_path : path
        Where to write (``make figures``: the repository's :data:`CLAIMS_CSV`, :data:`REPORT_MD`, :data:`REPORT_META`).

    Returns
    -------
    dict
        What ``meta.json`` holds.
    """
    import hashlib
    import os

    from ..io import provenance, write_bytes_atomic

    csv_bytes = report.to_csv()
    md_bytes = report.to_markdown().encode()
    write_bytes_atomic(csv_path, csv_bytes)
    write_bytes_atomic(md_path, md_bytes)

    outputs = output_path("data")  # the folder of data/ and figures/ (PETLAB_OUTPUTS under make reproduce)

    def rel(p):
        p = Path(p).resolve()
        for root in (None if outputs is None else outputs.parent, checkout(p.parent)):
            if root is not None and p.is_relative_to(root):
                return p.relative_to(root).as_posix()
        return Path(os.path.relpath(p, Path(meta_path).resolve().parent)).as_posix()

    meta = {
        "files": {rel(csv_path): hashlib.sha256(csv_bytes).hexdigest(), rel(md_path): hashlib.sha256(md_bytes).hexdigest()},
        "made_by": "petlab.products.report.write_report (notebooks/07_reproduction_report.ipynb, make figures)",
        "claims": len(report.claims),
        "status_counts": {st: sum(c.status == st for c in report.claims) for st in STATUSES},
        **provenance(meta_path),
    }
    write_bytes_atomic(meta_path, (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())
    return meta
