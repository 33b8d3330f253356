"""The certificate's re-check (petlab.certificates.verify and the problems' ``inequalities``), term by term.

Every inequality the re-check evaluates is recomputed here in numpy from the definitions of the module notes of
:mod:`petlab.certificates.problems` and :mod:`petlab.certificates.verify` — not with the verifier's helpers:

* the S-procedure LMI of a firing set S (no delays): ``L = (M_SᵀPM_S − P)/h + κP + Σ_i s_i τ_i Q_i`` with
  ``s_i = +1`` if i ∈ S, −1 if not, and M_S the lifted map of S (:meth:`Loop.step_matrix`, itself tested against
  the kernel in test_lifted.py); it holds when ``λ_max(L) ≤ −VERIFY_RTOL·scale``, ``scale = ‖core‖ + κ‖P‖ +
  Σ|τ_i|‖Q_i‖`` (2-norms, core the multiplier-free part without κP);
* the constant: ``c/h ≥ Σ_{i∉S} τ_i κ_i − Σ_{i∈S} τ_i κ_i`` for every S;
* ``τ ≥ 0`` and finite; ``λ_min(P)/‖P‖ ≥ VERIFY_RTOL``; ``λ_min(P − C_ijᵀC_ij)/‖P‖ ≥ VERIFY_RTOL`` for every pair;
* with delays, per transition t: m → m′, ``A_t = T_{m′}ᵀ M_t T_m``:
  ``L = (A_tᵀP_{m′}A_t − P_m)/h + κP_m + Σ_{i free} s_i τ_{t,i} T_mᵀQ_i^R T_m``; τ = 0 for an agent in its dead
  time; ``P_m ⪰ (C_ij T_m)ᵀ(C_ij T_m)`` per mode;
* the intersample bound: ``max_τ max_ij ‖C_ij(τ) P^{-1/2}‖²`` on a grid ten times finer than the library's.

Then for every term of each LMI (ΔᵀPΔ, ΔᵀP + PΔ, κP, each agent's multiplier term and its sign; with delays
−P_m, JᵀP_{m′}Δ + ΔᵀP_{m′}J, ΔᵀP_{m′}Δ) a certificate is forged at a rate where that term alone decides: with
the term the independent check gives one verdict, without it the other; the verifier must give the first (and,
when it refuses, exactly one failure line, naming the LMI).  The constant, the signs of the multipliers, the dead
time's zeros and the storage bounds each get a forgery that violates that one inequality and no other.
"""

import copy

import numpy as np
import pytest
import scipy.linalg as sla

from petlab.certificates import VERIFY_RTOL, certify, certify_delayed, verify_certificate
from petlab.certificates.verify import SProcedureLMI

H = 0.002


# -- certificates (one SDP each, at a fixed rate) --------------------------------------------------------------
@pytest.fixture(scope="module")
def plain(two_agents):
    cert = certify(two_agents, "theorem2", sampling_period=H, sigma=0.3, eta=1.0, rate=0.3)
    assert cert.certified, cert.message
    return cert


@pytest.fixture(scope="module")
def delayed(two_agents):
    """Delays of 1–2 steps (p_min = 1: arrivals are possible only from one step on), dead time 2."""
    cert = certify_delayed(two_agents, "theorem3-state:dead_time=2", sampling_period=H, delays=(0.002, 0.004),
                           sigma=0.5, eta=1.0, rate=0.1)
    assert cert.certified, cert.message
    assert cert.delays.p_min == 1 and cert.delays.p_max == 2
    return cert


def _forge(cert, **changes):
    out = copy.copy(cert)
    for k, v in changes.items():
        setattr(out, k, v)
    return out


def _top(X):
    return float(np.linalg.eigvalsh((X + X.T) / 2)[-1])


def _n2(X):
    return float(np.linalg.norm(X, 2))


