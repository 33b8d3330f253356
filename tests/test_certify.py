"""Certificates (petlab.certificates): solved, re-checked in floating point, refused when they should be, attacked.

Two agents of the paper's dynamics on one edge (dim ξ = 6, four firing sets) keep the SDPs small;
the paper's example itself is certified by ``make certify`` and timed in the bench.
"""

import numpy as np
import pytest

import petlab
from petlab import PetlabValueError
from petlab.certificates import (
    RATE_FLOOR,
    SIGMA_FLOOR,
    VERIFY_RTOL,
    Certificate,
    FiringSets,
    attack_certificate,
    certify,
    lifted_loop,
    max_sigma,
    search_rate,
    verify_certificate,
)
from petlab.certificates.search import lifted_problem
from petlab.certificates.symmetry import mirror
from petlab.strategies import Strategy, const, quad

H = 0.002


@pytest.fixture(scope="module")
def two(two_agents):
    return two_agents


class RelativeEta(Strategy):
    """The relative rule with the paper's models and an η: ‖e‖² > σ‖z‖² + η."""

    name = "test-relative-eta"

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        return [quad("z", np.eye(ctx.n), ctx.sigma), const(ctx.eta)]


@pytest.fixture(scope="module")
def cert(two):
    return certify(two, "theorem2", sampling_period=H, sigma=0.3, eta=1.0)


def test_a_certificate_is_verified_and_gives_its_bounds(cert):
    assert cert.status == "certified", cert.message
    assert 0 < cert.rate and cert.lam == pytest.approx(1 - H * cert.rate)
    assert cert.margins["lmi"] >= VERIFY_RTOL and cert.margins["P"] >= VERIFY_RTOL
    assert cert.margins["bound"] >= VERIFY_RTOL and cert.margins["multipliers"] >= 0
    assert cert.V_inf == pytest.approx(cert.c / (1 - cert.lam))
    assert 0 < cert.pair_bound <= cert.V_inf  # P ⪰ C_ijᵀC_ij: V bounds every pair at the samples
    assert cert.intersample_bound >= cert.pair_bound  # τ = 0 is on the grid
    ver = verify_certificate(cert)
    assert ver.ok and not ver.failures
    assert cert.summary()["status"] == "certified"


def test_eta_scales_the_bound_not_the_feasibility(two):
    a = certify(two, RelativeEta(), sampling_period=H, sigma=0.2, eta=1.0, rate=0.05)
    b = certify(two, RelativeEta(), sampling_period=H, sigma=0.2, eta=4.0, rate=0.05)
    z = certify(two, RelativeEta(), sampling_period=H, sigma=0.2, eta=0.0, rate=0.05)
    assert a.certified and b.certified and z.certified
    assert b.V_inf == pytest.approx(4 * a.V_inf, rel=1e-3)
    assert z.V_inf == 0.0


def _problem(two, **kw):
    prob = lifted_problem(two, "theorem2", sampling_period=H, sigma=0.3, eta=1.0)
    return prob.loop, prob.forms, FiringSets(prob.loop, prob.forms, **kw)


def test_the_mirror_symmetry_loses_nothing(two):
    loop, forms, half_prob = _problem(two)
    T = mirror(loop)[0]
    assert half_prob.mirror is not None and np.array_equal(half_prob.mirror, T)
    assert np.allclose(T @ T, np.eye(loop.dim))
    sets = half_prob.sets
    for S in sets:  # the relabelling maps the map of S to the map of the mirrored set
        np.testing.assert_allclose(T @ loop.step_matrix(S) @ T, loop.step_matrix(tuple(reversed(S))), atol=1e-14)
    full = search_rate(FiringSets(loop, forms, mirror=False), rate=0.3)
    half = search_rate(half_prob, rate=0.3)
    assert full.certified and half.certified  # the mirrored one verified on every firing set
    assert half.V_inf == pytest.approx(full.V_inf, rel=1e-4)
    assert half.multipliers.shape == full.multipliers.shape == (4, 2)


