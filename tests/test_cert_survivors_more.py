"""More survivors of the certificate modules' mutation run (data/mutation/), each killed by what it got wrong."""

import numpy as np
import pytest

import petlab
from petlab.certificates import lifted_loop, trigger_forms

H = 0.002


def test_a_trigger_needs_a_positive_sigma(two_agents):
    loop = lifted_loop(two_agents, H)
    with pytest.raises(petlab.PetlabValueError, match="sigma"):
        trigger_forms(loop, "theorem2", sigma=0.0, eta=1.0)
    forms = trigger_forms(loop, "theorem2", sigma=1e-6, eta=1.0)
    assert forms.sigma == 1e-6 and np.all(np.isfinite(forms.Q))


def test_the_trigger_forms_default_to_b_one_as_the_paper(two_agents):
    """b = 1 when not given (the paper's b, eq:etadel), for the delay-free and the delayed forms alike."""
    from petlab.certificates import delayed_loop, delayed_trigger_forms

    loop = lifted_loop(two_agents, H)
    plain = trigger_forms(loop, "theorem2", sigma=0.3, eta=1.0, delay_bound=0.004)
    one = trigger_forms(loop, "theorem2", sigma=0.3, eta=1.0, b=1.0, delay_bound=0.004)
    two = trigger_forms(loop, "theorem2", sigma=0.3, eta=1.0, b=2.0, delay_bound=0.004)
    assert plain.b == 1.0 and np.abs(two.Q - one.Q).max() > 0.1  # b enters the trigger
    np.testing.assert_array_equal(plain.Q, one.Q)
    dl = delayed_loop(two_agents, H, 0.004)
    forms = delayed_trigger_forms(dl, "theorem2", sigma=0.3, eta=1.0, delay_bound=0.004)
    assert {f.b for f in forms.values()} == {1.0}


def test_the_delayed_forms_cover_every_arrival_pattern(two_agents):
    """One form per arrival pattern of the C channels: all 2^C of them."""
    from itertools import product

    from petlab.certificates import delayed_loop, delayed_trigger_forms

    dl = delayed_loop(two_agents, H, 0.004)
    forms = delayed_trigger_forms(dl, "theorem2", sigma=0.3, eta=1.0)
    assert set(forms) == set(product((False, True), repeat=dl.C)) and len(forms) == 2 ** dl.C


@pytest.mark.parametrize("flight", [(False, False), (True, False), (False, True), (True, True)])
def test_a_modes_selection_is_the_identitys_columns_of_its_coordinates(two_agents, flight):
    """T_m keeps x̃ and e⁺ (the first nx + N n coordinates) and the n coordinates of each channel in flight, in
    order (module notes of modes): built here column by column from the identity."""
    from petlab.certificates import delayed_loop
    from petlab.certificates.modes import selection

    dl = delayed_loop(two_agents, H, 0.004)
    assert dl.C == len(flight)
    core = dl.nx + dl.N * dl.n
    cols = list(range(core)) + [core + c * dl.n + k for c in range(dl.C) if flight[c] for k in range(dl.n)]
    want = np.zeros((dl.dim, len(cols)))
    for j, i in enumerate(cols):
        want[i, j] = 1.0
    np.testing.assert_array_equal(selection(dl, flight), want)


def test_an_infeasible_search_ends_at_the_documented_rate_floor(two_agents):
    """Past what holds (σ = 50 on the two agents), the rate search tries 1e-3 1/s last (RATE_FLOOR, documented as
    the smallest useful decay rate) and says so."""
    from petlab.certificates import RATE_FLOOR, certify

    assert RATE_FLOOR == 1e-3
    cert = certify(two_agents, "theorem2", sampling_period=H, sigma=50.0, eta=1.0)
    assert cert.status == "infeasible"
    assert "for any decay rate ≥ 0.001 1/s" in cert.message


def test_the_rate_search_stops_within_its_documented_tolerance(two_agents):
    """The golden section over the rate stops when its inner points' V_inf agree within 1 % (SEARCH_RTOL): the
    certificate's V_inf is within 2 % of the best of the rates around it (both inner points may miss the top by 1 %)."""
    from petlab.certificates import SEARCH_RTOL, certify

    assert SEARCH_RTOL == 0.01
    cert = certify(two_agents, "theorem2", sampling_period=H, sigma=0.3, eta=1.0)
    assert cert.certified, cert.message
    others = [certify(two_agents, "theorem2", sampling_period=H, sigma=0.3, eta=1.0, rate=f * cert.rate)
              for f in (0.9, 0.95, 1.05, 1.1)]
    best = min(o.V_inf for o in others if o.certified)
    assert cert.V_inf <= best * (1 + 0.02)


def test_a_trace_delay_model_covers_zero_up_to_its_largest_delay():
    """A delay model other than FixedDelay/RandomDelay (here a TraceDelay with max_seconds) gives the set [0, its
    largest]: p_min = 0, p_max = its largest in sampling periods, its own mode."""
    from petlab.certificates.modes import delay_set
    from petlab.delays import TraceDelay

    ds = delay_set(TraceDelay(lambda s, r, k, rng: 0.004, max_seconds=0.004, mode="same"), H)
    assert (ds.p_min, ds.p_max, ds.mode) == (0, 2, "same")


def test_the_mirror_asks_by_default_that_each_agent_keeps_its_channels_order():
    """mirror(loop) is the relabelling that keeps each agent's channel order (same_order=True) unless told."""
    from petlab.certificates.symmetry import mirror

    asked = []

    class Loop:  # the attributes mirror reads; the channels' answer records what was asked
        N, n, nx, dim = 2, 1, 1, 4
        W = np.array([[1.0], [-1.0]]) / np.sqrt(2)
        system = type("S", (), {"graph": type("G", (), {"adjacency": np.array([[0, 1], [1, 0]])})()})()

        def channel_permutation(self, agents, same_order):
            asked.append(same_order)
            return [1, 0]

    assert mirror(Loop()) is not None and mirror(Loop(), same_order=False) is not None
    assert asked == [True, False]


def test_forms_are_invariant_only_when_both_q_and_kappa_match_to_1e_12():
    """forms_invariant: T Q_i T = Q'_π(i) to 1e-12 of the largest entry AND κ_i = κ'_π(i) for every agent."""
    from petlab.certificates.symmetry import forms_invariant

    T = np.eye(2)[::-1]
    Q = np.array([[[2.0, 0.5], [0.5, 1.0]], [[1.0, -0.5], [-0.5, 2.0]]])
    image = np.stack([T @ Q[1] @ T, T @ Q[0] @ T])  # agent i's forms at π(i) = 1 − i
    kappa = np.array([1.0, 3.0])
    assert forms_invariant(T, [1, 0], (Q, kappa), (image, kappa[::-1]))
    assert not forms_invariant(T, [1, 0], (Q, kappa), (image, kappa))  # the same Q, κ not mirrored
    assert not forms_invariant(T, [1, 0], (Q, kappa), (image + 0.1, kappa[::-1]))  # κ mirrored, Q not
    off = np.zeros_like(image)
    off[0, 0, 0] = 1.5e-12 * 2.0  # between 1e-12 and 2e-12 of the largest entry (2): not invariant
    assert not forms_invariant(T, [1, 0], (Q, kappa), (image + off, kappa[::-1]))
    assert forms_invariant(T, [1, 0], (Q, kappa), (image + off / 2, kappa[::-1]))  # 0.75e-12: rounding
