"""The lifted loop with messages in flight (petlab.certificates) against the kernel, and its certificates."""

import numpy as np
import pytest

import petlab
from petlab.certificates import (
    DelaySet,
    attack_delayed,
    certify_delayed,
    delay_set,
    delayed_loop,
    problem_size,
    trigger_forms,
    verify_certificate,
)
from petlab.certificates.modes import network
from petlab.strategies import get_strategy


@pytest.fixture(scope="module")
def two(two_agents):
    return two_agents


def _run(system, rule, p, mode, seed, horizon=1.0, x0=None):
    rng = np.random.default_rng(seed)
    x0 = rng.normal(size=(system.N, system.n)) if x0 is None else x0
    delays = petlab.RandomDelay([0.002 * k for k in range(p + 1)], mode=mode)
    return petlab.simulate(system, x0, sampling_period=0.002, horizon=horizon, strategy=rule, eta=0.05, sigma=0.05,
                           delays=delays, delay_bound=0.002 * p, seed=seed, record="full", record_models=True)


@pytest.mark.parametrize("which,mode", [("two", "same"), ("paper", "same"), ("paper", "per-neighbour")])
def test_one_lifted_step_is_one_kernel_step(two, paper_system, which, mode):
    """ξ_{μ+1} = (I + Δ_t) ξ_μ for the transition the kernel took (arrivals, firing set, delayed channels), at
    every instant of runs with every delay 0 … p; the kernel's firing decision of every free agent is the sign of
    the quadratic form with the arrivals of that instant; every transition taken is one of the enumerated ones."""
    system = two if which == "two" else paper_system
    p = 3
    rule = get_strategy(f"relative:models=1,dead_time={p}")
    loop = delayed_loop(system, 0.002, 0.002 * p, mode=mode)
    modes, trans = network(loop)
    index = {m: k for k, m in enumerate(modes)}
    known = {(a, tuple(ar), tuple(f), tuple(d)) for a, _, ar, f, d, _ in trans}
    seen_sets, seen_arrivals, checked = set(), set(), 0
    for seed in range(3):
        res = _run(system, rule, p, mode, seed)
        tr = loop.trace(res)
        xi = tr.xi
        scale = np.abs(xi).max()
        for k in range(len(xi) - 1):
            arr, fired, dly = tr.transitions[k]
            assert np.array_equal(fired, tr.fired[k])
            M = np.eye(loop.dim) + loop.step_delta(arr, fired, dly)
            assert np.abs(M @ xi[k] - xi[k + 1]).max() < 1e-10 * scale, k
            m = tr.modes[k]
            assert (index[m], tuple(arr), tuple(fired), tuple(dly)) in known
            f = trigger_forms(loop, rule, sigma=0.05, eta=0.05, b=1.0, delay_bound=0.002 * p, arrived=arr)
            Q, kap = f.Q, f.kappa
            for i in range(system.N):
                if m[i][0] >= loop.dead_time:
                    assert (xi[k] @ Q[i] @ xi[k] > kap[i]) == fired[i]
                else:
                    assert not fired[i]
            seen_sets.add(tuple(fired))
            seen_arrivals.add(tuple(arr))
            checked += 1
    # two agents start mirrored about their mean and stay so (both fire together); four agents do not
    assert checked > 1000 and len(seen_sets) >= (2 if which == "two" else 4) and len(seen_arrivals) >= 2


def test_problem_sizes(two, paper_system):
    """The counts the module notes state: N = 2 with p = 7 is 196 storages and 576 LMIs; the paper's example 38 416
    and 331 776 (each agent: 14 modes and 24 transitions)."""
    assert problem_size(two, 0.014, sampling_period=0.002)["modes"] == 196
    assert problem_size(two, 0.014, sampling_period=0.002)["lmis"] == 576
    big = problem_size(paper_system, 0.014, sampling_period=0.002)
    assert (big["modes"], big["lmis"], big["largest_lmi"]) == (14 ** 4, 24 ** 4, 22)


def test_delay_sets():
    assert delay_set(0.014, 0.002) == DelaySet(0, 7, "same")
    assert delay_set((0.004, 0.0141), 0.002).p_max == 8
    assert delay_set(petlab.RandomDelay([0.010, 0.014], mode="per-neighbour"), 0.002) == \
        DelaySet(5, 7, "per-neighbour")
    with pytest.raises(petlab.PetlabValueError, match="delays=None"):
        delay_set(0.0, 0.002)