# -- the rows of the re-check, from the definitions -------------------------------------------------------------
class Row:
    """One LMI in its terms: ``L(κ) = Σ_terms + κ·P_m`` and the constant ``need``."""

    def __init__(self, label, terms, storage, mult, need):
        self.label, self.terms, self.storage, self.mult, self.need = label, terms, storage, mult, need

    def value(self, kappa, drop=None, flip=None):
        """``λ_max(L) + VERIFY_RTOL·scale`` (≤ 0: the LMI holds), with one term dropped or one multiplier's sign
        flipped (what a wrong re-check would evaluate)."""
        core = sum(M for name, M in self.terms.items() if name != drop)
        L = core + (0.0 if drop == "kP" else kappa) * self.storage
        scale = _n2(core) + (0.0 if drop == "kP" else kappa) * _n2(self.storage)
        for i, (s, tau, Q) in self.mult.items():
            if drop == ("tauQ", i):
                continue
            L = L + (-s if flip == i else s) * tau * Q
            scale += abs(tau) * _n2(Q)
        return _top(L) + VERIFY_RTOL * scale

    def margin(self, kappa):
        core = sum(self.terms.values())
        L = core + kappa * self.storage + sum(s * tau * Q for s, tau, Q in self.mult.values())
        scale = _n2(core) + kappa * _n2(self.storage) + sum(abs(tau) * _n2(Q) for _, tau, Q in self.mult.values())
        return -_top(L) / scale, _top(L), scale


def plain_rows(cert):
    """Every firing set's LMI (module notes of problems: M_SᵀPM_S − λP + Σ s τ Q ⪯ 0, divided by h)."""
    loop, forms, P, tau = cert.loop, cert.forms, cert.P, cert.multipliers
    rows = []
    for k, S in enumerate(cert.problem.sets):
        M = loop.step_matrix(S)
        D = M - np.eye(loop.dim)
        terms = {"MPM-P": (M.T @ P @ M - P) / H}
        # the same core split in the verifier's terms (their sum is MᵀPM − P): for the drop tests
        split = {"DPD": D.T @ P @ D / H, "DP+PD": (D.T @ P + P @ D) / H}
        sign = {i: (1.0 if S[i] else -1.0) for i in range(loop.N)}
        mult = {i: (sign[i], tau[k, i], forms.Q[i]) for i in range(loop.N)}
        need = sum(-sign[i] * tau[k, i] * forms.kappa[i] for i in range(loop.N))
        row = Row("firing set {" + ",".join(str(i + 1) for i in range(loop.N) if S[i]) + "}", terms, P, mult, need)
        row.split = split
        rows.append(row)
    return rows


def delayed_rows(cert):
    """Every transition's LMI (module notes of problems.Delayed)."""
    prob, loop, Ps, tau = cert.problem, cert.loop, cert.storages, cert.multipliers
    rows = []
    for r, tr in enumerate(prob.trans):
        a, b = tr.source, tr.target
        Ta, Tb = prob.selections[a], prob.selections[b]
        M = np.eye(loop.dim) + loop.step_delta(tr.arrived, tr.fired, tr.delayed)
        At = Tb.T @ M @ Ta
        J = Tb.T @ Ta
        Dl = At - J
        Pa, Pb = Ps[a], Ps[b]
        Q, kap = prob.forms_at[tuple(bool(x) for x in tr.arrived)]
        sign = {i: (1.0 if tr.fired[i] else -1.0) for i in range(loop.N)}
        mult = {i: (sign[i], tau[r, i], Ta.T @ Q[i] @ Ta) for i in range(loop.N) if tr.free[i]}
        need = sum(-sign[i] * tau[r, i] * kap[i] for i in mult)
        row = Row(f"transition {r} (mode {a} → {b})", {"APA-P": (At.T @ Pb @ At - Pa) / H}, Pa, mult, need)
        row.split = {"JPJ": J.T @ Pb @ J / H, "-P": -Pa / H, "JPD+DPJ": (J.T @ Pb @ Dl + Dl.T @ Pb @ J) / H,
                     "DPD": Dl.T @ Pb @ Dl / H}
        rows.append(row)
    return rows


def split_rows(rows):
    """The rows with their core in the verifier's terms (for dropping one of them)."""
    out = []
    for row in rows:
        r = Row(row.label, dict(row.split), row.storage, row.mult, row.need)
        out.append(r)
    return out


