"""The lifted closed loop (petlab.certificates.lifted_loop) against the stepping kernel: one lifted step is one kernel step.

Arbitrary firing sets are forced through the kernel with the ``periodic`` rule and blackouts (an agent
that is blacked out at t_μ does not broadcast there), so every firing set is checked from states the
kernel itself reached; the rule's quadratic forms are checked against the δ_i and thresholds the
kernel recorded.
"""

import numpy as np
import pytest

import petlab
from petlab import PetlabValueError
from petlab.certificates import lifted_loop, trigger_forms
from petlab.strategies import Strategy, const, internal, norm, quad

H = 0.002


class QuadRule(Strategy):
    """A user's quadratic rule with η: ‖e‖² + ε z̆ᵀz̆ > σ‖z‖² + η (per-agent weights)."""

    name = "test-quad-eta"

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n)), quad("z_breve", ctx.PBBP, np.arange(1, ctx.N + 1)), const(0.1)]

    def threshold_terms(self, ctx):
        return [quad("z", np.eye(ctx.n), ctx.sigma), quad("e_breve", np.eye(ctx.n), 0.5), const(ctx.eta)]


def _schedule(N, rng, repeats=3):
    """Every firing set at least ``repeats`` times, in random order, after the initial exchange."""
    sets = [np.array([(k >> i) & 1 for i in range(N)], dtype=bool) for k in range(2 ** N)] * repeats
    order = rng.permutation(len(sets))
    return np.vstack([np.ones(N, dtype=bool)] + [sets[k] for k in order])


def _blackouts(sched):
    return [(i + 1, (mu - 0.5) * H, (mu + 0.5) * H) for mu in range(1, len(sched)) for i in range(sched.shape[1])
            if not sched[mu, i]]


@pytest.mark.parametrize("which", ["two", "paper"])
def test_one_lifted_step_is_one_kernel_step_for_every_firing_set(which, two_agents, paper_system):
    system = two_agents if which == "two" else paper_system
    N, n = system.N, system.n
    loop = lifted_loop(system, H)
    rng = np.random.default_rng(5)
    sched = _schedule(N, rng)
    K = len(sched) - 1
    for trial in range(3):
        x0 = rng.normal(size=(N, n)) * 10.0 ** rng.uniform(-2, 2)
        res = petlab.simulate(system, x0, sampling_period=H, horizon=K * H, strategy="periodic", eta=1.0,
                              faults={"blackouts": _blackouts(sched)}, record="full", record_models=True)
        assert np.array_equal(res.triggered, sched)  # the kernel fired exactly the scheduled sets
        xi = loop.coordinates(res.x[:-1], res.y_self[:-1])  # ξ_μ for μ = 1 … K
        seen = set()
        for mu in range(1, K):
            pred = loop.step_matrix(sched[mu]) @ xi[mu - 1]
            np.testing.assert_allclose(pred, xi[mu], rtol=0, atol=1e-10 * np.abs(xi[mu]).max())
            seen.add(tuple(sched[mu]))
        assert len(seen) == 2 ** N
        # the step's increment M_S − I, as the LMIs use it, is the same map
        np.testing.assert_allclose(np.eye(loop.dim) + loop.step_delta(sched[1]), loop.step_matrix(sched[1]), atol=0)


def test_the_state_between_samples_is_the_exact_flow(paper_system):
    loop = lifted_loop(paper_system, H)
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(4, 2))
    res = petlab.simulate(paper_system, x0, sampling_period=H, horizon=20 * H, strategy="theorem2", eta=0.3,
                          record="full", record_models=True)
    xi = loop.coordinates(res.x[:-1], res.y_self[:-1])
    mu = 7
    for tau in (0.0, 0.3 * H, H):
        x_t = res.state_at([(mu - 1) * H + tau])[0]
        for i, j in ((0, 1), (0, 3), (2, 3)):
            np.testing.assert_allclose(loop.pair_matrix(i, j, tau) @ xi[mu - 1], x_t[i] - x_t[j], atol=1e-10)


@pytest.mark.parametrize("rule", ["theorem2", "theorem3-state", "relative:models=1", "quad"])
def test_the_trigger_forms_are_the_kernels_delta_minus_threshold(rule, paper_system):
    strat = QuadRule() if rule == "quad" else petlab.get_strategy(rule)
    d = 0.014 if rule == "theorem3-state" else 0.0
    loop = lifted_loop(paper_system, H)
    forms = trigger_forms(loop, strat, sigma=0.3, eta=0.7, b=1.0, delay_bound=d)
    rng = np.random.default_rng(3)
    res = petlab.simulate(paper_system, rng.normal(size=(4, 2)) * 3, sampling_period=H, horizon=300 * H,
                          strategy=strat, eta=0.7, sigma=0.3, delay_bound=d, record="full", record_models=True)
    xi = loop.coordinates(res.x[:-1], res.y_self[:-1])
    ref = res.delta[1:] - res.threshold[1:]
    np.testing.assert_allclose(forms.margins(xi), ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))
    assert np.array_equal(forms.fires(xi), res.triggered[1:])
    assert res.triggered[1:].any() and not res.triggered[1:].all()  # both outcomes occurred


def test_const_terms_give_the_homogenised_constant(paper_system):
    loop = lifted_loop(paper_system, H)
    forms = trigger_forms(loop, QuadRule(), sigma=0.3, eta=0.7)
    np.testing.assert_allclose(forms.kappa, 0.7 - 0.1)
    forms0 = trigger_forms(loop, "theorem2", sigma=0.3, eta=0.0)
    np.testing.assert_array_equal(forms0.kappa, np.zeros(4))


class NormRule(Strategy):
    name = "test-norm"

    def delta_terms(self, ctx):
        return [norm("e", np.eye(ctx.n))]


class InternalRule(Strategy):
    name = "test-internal"

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        return [internal(1.0)]


@pytest.mark.parametrize("rule, match", [
    (NormRule(), "declares a 'norm' term in its delta_terms: the S-procedure certificate covers"),
    (InternalRule(), "declares a 'internal' term in its threshold_terms: the S-procedure certificate covers"),
    ("relative", "holds the last received values"),
    ("theorem3", "declares a 'norm' term"),
])
def test_rules_the_method_does_not_cover_get_one_clear_error(rule, match, paper_system):
    loop = lifted_loop(paper_system, H)
    with pytest.raises(PetlabValueError, match=match):
        trigger_forms(loop, rule, sigma=0.5, eta=1.0, delay_bound=0.014)


def test_wrong_inputs_are_named(paper_system):
    loop = lifted_loop(paper_system, H)
    with pytest.raises(petlab.PetlabTypeError, match="system must be"):
        lifted_loop("no", H)
    with pytest.raises(PetlabValueError, match="fired must give one truth value per agent"):
        loop.step_matrix([True, False])
    with pytest.raises(PetlabValueError, match="sampling_period"):
        lifted_loop(paper_system, -1.0)
