"""Tests added for mutants of petlab/preflight.py that survived a mutation run (issue 20, ``make mutation``).

Each checks a documented rule of the pre-flight checks against a number written out here (the units' powers,
"at most max_value", "half the available memory", "10⁷ periods"), not against the module's own constants.
"""

import dataclasses
import math

import numpy as np
import pytest

import petlab
from petlab import preflight
from petlab.config import run_config

VE = petlab.PetlabValueError


@pytest.mark.parametrize("text, nbytes", [
    ("1 B", 1), ("3", 3), ("1 kB", 1000), ("2k", 2000), ("1 MB", 10**6), ("1m", 10**6), ("1 GB", 10**9),
    ("1g", 10**9), ("1 TB", 10**12), ("1t", 10**12), ("1 KiB", 1024), ("1 MiB", 1024**2), ("1 GiB", 1024**3),
    ("1 TiB", 1024**4), ("1.5 kib", 1536),
])
def test_every_memory_unit_is_its_power_of_1000_or_1024(text, nbytes):
    assert preflight.parse_memory_limit("memory_limit", text) == nbytes


def test_a_count_equal_to_its_maximum_is_accepted():
    """check_count accepts a count of at most max_value: max_value itself passes, the next integer does not."""
    assert preflight.check_count("T/h", 10.0, max_value=10) == 10
    with pytest.raises(VE, match=r"T/h = 11 is too large a count \(at most 10\)"):
        preflight.check_count("T/h", 11.0, max_value=10)


def test_the_default_memory_limit_is_half_the_available_memory(monkeypatch):
    monkeypatch.setattr(preflight, "estimate_available_memory", lambda: 8 * 2**30)
    assert preflight.memory_limit_bytes() == 4 * 2**30
    monkeypatch.setattr(preflight, "estimate_available_memory", lambda: None)
    assert preflight.memory_limit_bytes() == 4 * 2**30  # unknown: 4 GiB
    with pytest.raises(VE, match=r"above the memory limit of 4 GiB \(0.5 of the available memory\)"):
        preflight.check_memory(5 * 2**30)


def test_a_nan_memory_estimate_is_refused_as_such():
    assert preflight.check_memory(0.0, limit_bytes="1 kB") == 1000  # >= 0 is allowed: nothing to allocate
    with pytest.raises(VE, match="estimated_bytes must be a number >= 0; got nan"):
        preflight.check_memory(math.nan, limit_bytes="1 GiB")
    with pytest.raises(VE, match="estimated_bytes must be a number >= 0; got -1"):
        preflight.check_memory(-1.0, limit_bytes="1 GiB")


def test_a_delay_bound_of_more_than_ten_million_periods_is_refused_by_its_count(paper_config):
    """p = ⌈d/h⌉ at most 10⁷ (MAX_DELAY_STEPS, 'far beyond any delay the paper studies'): 1.05·10⁷ is refused."""
    with pytest.raises(VE, match=r"trigger.delay_bound / trigger.sampling_period .* = 1.05e\+07 is too large a count "
                                 r"\(at most 1e\+07\)"):
        run_config(paper_config.replace(delay_bound=0.002 * 1.05e7), horizon=0.04)
    from petlab import bounds  # Theorem 3's p, with the same limit

    assert bounds.delay_steps(0.002 * 1e7, 0.002) == 10**7
    with pytest.raises(VE, match=r"delay_bound / sampling_period = 1.05e\+07 is too large a count \(at most 1e\+07\)"):
        bounds.delay_steps(0.002 * 1.05e7, 0.002)


def test_the_sampled_loop_report_is_frozen(paper_system):
    """Reports are cached per design and h (sampled_loop): one that could be changed would change the cache."""
    rep = preflight.sampled_loop(paper_system, 0.002)
    with pytest.raises(dataclasses.FrozenInstanceError):
        rep.stable = False
    assert preflight.sampled_loop(paper_system, 0.002) is rep


def _two_integrators(p=0.1):
    """ẋ_i = u_i, two agents, P = p (eq:LMI: −2p² + αp < 0 holds for α = 0.02 < 2p): λ₂ = λ_max = 2, c = 1/2,
    c₁ = 1, F = −p, so the one disagreement block is 1 − λc₁p h = 1 − 2ph and the loop is stable iff h < 1/p."""
    g = petlab.Graph.from_edges([[1, 2]])
    return petlab.MultiAgentSystem((np.zeros((1, 1)), np.ones((1, 1))), g, P=np.array([[p]]), alpha=0.02)


@pytest.mark.parametrize("h_hi", [100.0, 13.0, 1e4])
def test_the_largest_stable_period_is_the_closed_form_one_over_p(h_hi):
    """h_max = 1/p = 10 s by the closed form above, whatever upper end the search starts from (the halving
    from 100 s stops at 6.25 s, from 10⁴ s at 9.77 s, from 13 s at 6.5 s)."""
    system = _two_integrators()
    h_max = preflight.largest_stable_sampling_period(system, h_hi)
    assert h_max == pytest.approx(10.0, rel=2e-4) and h_max < 10.0