def storage_margins(cert):
    """``(min λ_min(P_m)/‖P_m‖, min λ_min(P_m − (C T_m)ᵀ(C T_m))/‖P_m‖)``."""
    sels = cert.problem.selections
    pm = bm = np.inf
    for P, T in zip(cert.storages, sels):
        nP = _n2(P)
        pm = min(pm, float(np.linalg.eigvalsh(P)[0]) / nP)
        for _, _, C in cert.loop.pair_matrices:
            CT = C if T is None else C @ T
            bm = min(bm, float(np.linalg.eigvalsh(P - CT.T @ CT)[0]) / nP)
    return pm, bm


# -- the margins, recomputed -----------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["plain", "delayed"])
def test_the_margins_are_those_of_the_definitions(which, request):
    cert = request.getfixturevalue(which)
    rows = plain_rows(cert) if which == "plain" else delayed_rows(cert)
    ver = verify_certificate(cert)
    assert ver.ok and not ver.failures
    margins = [row.margin(cert.rate) for row in rows]
    lmi = min(m for m, _, _ in margins)
    assert ver.margins["lmi"] == pytest.approx(lmi, rel=1e-6)
    pm, bm = storage_margins(cert)
    assert ver.margins["P"] == pytest.approx(pm, rel=1e-9)
    assert ver.margins["bound"] == pytest.approx(bm, rel=1e-9)
    assert ver.margins["multipliers"] == float(np.min(cert.multipliers)) >= 0
    assert ver.margins["required"] == VERIFY_RTOL == 1e-9
    # each LMI as the verifier evaluates it: its largest eigenvalue, its scale and its constant
    lmis = list(cert.problem.inequalities(cert))
    assert len(lmis) == len(rows) == cert.lmis
    for q, row, (_, top, scale) in zip(lmis, rows, margins):
        assert isinstance(q, SProcedureLMI) and q.label == row.label
        t, s, need = q.evaluate(cert.rate)
        assert t == pytest.approx(top, rel=1e-6, abs=1e-9 * scale)
        assert s == pytest.approx(scale, rel=1e-9)
        assert need == pytest.approx(row.need, rel=1e-9, abs=1e-12)
    # the certificate's c covers the worst constant, rounded up (and the margins are real: not vacuous)
    assert cert.c / H >= max(0.0, max(r.need for r in rows))
    assert 0 < lmi < 1 and 0 < bm <= pm < 1


# -- one term decides: a forged rate where the verdict flips with that term --------------------------------------
def _critical_kappa(rows, hi=1e6):
    """The rate where the first LMI stops holding (bisection on max_rows value)."""
    lo = 0.0
    assert max(r.value(lo) for r in rows) <= 0
    while max(r.value(hi) for r in rows) <= 0:
        hi *= 10
    for _ in range(200):
        mid = (lo + hi) / 2
        if max(r.value(mid) for r in rows) <= 0:
            lo = mid
        else:
            hi = mid
    return lo, hi


def _deciding_rate(rows, drop=None, flip=None):
    """A rate κ where the full re-check and the one without the term disagree (or None): either every LMI holds
    and one without the term does not, or exactly one LMI fails and without the term every one holds."""
    lo, hi = _critical_kappa(rows)
    cands = [0.0, lo / 2] + [lo * (1 - d) for d in (1e-1, 1e-2, 1e-3, 1e-5)] + \
        [hi * (1 + d) for d in (1e-7, 1e-5, 1e-3, 1e-2, 1e-1, 0.5, 1.0)]
    for kappa in cands:
        full = [r.value(kappa) <= 0 for r in rows]
        wrong = [r.value(kappa, drop=drop, flip=flip) <= 0 for r in rows]
        if all(full) and not all(wrong):
            return kappa, None
        if sum(not f for f in full) == 1 and all(wrong):
            return kappa, full.index(False)
    return None


