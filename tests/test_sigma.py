"""σ without an artificial cap: the kernel at σ ≥ 1, certificates past 1, the σ search's growth, the rate walk, and
the empirical stability edge (petlab.certificates.edge) against a brute-force grid."""

import numpy as np
import pytest

import petlab
from petlab.certificates import is_bounded, max_sigma, search_rate, stability_edge, steady_disagreement
from petlab.certificates.edge import EDGE_CAP, EDGE_FLOOR, EDGE_GROWTH, edge_starts
from petlab.certificates.search import lifted_problem

H = 0.002


def test_the_kernel_runs_the_papers_rules_at_sigma_above_one(paper_config):
    """σ = 5 is a threshold like any other for the kernel: the run is finite and broadcasts less than at σ = 0.5."""
    s = paper_config.system()
    counts = [petlab.simulate(s, paper_config.x0, sampling_period=H, horizon=2.0, eta=10.85, sigma=sg,
                              strategy="theorem2").broadcast_counts.sum() for sg in (0.5, 5.0)]
    assert counts[1] < counts[0]


def test_theorem2_is_certified_past_sigma_one_without_delays(paper_system):
    """The LMIs do not need σ < 1: theorem2 on the paper's example is certified at σ = 2 (FINDINGS: σ_max 4.49)."""
    cert = petlab.certify(paper_system, "theorem2", sampling_period=H, sigma=2.0, eta=10.85, rate=0.01)
    assert cert.certified and cert.sigma == 2.0, cert.message


def test_the_sigma_search_without_a_cap_grows_then_bisects_in_log_sigma(two_agents):
    """From σ = 0.5 the bracket grows ×4 while certified, then is bisected in log σ: σ_max > 1, the bracket's upper
    end was tried and refused, its width is within the tolerance; a certificate at a fraction of σ_max is given."""
    srch = max_sigma(two_agents, "theorem2", sampling_period=H, eta=1.0, tol=0.05, fraction=0.5)
    lo, hi = srch.bracket
    assert srch.sigma_max == lo and lo > 1 and (hi - lo) <= 0.05 * hi
    tried = dict(srch.evaluations)
    assert tried[hi] != "certified" and tried[lo] == "certified"
    assert [s for s, _ in srch.evaluations][:2] == [0.5, 2.0]
    assert srch.certificate.certified and srch.certificate.sigma == lo
    frac = srch.fraction_certificate
    assert frac.certified and frac.sigma == pytest.approx(0.5 * lo) and frac.V_inf < srch.certificate.V_inf


def test_the_capped_and_the_free_search_agree_below_one(two_agents):
    """For a rule whose σ_max is below 1 (the relative rule) the search without a cap finds what the bisection of
    (0, 1) finds, within their tolerances."""
    kw = dict(sampling_period=H, eta=1.0, tol=0.02)
    free = max_sigma(two_agents, "relative:models=1,eta=1", **kw)
    capped = max_sigma(two_agents, "relative:models=1,eta=1", sigma_hi=1.0, **kw)
    assert free.sigma_max < 1 and capped.sigma_max < 1
    np.testing.assert_allclose(free.sigma_max, capped.sigma_max, rtol=0.05)


def test_the_rate_walk_finds_the_bound_of_the_full_search_in_fewer_solves(two_agents):
    """From a start near the best rate the walk (×1.4 while V_inf falls, one parabola) uses at most its solves and
    ends within 2 % of the bracket-and-golden search's V_inf."""
    def problem():
        return lifted_problem(two_agents, "theorem3-state", sampling_period=H, sigma=0.5, eta=10.85,
                              delay_bound=0.014)

    full = search_rate(problem())
    walk = search_rate(problem(), start=0.3, max_solves=5)
    assert full.certified and walk.certified and walk.solves <= 5 < full.solves
    assert walk.V_inf <= full.V_inf * 1.02


def test_the_boundedness_criterion():
    """Finite, below the cap, and the last quarter's peak at most ×2 the second quarter's (or 1): bounded."""
    assert is_bounded([1.0, 3.0], [1.9, 5.9])
    assert not is_bounded([1.0, 3.0], [1.9, 6.1])  # one run grew past ×2
    assert is_bounded([1e-3], [EDGE_GROWTH * EDGE_FLOOR])  # converged runs wander below the floor
    assert not is_bounded([EDGE_CAP], [EDGE_CAP])
    assert not is_bounded([1.0], [np.nan]) and not is_bounded([1.0], [np.inf])


def test_the_edge_search_brackets_the_switch_of_a_brute_force_grid(paper_config):
    """On a grid of σ (a factor 2 apart) boundedness switches once; the bisection's edge lies between the last bounded
    and the first unbounded grid point, and is itself bounded."""
    s, x0 = paper_config.system(), paper_config.x0
    kw = dict(sampling_period=H, x0=x0, eta=10.85, horizon=30.0, starts=4, decimate=25)
    edge = stability_edge(s, "theorem2", start=100.0, rtol=0.1, **kw)
    grid = 100.0 * 2.0 ** np.arange(-3, 8)
    flags = [stability_edge(s, "theorem2", start=float(g), rtol=10.0, growth=1e9, sigma_cap=float(g), **kw)
             .evaluations[0][1] for g in grid]
    switch = int(np.argmin(flags))
    assert all(flags[:switch]) and not any(flags[switch:]), flags
    assert grid[switch - 1] <= edge.sigma_edge * 1.1 and edge.sigma_edge < grid[switch]
    assert edge.bracket[1] / edge.bracket[0] <= 1.1 and edge.runs == 4


def test_the_steady_disagreement_is_the_last_quarters_peak_of_the_edge_runs(paper_config):
    """At one σ, the runs of the edge search and of ``steady_disagreement`` are the same: the same largest disagreement
    of the last quarter; more starts can only raise it."""
    s, x0 = paper_config.system(), paper_config.x0
    kw = dict(sampling_period=H, x0=x0, eta=10.85, horizon=10.0, starts=3, decimate=25)
    edge = stability_edge(s, "theorem2", start=0.5, rtol=10.0, growth=1e9, sigma_cap=0.5, **kw)
    peak = steady_disagreement(s, "theorem2", sigma=0.5, **kw)
    assert edge.evaluations[0][0] == 0.5 and peak == edge.evaluations[0][2]
    assert 0 < peak <= steady_disagreement(s, "theorem2", sigma=0.5, **dict(kw, starts=6))


def test_the_edge_starts_hold_the_papers_state_and_the_storages_directions(paper_config, two_agents):
    """The reference state first, then the certificate's eigen-directions (both signs) at its scale, then random."""
    cert = petlab.certify(two_agents, "theorem2", sampling_period=H, sigma=0.5, eta=1.0, rate=0.1)
    x0 = np.array([[1.0, 0.0], [-1.0, 0.5]])
    st = edge_starts(x0, count=8, certificate=cert)
    assert st.shape == (8, 2, 2) and np.array_equal(st[0], x0)
    scale = np.linalg.norm(x0 - x0.mean(axis=0))
    np.testing.assert_allclose([np.linalg.norm(x) for x in st[1:5]], scale)
    np.testing.assert_allclose(st[1], -st[2])
