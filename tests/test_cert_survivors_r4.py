"""Survivors of certificates/certificate.py under mutation (data/mutation/, round four): a certificate's repr, the
largest ratio's instant, a certificate carried to another η from an η₀ other than 1."""

import numpy as np
import pytest

import petlab
from petlab.certificates import Certificate

H = 0.002


@pytest.fixture(scope="module")
def plain(two_agents):
    return petlab.certify(two_agents, "theorem2", sampling_period=H, sigma=0.3, eta=2.0)


@pytest.fixture(scope="module")
def delayed(two_agents):
    return petlab.certify(two_agents, "theorem2:dead_time=2", sampling_period=H, sigma=0.3, eta=2.0, delay_bound=0.004,
                          delays=0.004)


@pytest.mark.parametrize("which", ["plain", "delayed"])
def test_a_certificates_repr_is_one_readable_line(which, request):
    """Printing a certificate (a notebook's last line) shows its scalars on one line, not its storages, multipliers,
    pair factors, loop, forms, problem or slacks (matrices of hundreds of entries)."""
    cert = request.getfixturevalue(which)
    assert cert.status == "certified"
    text = repr(cert)
    assert "\n" not in text and len(text) < 1500, len(text)
    assert "status='certified'" in text and f"V_inf={cert.V_inf!r}" in text
    for hidden in ("storages=", "multipliers=", "pair_factor=", "loop=", "forms=", "problem=", "slacks="):
        assert hidden not in text, hidden


def test_the_largest_ratio_names_its_instant():
    """V and the envelope are given at μ = 1 … K; μ = 1 is left out (the bound starts after the first step), and the
    instant returned is the μ of the largest ratio."""
    V = np.array([50.0, 1.0, 3.0, 2.0, 2.5])
    env = np.array([1.0, 2.0, 2.0, 2.0, 2.0])
    assert Certificate.largest_ratio(V, env) == (1.5, 3)
    assert Certificate.largest_ratio(np.array([1.0, 1.0, 1.0, 4.0]), np.ones(4)) == (4.0, 4)


def test_a_certificate_is_carried_only_to_a_positive_eta(plain):
    with pytest.raises(petlab.PetlabValueError, match="eta"):
        plain.at_eta(0.0)


def test_a_certificate_carried_from_another_eta_scales_every_bound(plain):
    """From η₀ = 2 to η = 3: c, V_inf and both squared bounds are 3/2 times those at η₀ (the LMIs do not involve η;
    the constant is linear in it), the pair bound is still its factor times V_inf, and the result is re-checked."""
    out = plain.at_eta(3.0)
    assert out.status == "certified" and out.eta == 3.0
    ratio = 3.0 / 2.0
    for name in ("c", "V_inf", "pair_bound", "intersample_bound"):
        assert getattr(out, name) == pytest.approx(ratio * getattr(plain, name), rel=1e-12), name
    assert out.pair_bound == pytest.approx(float(np.max(out.pair_factor)) * out.V_inf, rel=1e-12)
    assert out.intersample_bound == pytest.approx(out.intersample_factor * out.V_inf, rel=1e-12)
    back = out.at_eta(2.0)
    assert back.V_inf == pytest.approx(plain.V_inf, rel=1e-12)


def test_the_first_instants_storage_is_that_of_nothing_in_flight(delayed):
    """After the initial exchange every agent's clock is 1 and no message is in flight: start_storage is that mode's
    storage (the attack's worst starts are drawn from it)."""
    modes = delayed.problem.modes
    start = [k for k, m in enumerate(modes) if all(c == 1 and not any(f) for c, f in m)]
    assert len(start) == 1
    assert delayed.start_storage() is delayed.storages[start[0]]


def test_the_attacks_random_delays_draw_from_the_whole_delay_set(delayed):
    """Besides the longest, the shortest and the alternating sequences, each random sequence draws from every delay
    of the set, p_min … p_max steps, in the certificate's delay mode, each with a seed of its own."""
    ds, h = delayed.delays, delayed.sampling_period
    seqs = delayed.attack_sequences()
    names = [name for name, *_ in seqs]
    assert names[:3] == ["longest", "shortest", "alternating"] and len(seqs) == 3 + 6  # six random ones by default
    assert seqs[0][1].max_seconds == pytest.approx(ds.p_max * h) and seqs[1][1].max_seconds == pytest.approx(ds.p_min * h)
    want = sorted(h * p for p in range(ds.p_min, ds.p_max + 1))
    seeds = set()
    for name, model, seed, only in seqs[3:]:
        assert name.startswith("random") and only is None
        np.testing.assert_allclose(sorted(model.values), want, rtol=1e-12)
        assert model.mode == ds.mode
        np.random.default_rng(seed)  # a seed numpy takes (not negative)
        seeds.add(seed)
    assert len(seeds) == 6 and min(seeds) > 0  # one each, none the fixed sequences' 0


def test_a_delay_set_needs_a_positive_sampling_period():
    from petlab.certificates import delay_set

    with pytest.raises(petlab.PetlabValueError, match="sampling_period"):
        delay_set(0.004, 0.0)
    assert delay_set(0.004, H).p_max == 2


@pytest.mark.parametrize("delays,mode", [(0.006, "same"), ((0.004, 0.006), "per-neighbour")])
def test_every_agents_modes_are_in_clock_then_flags_order(delays, mode):
    """Each agent's modes are sorted by (clock, in-flight flags), so its first is the initial exchange's (clock 1,
    nothing in flight) — the mode whose x̂ block the decomposed method pins — the same on every run and machine."""
    from petlab.certificates import agent_modes, delayed_loop

    s = petlab.load_paper_example().system()
    mas = petlab.MultiAgentSystem((s.A, s.B), petlab.path_graph(3), P=s.P, alpha=s.alpha)
    loop = delayed_loop(mas, H, delays, mode=mode)
    for a in agent_modes(loop):
        assert list(a.modes) == sorted(a.modes), a.agent
        assert a.modes[0] == (1, (False,) * len(a.channels))
        assert len(set(a.modes)) == len(a.modes) > 2