def _check_verdict(cert, rows, drop=None, flip=None):
    found = _deciding_rate(rows, drop=drop, flip=flip)
    assert found is not None, f"no rate where {drop or flip} decides"
    kappa, failing = found
    forged = _forge(cert, rate=kappa, lam=1 - H * kappa)
    ver = verify_certificate(forged)
    if failing is None:
        assert ver.ok, (drop, flip, ver.failures)
    else:
        assert not ver.ok
        assert len(ver.failures) == 1 and ver.failures[0].startswith(rows[failing].label + ": largest eigenvalue"), \
            ver.failures
    return failing


PLAIN_TERMS = ["DPD", "DP+PD", "kP"]
DELAYED_TERMS = ["JPJ", "-P", "JPD+DPJ", "DPD", "kP"]


@pytest.mark.parametrize("term", PLAIN_TERMS)
def test_each_term_of_a_firing_set_lmi_decides_a_forged_rate(plain, term):
    _check_verdict(plain, split_rows(plain_rows(plain)), drop=term)


@pytest.mark.parametrize("agent", [0, 1])
@pytest.mark.parametrize("what", ["drop", "flip"])
def test_each_multiplier_term_and_its_sign_decide_a_forged_rate(plain, agent, what):
    rows = plain_rows(plain)
    if what == "drop":
        _check_verdict(plain, rows, drop=("tauQ", agent))
    else:
        _check_verdict(plain, rows, flip=agent)


def test_the_delta_p_delta_term_alone_refuses_a_forged_rate(plain):
    """The mutant of last round: the re-check without ΔᵀPΔ accepts this certificate, the real one refuses it."""
    rows = split_rows(plain_rows(plain))
    assert _check_verdict(plain, rows, drop="DPD") is not None


@pytest.mark.parametrize("term", DELAYED_TERMS)
def test_each_term_of_a_transition_lmi_decides_a_forged_rate(delayed, term):
    _check_verdict(delayed, split_rows(delayed_rows(delayed)), drop=term)


def test_each_free_agents_multiplier_and_its_sign_decide_with_delays(delayed):
    rows = delayed_rows(delayed)
    for agent in range(delayed.loop.N):
        _check_verdict(delayed, rows, drop=("tauQ", agent))
        _check_verdict(delayed, rows, flip=agent)


# -- the constant, the multipliers' signs, the dead time, the storages --------------------------------------------
@pytest.mark.parametrize("which", ["plain", "delayed"])
def test_the_constant_just_below_the_worst_transition_is_refused(which, request):
    cert = request.getfixturevalue(which)
    rows = plain_rows(cert) if which == "plain" else delayed_rows(cert)
    needs = [r.need for r in rows]
    worst = int(np.argmax(needs))
    assert needs[worst] > 0 and sorted(needs)[-2] < needs[worst] * (1 - 1e-6)  # one row decides
    ok = verify_certificate(_forge(cert, c=needs[worst] * H * (1 + 1e-9)))
    assert ok.ok, ok.failures
    bad = verify_certificate(_forge(cert, c=needs[worst] * H * (1 - 1e-9)))
    assert len(bad.failures) == 1
    assert bad.failures[0].startswith(rows[worst].label + ": c/h = ") and "(the homogenised constant)" in bad.failures[0]


@pytest.mark.parametrize("value", [-1e-12, np.nan, np.inf])
def test_a_negative_or_non_finite_multiplier_is_refused_by_name(plain, value):
    tau = plain.multipliers.copy()
    r, i = np.argwhere(tau > 0)[-1]
    tau[r, i] = value
    ver = verify_certificate(_forge(plain, multipliers=tau))
    assert not ver.ok
    assert ver.failures[0].startswith("a multiplier is negative or not finite")
    if value == -1e-12:  # nothing else changes by a multiplier of 1e-12
        assert len(ver.failures) == 1


def test_a_multiplier_of_exactly_zero_is_allowed(plain):
    tau = plain.multipliers.copy()
    tau[0, 0] = 0.0  # the never-firing set's first multiplier: the LMI still holds? then the certificate stands
    forged = _forge(plain, multipliers=tau, c=plain.c * 1.0)
    rows = plain_rows(forged)
    holds = all(r.value(plain.rate) <= 0 for r in rows) and plain.c / H >= max(r.need for r in rows)
    ver = verify_certificate(forged)
    assert ver.ok == holds
    assert not any("multiplier is negative" in f for f in ver.failures)