def test_a_certificate_with_delays_is_verified_and_the_verifier_refuses_a_broken_one(two):
    cert = certify_delayed(two, "theorem3-state:dead_time=2", sampling_period=0.002, delays=0.004, sigma=0.5,
                           eta=1.0, rate=0.1)
    assert cert.status == "certified", cert.message
    assert verify_certificate(cert).ok and cert.margins["lmi"] >= 1e-9
    assert cert.modes == 16 and cert.lmis == 81
    # one storage changed: the re-check refuses
    import copy

    broken = copy.copy(cert)
    broken.storages = tuple(P * 0.5 if k == 3 else P.copy() for k, P in enumerate(cert.storages))
    assert not verify_certificate(broken).ok
    # a multiplier's sign flipped
    bad = copy.copy(cert)
    bad.multipliers = cert.multipliers.copy()
    r, i = np.argwhere(cert.multipliers > 0)[0]
    bad.multipliers[r, i] = -cert.multipliers[r, i]
    assert not verify_certificate(bad).ok


def test_a_rule_without_the_dead_time_is_refused(two):
    with pytest.raises(petlab.PetlabValueError, match=r"dead time of 0 steps.*needs at least 2.*with_dead_time"):
        certify_delayed(two, "theorem3-state", sampling_period=0.002, delays=0.004, sigma=0.5, eta=1.0)


def test_the_attack_does_not_break_a_certificate_with_delays(two):
    """Worst directions of the storage × longest / shortest / alternating / random delays, V and every pair
    under the envelope; the envelope is also touched (the attack is not vacuous: its largest ratio > 0.5)."""
    cert = certify_delayed(two, "theorem3-state:dead_time=2", sampling_period=0.002, delays=0.004, sigma=0.5,
                           eta=1.0, rate=0.1)
    rep = attack_delayed(cert, starts=2, seeds=2, steps=600, sizes=(1.0, 100.0))
    assert rep.held, rep.worst
    assert rep.runs == 2 * 2 * 5 + 2 * 2 and 0.5 < rep.max_ratio <= 1 + 1e-9 and rep.max_pair_ratio <= 1 + 1e-9


def test_the_attack_breaks_a_forged_certificate_with_delays(two):
    """A rate fifty times the certified one (the envelope decays too fast): the attack finds V above it."""
    import copy

    cert = certify_delayed(two, "theorem3-state:dead_time=2", sampling_period=0.002, delays=0.004, sigma=0.5,
                           eta=1.0, rate=0.1)
    forged = copy.copy(cert)
    forged.rate, forged.lam, forged.V_inf = cert.rate * 50, 1 - 0.002 * cert.rate * 50, cert.V_inf / 50
    rep = attack_delayed(forged, starts=2, seeds=1, steps=1500, sizes=(100.0,))
    assert not rep.held and rep.max_ratio > 1


def test_the_mirror_symmetry_loses_nothing(two):
    """With the relabelling 1 ↔ 2 half the storages and LMIs are solved; the certificate (re-checked on every
    transition) has the same V_inf as the one without the symmetry."""
    from petlab.certificates import Delayed, search_rate

    kw = dict(sampling_period=0.002, delays=0.004, sigma=0.5, eta=1.0)
    sym = certify_delayed(two, "theorem3-state:dead_time=2", rate=0.1, **kw)
    assert sym.problem.sym is not None and len(sym.problem.rep_rows) < sym.lmis
    full = search_rate(Delayed(sym.loop, sym.forms, mirror=False), rate=0.1)
    assert full.problem.sym is None and len(full.problem.rep_rows) == full.lmis
    assert sym.certified and full.certified and verify_certificate(sym).ok
    assert sym.V_inf == pytest.approx(full.V_inf, rel=1e-4)


def test_max_sigma_with_delays(two):
    """σ_max with delays of 0–1 step: each σ certified with the delays (not the loop without delays)."""
    from petlab.certificates import DelayedCertificate

    s = petlab.max_sigma(two, "theorem3-state:dead_time=1", sampling_period=0.002, eta=1.0, delays=0.002,
                         delay_bound=0.002, tol=0.2)
    assert s.sigma_max is not None and isinstance(s.certificate, DelayedCertificate) and s.certificate.certified
    assert s.certificate.delays.p_max == 1 and verify_certificate(s.certificate).ok


def test_reduced_regions_are_refused_with_delays(two):
    with pytest.raises(petlab.PetlabValueError, match="regions='all' only"):
        petlab.certify(two, "theorem2:dead_time=2", sampling_period=0.002, sigma=0.3, eta=1.0, delays=0.004,
                       regions="per-agent")
    with pytest.raises(petlab.PetlabValueError, match="unknown regions 'some'"):
        petlab.certify(two, "theorem2:dead_time=2", sampling_period=0.002, sigma=0.3, eta=1.0, delays=0.004,
                       regions="some")