def test_dropping_a_firing_set_is_refused(two, cert):
    loop, forms, every = _problem(two)
    sets = every.sets
    empty = sets[0]
    assert not any(empty)
    # the never-firing map has spectral radius > 1: no P satisfies its LMI without the "does not fire" multipliers
    assert np.max(np.abs(np.linalg.eigvals(loop.step_matrix(empty)))) > 1
    prob = FiringSets(loop, forms, sets=sets[1:], mirror=False)
    status, P, tau = prob.solve(cert.rate)
    assert status == "optimal"
    tau_full = np.vstack([np.zeros((1, loop.N)), np.maximum(tau, 0)])
    forged = Certificate(status="certified", message="", strategy=forms.strategy, sampling_period=H, sigma=0.3,
                         eta=1.0, b=1.0, rate=cert.rate, lam=1 - H * cert.rate, c=cert.c * 10, storages=((P + P.T) / 2,),
                         multipliers=tau_full, loop=loop, forms=forms, problem=every)
    ver = verify_certificate(forged)
    assert not ver.ok and any("firing set {}" in f for f in ver.failures)


def test_a_multiplier_without_its_sign_is_refused(two, cert):
    loop, forms, every = _problem(two)
    last = len(every.sets) - 1  # every agent fires: agent 1's "fires" multiplier left without its sign
    prob = FiringSets(loop, forms, free=(last, 0))
    status, P, tau = prob.solve(cert.rate)
    assert status == "optimal" and tau[last, 0] < 0  # the solver uses the freedom
    forged = Certificate(status="certified", message="", strategy=forms.strategy, sampling_period=H, sigma=0.3,
                         eta=1.0, b=1.0, rate=cert.rate, lam=1 - H * cert.rate, c=prob.c.value * H,
                         storages=((P + P.T) / 2,), multipliers=tau, loop=loop, forms=forms, problem=every)
    ver = verify_certificate(forged)
    assert not ver.ok and any("multiplier is negative" in f for f in ver.failures)


def test_a_perturbed_storage_is_refused(cert):
    forged = Certificate(**{**cert.__dict__, "storages": (0.5 * cert.P,)})
    ver = verify_certificate(forged)
    assert not ver.ok and any("does not bound the pairwise disagreement" in f for f in ver.failures)


def test_sigma_past_what_holds_has_no_certificate(two):
    search = max_sigma(two, RelativeEta(), sampling_period=H, eta=1.0, sigma_hi=50.0, tol=0.05)
    assert search.sigma_max is not None and 0 < search.sigma_max < 50
    assert search.certificate.certified and search.certificate.sigma == search.sigma_max
    lo, hi = search.bracket
    assert hi - lo <= 0.05 * hi + 1e-12
    above = certify(two, RelativeEta(), sampling_period=H, sigma=hi, eta=1.0, rate=RATE_FLOOR)
    assert above.status == "infeasible"
    assert ("%s" % hi, "infeasible") in [("%s" % s, st) for s, st in search.evaluations]


def test_h_above_the_sampled_loop_limit_is_infeasible(two):
    h_max = petlab.preflight.largest_stable_sampling_period(two, 1.0)
    cert = certify(two, "theorem2", sampling_period=1.2 * h_max, sigma=0.3, eta=1.0)
    assert cert.status == "infeasible"
    assert "no solution for any decay rate" in cert.message and "not a proof that it diverges" in cert.message
    with pytest.raises(PetlabValueError, match="has no storage function"):
        cert.V(np.zeros(6))


def test_the_attack_stays_under_the_envelope(cert):
    rep = attack_certificate(cert, runs=12, steps=1500, seed=1)
    assert rep.runs == 36 and rep.steps == 1500
    assert rep.held and rep.max_ratio <= 1 + 1e-9 and rep.max_pair_ratio <= 1 + 1e-9
    assert rep.max_ratio > 0.5  # the runs do come near the envelope (a check that can fail)


def test_the_storage_along_a_run_stays_under_its_envelope(two, cert):
    res = petlab.simulate(two, [[3.0, -1.0], [-2.0, 4.0]], sampling_period=H, horizon=2.0, strategy="theorem2",
                          eta=1.0, sigma=0.3, record="full", record_models=True)
    mu, V, env = cert.storage_trace(res)
    assert mu[0] == 1 and len(mu) == 1000 and V[0] == env[0]
    assert np.all(V <= env * (1 + 1e-9)) and V[-1] < 0.5 * V[0]
    with pytest.raises(PetlabValueError, match="record_models=True"):
        cert.storage_trace(petlab.simulate(two, [[3.0, -1.0], [-2.0, 4.0]], sampling_period=H, horizon=0.1,
                                           strategy="theorem2", eta=1.0, sigma=0.3))