def test_a_multiplier_inside_the_dead_time_is_refused_by_name(delayed):
    tau = delayed.multipliers.copy()
    frees = np.array([tr.free for tr in delayed.problem.trans])
    assert (tau[~frees] == 0).all() and (~frees).any()  # the solver's multipliers are zero there
    r, i = np.argwhere(~frees)[0]
    tau[r, i] = 1e-12
    ver = verify_certificate(_forge(delayed, multipliers=tau))
    assert ver.failures == (f"transition {r}: agent {i + 1} is in its dead time but has a multiplier",)


@pytest.mark.parametrize("which", ["plain", "delayed"])
def test_a_storage_that_bounds_no_pair_is_refused_and_only_that(which, request):
    """P, τ and c scaled together by s leave every LMI's margin as it was (they are homogeneous) and move only
    λ_min(P − CᵀC)/‖P‖: just above VERIFY_RTOL the certificate stands, just below it is refused by that line."""
    cert = request.getfixturevalue(which)
    _, bm = storage_margins(cert)

    def bound_at(s):
        return storage_margins(_forge(cert, storages=tuple(s * P for P in cert.storages)))[1]

    lo, hi = 0.0, 1.0
    assert bound_at(hi) > VERIFY_RTOL
    for _ in range(100):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if bound_at(mid) > VERIFY_RTOL else (mid, hi)
    for s, holds in ((hi * (1 + 1e-6), True), (lo * (1 - 1e-6), False)):
        forged = _forge(cert, storages=tuple(s * P for P in cert.storages), multipliers=s * cert.multipliers,
                        c=s * cert.c)
        ver = verify_certificate(forged)
        assert ver.margins["lmi"] == pytest.approx(verify_certificate(cert).margins["lmi"], rel=1e-6)
        if holds:
            assert ver.ok, ver.failures
        else:
            assert ver.failures == ("P − C_ijᵀC_ij is not positive definite with margin "
                                    f"({ver.margins['bound']:.3g}): V does not bound the pairwise disagreement",)
        assert ver.margins["bound"] == pytest.approx(bound_at(s), rel=1e-9)


def test_a_storage_that_is_not_positive_definite_is_refused_by_name(plain):
    """λ_min(P) ≤ λ_min(P − CᵀC) is impossible to break alone (CᵀC ⪰ 0): both lines, the P line first."""
    P = plain.P
    w, v = np.linalg.eigh(P)
    Pbad = P - (w[0] - 0.5e-9 * w[-1]) * np.outer(v[:, 0], v[:, 0])
    ver = verify_certificate(_forge(plain, storages=(Pbad,)))
    pm = float(np.linalg.eigvalsh(Pbad)[0]) / _n2(Pbad)
    assert 0 < pm < VERIFY_RTOL and ver.margins["P"] == pytest.approx(pm, rel=1e-6)
    P_lines = [f for f in ver.failures if f.startswith("P is not positive definite with margin")]
    assert P_lines == [f"P is not positive definite with margin (λ_min/‖P‖ = {ver.margins['P']:.3g})"]
    assert any(f.startswith("P − C_ijᵀC_ij") for f in ver.failures)


def test_a_wrong_shape_is_refused_with_its_own_line(plain, delayed):
    assert verify_certificate(_forge(plain, storages=(plain.P, plain.P))).failures == \
        ("one storage per mode (1) is needed; the certificate has 2",)
    asym = plain.P.copy()
    asym[0, 1] += 1e-9
    assert verify_certificate(_forge(plain, storages=(asym,))).failures == \
        (f"P must be a finite symmetric ({plain.loop.dim}, {plain.loop.dim}) matrix",)
    assert verify_certificate(_forge(plain, multipliers=plain.multipliers[:-1])).failures == \
        (f"the multipliers must have shape ({len(plain.problem.sets)}, 2): one row per firing set",)
    Ps = list(delayed.storages)
    Ps[1] = np.full_like(Ps[1], np.nan)
    assert verify_certificate(_forge(delayed, storages=tuple(Ps))).failures == \
        ("mode 1: P must be a finite symmetric matrix of size " f"{Ps[1].shape[0]}",)
    assert verify_certificate(_forge(delayed, multipliers=delayed.multipliers[:, :1])).failures == \
        (f"the multipliers must have shape ({delayed.lmis}, 2): one row per transition",)