def test_a_period_at_which_the_loop_overflows_counts_as_unstable(paper_system):
    """e^{Ah} overflows for the example's unstable A at h = 10⁵ s: refused by sampled_loop, and an unstable end of
    the search for largest_stable_sampling_period (which still finds the boundary)."""
    with pytest.raises(VE, match=r"sampling_period = 100000 is too large for these dynamics: e\^\(A h\) .* overflows"):
        preflight.sampled_loop(paper_system, 1e5)
    h_max = preflight.largest_stable_sampling_period(paper_system, 1e5)
    assert preflight.sampled_loop(paper_system, h_max).stable
    assert not preflight.sampled_loop(paper_system, h_max * 1.001).stable


def test_a_mode_of_modulus_exactly_one_is_not_stable():
    """p = 1/8, h = 8 s: the disagreement block is 1 − 2·(1/8)·8 = −1 exactly (dyadic numbers): the disagreement
    flips sign forever and does not decay, so the loop is not stable."""
    rep = preflight.sampled_loop(_two_integrators(0.125), 8.0)
    assert rep.worst_radius == 1.0 and rep.stable is False
    assert preflight.sampled_loop(_two_integrators(0.125), 7.0).stable  # |1 − 7/4| = 3/4


def test_a_memory_limit_above_two_to_the_62_bytes_is_refused():
    assert preflight.parse_memory_limit("memory_limit", 2.0**62) == 2**62
    with pytest.raises(VE, match=r"memory_limit = 9.22e\+18 bytes is out of range; allowed: memory_limit <= 4.6e18"):
        preflight.parse_memory_limit("memory_limit", 2.0**63)


def test_available_memory_is_memavailable_in_kib(monkeypatch):
    """/proc/meminfo gives MemAvailable in kB (kibibytes): 'MemAvailable:  2048 kB' is 2048 · 1024 bytes."""
    import io

    text = "MemTotal:       16384 kB\nMemFree:         1000 kB\nMemAvailable:    2048 kB\n"
    monkeypatch.setattr(preflight, "open", lambda *a, **k: io.StringIO(text), raising=False)
    assert preflight.estimate_available_memory() == 2048 * 1024


@pytest.mark.parametrize("h_hi", [5.0, 13.5, 9.3])
def test_the_search_restarts_below_an_unstable_grid_point_of_an_oscillator(h_hi):
    """ẋ = [[0, 3], [−3, 0]]x + [0, 1]ᵀu, two agents: stability is not monotone in h (stable windows above the first
    boundary, near the pathological periods kπ/3).  From these upper ends the halving lands in such a window, the
    bisection finds that window's edge, the grid below it has unstable points and the search restarts; it must end
    at the first boundary from h = 0, found here by scanning ρ(G + λ₂c₁ΓF) (G, Γ from scipy's expm of the augmented
    matrix, λ₂ = 2) on a fine grid and bisecting."""
    import numpy as np
    import scipy.linalg as sla

    A, B = np.array([[0.0, 3.0], [-3.0, 0.0]]), np.array([[0.0], [1.0]])
    system = petlab.MultiAgentSystem((A, B), petlab.Graph.from_edges([[1, 2]]), alpha=0.02)
    F, c1 = -B.T @ system.P, system.c1

    def radius(h):
        M = sla.expm(np.block([[A, B], [np.zeros((1, 3))]]) * h)
        G, Gamma = M[:2, :2], M[:2, 2:]
        return max(abs(np.linalg.eigvals(G + 2.0 * c1 * Gamma @ F)))

    hs = np.linspace(1e-3, 1.5, 1501)
    k = next(i for i, h in enumerate(hs) if radius(h) >= 1)
    lo, hi = hs[k - 1], hs[k]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) < 1 else (lo, mid)
    first = lo
    assert radius(h_hi / 2) < 1 or radius(h_hi / 4) < 1 or radius(h_hi / 8) < 1  # a window above the boundary
    assert preflight.largest_stable_sampling_period(system, h_hi) == pytest.approx(first, rel=2e-4)


@pytest.mark.parametrize("rtol", [0.0, 1.0, -0.1, 1.5])
def test_the_search_tolerance_must_lie_strictly_between_zero_and_one(rtol, paper_system):
    """rtol = 0 would bisect forever (a bracket of floats never shrinks below one spacing), rtol ≥ 1 is no search."""
    with pytest.raises(VE, match=r"rtol = \S+ is out of range; allowed: rtol > 0 and rtol < 1"):
        preflight.largest_stable_sampling_period(paper_system, 1.0, rtol=rtol)


def test_one_unstable_grid_point_restarts_the_search_below_it(paper_system, monkeypatch):
    """A stability map (stubbed) stable below 0.8 except on the narrow window [0.298, 0.302], which holds exactly
    one point of the 64-point grid below the first boundary: the search restarts below that point and returns the
    window's lower edge, the first boundary seen from h = 0 (kills bad[0] → bad[1], which has no second point)."""
    calls = []

    def stable(system, lambdas, h):
        calls.append(h)
        return h < 0.8 and not (0.298 <= h <= 0.302)

    monkeypatch.setattr(preflight, "_stable_at", stable)
    h = preflight.largest_stable_sampling_period(paper_system, 1.0, rtol=1e-4)
    assert 0.298 * (1 - 2e-4) <= h < 0.298
    grid = [g for g in np.linspace(0.8 / 64, 0.8, 64)]
    assert sum(0.298 <= g * (1 - 1e-4) <= 0.302 for g in grid) == 1  # the premise: one grid point in the window