def test_the_periodic_rule_has_only_the_all_fire_map(two):
    cert = certify(two, "periodic", sampling_period=H, sigma=0.3, eta=1.0, rate=0.5)
    assert cert.certified and cert.multipliers.shape == (1, 2) and cert.V_inf == 0.0


def test_the_attack_breaks_a_forged_envelope(cert):
    forged = Certificate(**{**cert.__dict__, "rate": cert.rate * 50, "lam": 1 - H * cert.rate * 50,
                            "V_inf": cert.V_inf / 50})
    rep = attack_certificate(forged, runs=4, steps=1500)
    assert not rep.held and rep.max_ratio > 1


def test_delays_go_to_the_delayed_certificate(two):
    """With delays certify() answers with a certificate with delays (a rule without a dead time is refused with one line)."""
    from petlab.certificates import DelayedCertificate

    with pytest.raises(PetlabValueError, match=r"dead time of 0 steps.*needs at least 2"):
        certify(two, "theorem2", sampling_period=H, sigma=0.3, eta=1.0, delays=0.004)
    cert = certify(two, "theorem2:dead_time=2", sampling_period=H, sigma=0.3, eta=1.0, delays=0.004, rate=0.1)
    assert isinstance(cert, DelayedCertificate) and cert.certified and verify_certificate(cert).ok
    with pytest.raises(petlab.PetlabTypeError, match="system must be"):
        certify("x", sampling_period=H)


def test_max_sigma_ends_when_no_sigma_is_certified(two):
    # above the sampled-loop limit no σ has a certificate: the search stops at SIGMA_FLOOR·σ_hi instead of halving
    # forever
    h_max = petlab.preflight.largest_stable_sampling_period(two, 1.0)
    search = max_sigma(two, "theorem2", sampling_period=1.2 * h_max, eta=1.0, sigma_hi=0.9, tol=0.2)
    assert search.sigma_max is None
    assert search.certificate.status == "infeasible"
    assert search.bracket[0] == 0.0 and search.bracket[1] <= SIGMA_FLOOR * 0.9
    assert all(status == "infeasible" for _, status in search.evaluations) and len(search.evaluations) <= 23


# ------------------------------------------------------------------------------------------------
# the rate search and regions="per-agent" (O(N) LMIs)
# ------------------------------------------------------------------------------------------------
def test_the_rate_search_finds_the_smallest_bound_nearby(two, cert):
    # the golden section stops within SEARCH_RTOL: rates 30 % either side do not do better by more than that
    from petlab.certificates import SEARCH_RTOL

    assert cert.solves <= 10
    for f in (0.7, 1.3):
        other = certify(two, "theorem2", sampling_period=H, sigma=0.3, eta=1.0, rate=f * cert.rate)
        if other.certified:
            assert cert.V_inf <= other.V_inf * (1 + 2 * SEARCH_RTOL)


@pytest.fixture(scope="module", params=["per-agent", "local"])
def per_agent(request, paper_system):
    # the paper's example is a path of four agents: 16 firing sets, 8 per-agent LMIs
    return certify(paper_system, "theorem2", sampling_period=H, sigma=0.1, eta=1.0, rate=0.1, regions=request.param)


def test_per_agent_regions_are_rechecked_on_every_firing_set(per_agent):
    cert = per_agent
    assert cert.certified, cert.message
    slacks = 3 if cert.regions == "per-agent" else 4  # "local": the remainder L_0 − Σ G_i is an LMI of its own
    assert cert.multipliers.shape == (1, 4) and cert.slacks.shape == (slacks, 14, 14)
    # the same multipliers on every firing set, as a regions="all" certificate: every one of the 16 full LMIs holds
    full = Certificate(**{**cert.__dict__, "problem": FiringSets(cert.loop, cert.forms), "slacks": None,
                          "multipliers": np.repeat(cert.multipliers, 16, axis=0)})
    ver = verify_certificate(full)
    assert ver.ok and ver.margins["lmi"] >= VERIFY_RTOL
    loop, P = cert.loop, cert.P
    for S in loop.firing_sets():  # and independently of the verifier: ξᵀ(M_SᵀPM_S − λP)ξ + S-procedure terms ≤ 0
        M = loop.step_matrix(S)
        sig = np.where(S, 1.0, -1.0)
        L = M.T @ P @ M - cert.lam * P + H * np.einsum("i,iab->ab", sig * cert.multipliers[0], cert.forms.Q)
        assert np.linalg.eigvalsh((L + L.T) / 2)[-1] < 0
    n, nx = loop.n, loop.nx
    assert np.all(P[nx:nx + n, nx + n:] == 0)  # the model-error block is block diagonal


