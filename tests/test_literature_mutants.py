"""Tests added for mutants of petlab/literature.py that survived a mutation run (issue 20, ``make mutation``).

The literature's rules are checked against the oracle in tests/test_literature.py, but the oracle reads the
terms a rule declares, so a wrong default or a wrong declared term passes it; these tests compare the rules
with the published forms written out by hand (the module docstrings: what each option defaults to, what each
threshold is).
"""

import numpy as np
import pytest
from conftest import PAPER_X0

import petlab
from petlab.literature import LITERATURE_RULES
from petlab.strategies import get_strategy


@pytest.mark.parametrize("name", sorted(LITERATURE_RULES))
def test_every_rule_holds_the_received_values_by_default_as_published(name):
    """``models=0`` (held values, as published) is every rule's default; ``models=1`` adds ``-model``."""
    for rule in (LITERATURE_RULES[name](), get_strategy(name)):
        assert rule.name == name and rule.propagate_models is False
    modelled = get_strategy(f"{name}:models=1")
    assert modelled.name == f"{name}-model" and modelled.propagate_models is True


def _run(spec, **kw):
    args = dict(sampling_period=0.002, horizon=0.4, eta=2.5, sigma=0.3, allow_unstable=True)
    args.update(kw)
    return petlab.simulate(petlab.load_paper_example().system(), PAPER_X0, strategy=spec, **args)


def test_zoh_exp_defaults_are_alpha_one_half_and_no_relative_part():
    """``zoh-exp`` without options: threshold_i = c₀e^{−0.5t} (the signature's α = 0.5, rel = 0), c₀ = η."""
    res = _run("zoh-exp")
    t = res.t[1:]
    np.testing.assert_allclose(res.threshold[1:], 2.5 * np.exp(-0.5 * t)[:, None] * np.ones((1, 4)), rtol=1e-12)
    assert res.triggered[1:].any()


def test_dynamic_defaults_are_theta_one_lambda_one_and_xi0_zero():
    """``dynamic`` without options is ``dynamic:theta=1,lam=1,xi0=0`` (the signature), whose events and
    thresholds tests/test_literature.py checks against Girard's mechanism written by hand; and ξ_i(0) = 0,
    so at the first sample ξ_i(h) = φσ‖z_i(0)‖² with φ = (1 − e^{−h})/1, threshold σ‖z_i(h)‖² + ξ_i(h)/1."""
    res = _run("dynamic")
    explicit = _run("dynamic:theta=1,lam=1,xi0=0")
    np.testing.assert_array_equal(res.triggered, explicit.triggered)
    np.testing.assert_allclose(res.threshold, explicit.threshold, rtol=1e-14)
    h, sigma = 0.002, 0.3
    phi = -np.expm1(-h)
    zz = (res.z ** 2).sum(axis=2)
    np.testing.assert_allclose(res.threshold[1], sigma * zz[1] + phi * sigma * zz[0], rtol=1e-10)


def test_zoh_exp_mixed_threshold_is_rel_norm_z_plus_c0_exp_minus_alpha_t():
    """option rel = σ_z ∈ (0, 1): threshold_i = σ_z‖z_i‖ + c₀e^{−αt} (the mixed form of the class docstring)."""
    res = _run("zoh-exp:alpha=1,rel=0.1")
    t = res.t[1:]
    expected = 0.1 * np.linalg.norm(res.z[1:], axis=2) + 2.5 * np.exp(-t)[:, None]
    np.testing.assert_allclose(res.threshold[1:], expected, rtol=1e-12)


def test_dynamic_internal_variable_over_one_period_with_lambda_two():
    """ξ_i(h) = e^{−λh}ξ₀ + φσ‖z_i(0)‖² with φ = (1 − e^{−λh})/λ (every agent broadcast at t = 0, so the
    forcing's ‖e_ii(0⁺)‖² is 0), and threshold_i(h) = σ‖z_i(h)‖² + ξ_i(h)/θ; λ = 2, so φ is not 1 − e^{−h}."""
    h, sigma, lam, theta, xi0 = 0.002, 0.3, 2.0, 0.5, 0.7
    res = _run(f"dynamic:theta={theta},lam={lam},xi0={xi0}")
    zz = (res.z ** 2).sum(axis=2)
    phi = (1 - np.exp(-lam * h)) / lam
    xi_h = np.exp(-lam * h) * xi0 + phi * sigma * zz[0]
    np.testing.assert_allclose(res.threshold[0], sigma * zz[0] + xi0 / theta, rtol=1e-12)
    np.testing.assert_allclose(res.threshold[1], sigma * zz[1] + xi_h / theta, rtol=1e-10)


@pytest.mark.parametrize("spec, given", [
    ("relative:sigma=0.2,eta=0.5", {"sigma": 0.2, "eta": 0.5}), ("dfj:a=0.1", {"a": 0.1}),
    ("zoh-exp:alpha=0.3,rel=0.2", {"alpha": 0.3, "rel": 0.2}), ("dynamic:theta=3,lam=0.5,xi0=2", {"theta": 3.0,
                                                                                              "lam": 0.5, "xi0": 2.0}),
    ("relative", {}), ("dfj", {}), ("zoh-exp", {}), ("dynamic", {}),
])
def test_options_are_what_the_name_set_and_rebuild_the_rule(spec, given):
    """options() is "what name:key=value sets": it holds every option given, and the name with them rebuilds
    a rule with the same description."""
    rule = get_strategy(spec)
    opts = rule.options()
    assert {k: opts.get(k) for k in given} == given
    rebuilt = get_strategy(spec.split(":")[0] + ":" + ",".join(f"{k}={v}" for k, v in opts.items()))
    assert rebuilt.describe() == rule.describe()


@pytest.mark.parametrize("lam", [0.0, 2.0, 50.0])
def test_dynamic_theta_floor_is_expm1_lambda_h_over_lambda(lam):
    """θ ≥ (e^{λh} − 1)/λ (h for λ = 0) keeps ξ_i ≥ 0: just above the floor runs, just below is refused."""
    h = 0.002
    floor = h if lam == 0 else float(np.exp(lam * h) - 1) / lam
    assert _run(f"dynamic:theta={floor * 1.001!r},lam={lam}", horizon=0.01).steps == 5
    with pytest.raises(petlab.PetlabValueError, match=r"option theta of the dynamic rule must be >= "):
        _run(f"dynamic:theta={floor * 0.999!r},lam={lam}", horizon=0.01)


@pytest.mark.parametrize("spec, match", [
    ("relative:sigma=0", "option sigma of the relative rule"),  # "any σ > 0"
    ("dfj:a=0", "option a of the dfj rule"),  # 0 < a < 1/max_i |N_i|
])
def test_a_zero_knob_is_refused(spec, match):
    with pytest.raises(petlab.PetlabValueError, match=match):
        get_strategy(spec)


def test_dfj_refuses_a_non_square_input_matrix_even_of_full_rank():
    """[DFJ12] is for single integrators ẋ_i = B u_i with B square and invertible: a 2 × 3 B of rank 2 is not."""
    g = petlab.Graph.from_edges([[1, 2], [2, 3]])
    B = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    assert np.linalg.matrix_rank(B) == 2
    system = petlab.MultiAgentSystem((np.zeros((2, 2)), B), g, alpha=0.5)
    x0 = np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]])
    with pytest.raises(petlab.PetlabValueError, match=r"dfj rule .* B square and invertible; got .* shape \(2, 3\)"):
        petlab.simulate(system, x0, sampling_period=0.002, horizon=0.01, strategy="dfj", eta=1.0)