# -- the intersample bound ---------------------------------------------------------------------------------------
def _flow_pair_max(cert, taus):
    """``max_ij ‖(x_i − x_j)(t_{μ−1} + τ) P^{-1/2}‖²`` from the plant's flow (eq:agents), per τ, independently:
    x(t+τ) = e^{Aτ} x(t) + ∫₀^τ e^{As} ds B u(t), with x(t_{μ−1}) and u(t_{μ−1}) read from ξ by the loop's maps."""
    loop, P = cert.loop, cert.P
    A, B, n, N = loop.system.A, loop.system.B, loop.n, loop.N
    w, v = np.linalg.eigh(P)
    Pmh = v @ np.diag(w ** -0.5) @ v.T
    out = []
    for tau in taus:
        E = sla.expm(np.block([[A, B], [np.zeros((B.shape[1], n + B.shape[1]))]]) * tau)
        Phi, Gam = E[:n, :n], E[:n, n:]
        F = np.kron(np.eye(N), Phi) @ loop.x_prev + np.kron(np.eye(N), Gam) @ loop.u_prev
        best = 0.0
        for i in range(N):
            for j in range(i + 1, N):
                best = max(best, _n2((F[i * n:(i + 1) * n] - F[j * n:(j + 1) * n]) @ Pmh) ** 2)
        out.append(best)
    return np.array(out)


def test_the_intersample_bound_covers_a_ten_times_finer_grid(plain):
    from petlab.certificates import INTERSAMPLE_POINTS

    fine = _flow_pair_max(plain, np.linspace(0.0, H, 10 * INTERSAMPLE_POINTS))
    coarse = _flow_pair_max(plain, np.linspace(0.0, H, INTERSAMPLE_POINTS))
    assert plain.intersample_grid == pytest.approx(coarse.max(), rel=1e-9)
    assert plain.intersample_factor >= fine.max() >= coarse.max() * (1 - 1e-12)
    assert plain.intersample_bound == pytest.approx(plain.intersample_factor * plain.V_inf, rel=1e-12)
    assert plain.intersample_factor < 1.5 * fine.max()  # a bound, and a tight one
    # at τ = 0 the pairs at the samples: V bounds them through P ⪰ CᵀC
    assert fine[0] == pytest.approx(float(plain.pair_factor.max()), rel=1e-9)


def test_a_non_finite_multiplier_comes_first_even_after_a_structure_failure(delayed):
    """A NaN where an agent is in its dead time breaks two rules: the non-finite line is the first."""
    tau = delayed.multipliers.copy()
    frees = np.array([tr.free for tr in delayed.problem.trans])
    r, i = np.argwhere(~frees)[0]
    tau[r, i] = np.nan
    ver = verify_certificate(_forge(delayed, multipliers=tau))
    assert not ver.ok and len(ver.failures) == 2
    assert ver.failures[0].startswith("a multiplier is negative or not finite")
    assert ver.failures[1] == f"transition {r}: agent {i + 1} is in its dead time but has a multiplier"


@pytest.mark.parametrize("missing", ["storages", "multipliers", "rate", "problem"])
def test_a_certificate_without_its_numbers_has_nothing_to_check(plain, missing):
    ver = verify_certificate(_forge(plain, **{missing: None}))
    assert not ver.ok and ver.margins == {} and ver.failures == ("the certificate has no storage function to check",)


def test_a_verification_cannot_be_changed_after_the_fact(plain):
    import dataclasses

    ver = verify_certificate(plain)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ver.ok = False
    assert ver.ok


def test_the_verifier_refuses_what_is_not_a_certificate():
    import petlab

    with pytest.raises(petlab.PetlabTypeError, match="cert must be a petlab.certificates.Certificate; got dict"):
        verify_certificate({})