def test_per_agent_regions_reduced_recheck_and_its_refusals(per_agent, monkeypatch):
    import petlab.certificates.reduced as R

    monkeypatch.setattr(R, "VERIFY_ALL_MAX_N", 2)  # as for N > 12: the 2N reduced LMIs themselves
    cert = per_agent
    ver = verify_certificate(cert)
    assert ver.ok and ver.margins["lmi"] >= VERIFY_RTOL
    P = cert.P.copy()
    P[8, 10] = P[10, 8] = 1e-3  # couple the model errors of agents 1 and 2: the LMI is no longer affine in S
    assert any("couples the model errors" in f for f in verify_certificate(Certificate(**{**cert.__dict__,
                                                                                           "storages": (P,)})).failures)
    bump = np.zeros((14, 14))
    bump[0, 0] = 1e3  # (a multiple of I moved between two slacks leaves every L(s) as it was: not a forgery)
    G = cert.slacks.copy()
    G[0] += bump  # a slack moved along one direction: G_1 ⪯ 0 fails and nothing compensates it
    assert any("agent 1" in f for f in verify_certificate(Certificate(**{**cert.__dict__, "slacks": G})).failures)
    if cert.regions == "local":
        G = cert.slacks.copy()
        G[0] -= bump  # G_1 ⪯ 0 still holds, the remainder L_0 − Σ G_i does not
        fails = verify_certificate(Certificate(**{**cert.__dict__, "slacks": G})).failures
        assert any("remainder" in f for f in fails)
    low = Certificate(**{**cert.__dict__, "c": cert.c * 0.5})
    assert any("worst firing set" in f for f in verify_certificate(low).failures)
    bad = Certificate(**{**cert.__dict__, "slacks": None})
    assert not verify_certificate(bad).ok


def test_per_agent_regions_attacked(per_agent):
    rep = attack_certificate(per_agent, runs=4, steps=600, seed=2)
    assert rep.held and rep.max_ratio <= 1 + 1e-9 and rep.max_pair_ratio <= 1 + 1e-9


def test_regions_is_validated(two):
    with pytest.raises(PetlabValueError, match="regions"):
        certify(two, "theorem2", sampling_period=H, sigma=0.3, eta=1.0, regions="some")
    periodic = certify(two, "periodic", sampling_period=H, sigma=0.3, eta=1.0, rate=0.5, regions="per-agent")
    assert periodic.certified and periodic.multipliers.shape == (1, 2)  # one firing set: the full LMI


def test_tree_coordinates_make_a_path_banded(paper_system):
    from petlab.certificates.reduced import tree_coordinates

    six = petlab.MultiAgentSystem((paper_system.A, paper_system.B), petlab.path_graph(6), P=paper_system.P,
                                  alpha=paper_system.alpha)
    loop = lifted_loop(six, H)
    T, block = tree_coordinates(loop)
    assert T.shape == (loop.dim, loop.dim) and np.linalg.cond(T) < 1e3 and block.max() == 2 * 6 - 2
    M = T @ loop.step_matrix((False,) * 6) @ np.linalg.inv(T)
    big = np.abs(M) > 1e-13 * np.abs(M).max()
    rows, cols = np.nonzero(big)
    assert np.max(np.abs(block[rows] - block[cols])) <= 3  # an agent's update reaches two neighbours' blocks
    ref = np.abs(loop.step_matrix((False,) * 6)) > 1e-13  # in ξ (Helmert disagreement basis) it is dense
    r0, c0 = np.nonzero(ref)
    assert np.max(np.abs(r0 - c0)) > 10
