"""Tests added for mutants of petlab/strategies.py that survived a mutation run (issue 20, ``make mutation``).

The oracle evaluates a rule from the terms the rule declares, so a wrong default in a term constructor is
seen by the library and the oracle alike; these tests pin what the constructors themselves must give.
"""

import numpy as np

from petlab.strategies import const, internal, norm, quad, sqnorm


def test_term_constructors_default_to_a_unit_coefficient():
    M = np.array([[2.0, 0.0], [0.0, 3.0]])
    assert float(quad("e", M).coefficient) == 1.0
    assert float(norm("e", M).coefficient) == 1.0
    assert float(internal().coefficient) == 1.0
    s = sqnorm("e", M)
    assert float(s.coefficient) == 1.0
    np.testing.assert_array_equal(s.matrix, M.T @ M)  # ‖Mv‖² = vᵀMᵀMv
    assert float(const(4.0).coefficient) == 4.0


def test_a_term_defaults_to_a_unit_coefficient_and_checks_its_fields():
    import pytest

    from petlab import PetlabValueError
    from petlab.strategies import Term

    assert float(Term("const").coefficient) == 1.0
    with pytest.raises(PetlabValueError, match="Term.kind must be one of"):
        Term("cubic")
    with pytest.raises(PetlabValueError, match="Term.vector must be one of"):
        Term("quad", "w", np.eye(2))
    with pytest.raises(PetlabValueError, match="Term.matrix must be a finite square matrix"):
        Term("quad", "e", np.ones((2, 3)))
    with pytest.raises(PetlabValueError, match="Term.coefficient must be a number or one value per agent"):
        Term("const", coefficient=np.ones((2, 2)))


def test_terms_are_frozen():
    import dataclasses

    import pytest

    t = quad("e", np.eye(2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.coefficient = 2.0


def test_theorem3_rules_need_p_at_least_one_and_accept_p_equal_one(paper_system):
    import pytest
    from conftest import PAPER_X0

    from petlab import PetlabValueError
    from petlab.strategies import RuleContext

    def ctx(p):
        return RuleContext(system=paper_system, x0=PAPER_X0, h=0.002, eta=10.85, sigma=0.5, b=1.0,
                           delay_bound=0.002 * p, p=p, G=np.eye(2), lambda_bar=1.0)

    ctx(1).require_delay_bound("theorem3")  # d = h: one sampling period of delay is allowed
    with pytest.raises(PetlabValueError, match="needs delay_bound >= sampling_period"):
        ctx(0).require_delay_bound("theorem3")


def test_a_batch_of_the_printed_rule_with_different_initial_states_equals_its_single_runs(paper_system):
    """theorem3's constant terms depend on V(0): a batch must build them per run (depends_on_x0)."""
    from conftest import PAPER_X0

    import petlab
    from petlab.strategies import Theorem3, Theorem3State

    assert Theorem3.depends_on_x0 is True and Theorem3State.depends_on_x0 is False
    x0s = np.stack([PAPER_X0, 10 * PAPER_X0])  # V(0) = 109 < Nη/β = 1056 < 10 928: V_M differs
    kw = dict(sampling_period=0.002, horizon=0.03, eta=10.85, strategy="theorem3", delay_bound=0.004,
              delays=[0.002, 0.004])
    batch = petlab.simulate_batch(paper_system, x0s, seeds=[0, 0], record="full", **kw)
    for r in range(2):
        one = petlab.simulate(paper_system, x0s[r], seed=0, **kw)
        np.testing.assert_allclose(batch[r].threshold, one.threshold, rtol=1e-12)
        np.testing.assert_allclose(batch[r].delta, one.delta, rtol=1e-12)


def test_register_strategy_refuses_bad_names():
    import pytest

    from petlab import PetlabValueError
    from petlab.strategies import Periodic, register_strategy

    for bad in ("", "a:b", "a,b", 3):
        with pytest.raises(PetlabValueError, match="a strategy name must be a non-empty string without"):
            register_strategy(bad, Periodic)


def test_the_cached_theorem3_constants_follow_strict(paper_system):
    """RuleContext caches Theorem 3's constants; asking again with the other ``strict`` recomputes them."""
    import pytest
    from conftest import PAPER_X0

    from petlab import PetlabValueError
    from petlab.strategies import RuleContext

    ctx = RuleContext(system=paper_system, x0=PAPER_X0, h=0.002, eta=10.85, sigma=0.5, b=1.0, delay_bound=0.5,
                      p=250, G=np.eye(2), lambda_bar=1.0)  # d = 0.5 s: Υ ≥ 1/b_e
    assert np.isnan(ctx.theorem3_constants(strict=False).zbar).all()
    with pytest.raises(PetlabValueError, match="Theorem 3 needs Upsilon < 1/b_e"):
        ctx.theorem3_constants(strict=True)


def test_strategy_names_include_the_built_ins_and_a_newly_registered_rule():
    import petlab.strategies as S

    assert {"theorem2", "theorem3", "theorem3-state", "periodic", "zoh"} <= set(S.STRATEGY_NAMES)

    class Probe(S.Periodic):
        name = "probe-mutant-test"

    S.register_strategy("probe-mutant-test", Probe)
    try:
        assert "probe-mutant-test" in S.STRATEGY_NAMES
    finally:
        S._REGISTRY.pop("probe-mutant-test", None)


def test_a_fresh_interpreter_finds_the_literature_rules_by_name():
    """The rule modules register on first use of the registry (not at import): checked where nothing else has
    imported petlab.literature yet (a fresh interpreter)."""
    import subprocess
    import sys

    code = ("import sys; from petlab.strategies import get_strategy; assert 'petlab.literature' not in sys.modules; "
            "print(get_strategy('relative').name)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["relative"]


def test_zoh_names_follow_their_base():
    from petlab.strategies import ZOH

    assert ZOH().name == "zoh" and ZOH("theorem3-state").name == "zoh"
    assert ZOH("theorem2").name == "zoh-theorem2"


def test_the_printed_rule_refuses_a_delay_bound_beyond_its_condition(paper_system):
    """theorem3's constants are taken strictly: Υ ≥ 1/b_e is an error, not NaN thresholds."""
    import pytest
    from conftest import PAPER_X0

    import petlab

    with pytest.raises(petlab.PetlabValueError, match="Theorem 3 needs Upsilon < 1/b_e"):
        petlab.simulate(paper_system, PAPER_X0, sampling_period=0.002, horizon=0.01, eta=10.85, strategy="theorem3",
                        delay_bound=0.5, delays=[0.5])


def test_theorem2_with_b_other_than_one_equals_the_oracle(paper_system):
    """eq:kekz's coefficients carry b and 1/b in different places: with b = 1 a swap would not show."""
    from conftest import PAPER_X0
    from reference import reference_simulate

    import petlab

    for strategy in ("theorem2", "theorem3-state"):
        kw = dict(sampling_period=0.002, horizon=0.2, eta=10.85, b=0.4, strategy=strategy, delay_bound=0.006,
                  delays=[0.002, 0.006])
        res = petlab.simulate(paper_system, PAPER_X0, seed=3, **kw)
        ref = reference_simulate(paper_system, PAPER_X0, seed=3, **kw)
        np.testing.assert_array_equal(res.triggered, ref["triggered"])
        np.testing.assert_allclose(res.delta, ref["delta"], rtol=1e-10, atol=1e-12)
