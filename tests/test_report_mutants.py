"""Tests added for mutants of the report's status logic (petlab/products/report.py's claims,
petlab/products/claims.py) that survived a mutation run (issue 20, ``make mutation``).

As in tests/test_statuses.py, each status is seen on both sides of its comparison, here at the edges the
comparison is written for (a strict inequality at its tie, a tolerance just inside and just outside, the one
quantity among several that the row must read); where no valid configuration reaches an edge, the claim's
function gets a context holding just the numbers its comparison reads.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from petlab.products import claims
from petlab.products import report as R


def status(claim_function, ctx):
    rows = claim_function.spec.evaluate(ctx)
    assert len(rows) == 1
    return rows[0].status


def _stub(**s):
    return SimpleNamespace(s=SimpleNamespace(**s), values={})


def _eig_stub(re, im):
    return _stub(dynamics=SimpleNamespace(eigenvalues=np.array([re + 1j * im, re - 1j * im])))


@pytest.mark.parametrize("re, im, expected", [
    (0.125, 0.5, "match"), (0.1254, 0.5, "match"), (0.1246, 0.5, "match"), (0.1256, 0.5, "differs"),
    (0.1244, 0.5, "differs"), (0.125, 0.549, "match"), (0.125, 0.451, "match"), (0.125, 0.551, "differs"),
    (0.125, 0.449, "differs"), (0.1256, 0.551, "differs"),
])
def test_eig_A_matches_within_half_a_unit_of_each_printed_digit(re, im, expected):
    """0.125 ± 0.5i is printed to 3 and 1 decimals: it matches iff |Re − 0.125| ≤ 0.0005 and |Im − 0.5| ≤ 0.05."""
    assert status(R._eig_A, _eig_stub(re, im)) == expected


def test_eig_A_of_a_scalar_system_differs():
    """A = −100 (one real eigenvalue) is not 0.125 ± 0.5i."""
    assert status(R._eig_A, _stub(dynamics=SimpleNamespace(eigenvalues=np.array([-100.0 + 0j])))) == "differs"


@pytest.mark.parametrize("sv, expected", [
    ([1.0, 1.5e-9], "match"),  # above the relative tolerance 1e-9: full rank
    ([1.0, 1e-9], "differs"),  # at it: not counted (rank = #σ > 1e-9 σ_max)
    ([1.0, 0.5e-9], "differs"),
    ([2.0, 1.5e-9], "differs"),  # relative to the largest singular value: 1.5e-9 < 2e-9
])
def test_ctrb_counts_singular_values_above_1e_9_of_the_largest(sv, expected):
    stub = _stub(dynamics=SimpleNamespace(ctrb_singular_values=np.array(sv)), n=2)
    assert status(R._ctrb, stub) == expected


@pytest.mark.parametrize("P, a_max, expected", [
    (np.eye(2), 0.5, "match"), (np.eye(2), 2.0, "match"),
    (np.diag([0.0, 1.0]), 0.5, "differs"),  # P must be positive definite, not semi-definite
    (np.diag([-1.0, 1.0]), 0.5, "differs"),
    (np.eye(2), 0.0, "differs"),  # α must be > 0
])
def test_lmi_needs_P_positive_definite_and_some_alpha_above_zero(P, a_max, expected):
    stub = _stub(P=P, alpha=0.1)
    stub.max_alpha = a_max
    assert status(R._lmi, stub) == expected


def test_lemma2_matches_on_the_exact_trajectory_and_flips_when_dV_dt_is_not_xLx(paper_config, monkeypatch):
    """The 4th-order central difference of V agrees with xᵀL̄x to O(Δt⁴) (far below the 1e-6 of the row); a Vdot
    off by one part in 10⁴ (what a wrong L̄ would give) makes the row differ."""
    ctx = R.ReportContext(paper_config.replace(horizon=4.0), substeps=4, printed_rule=False)
    assert status(R._lemma2, ctx) == "match" and ctx.values["lemma2_rel_err"] < 1e-8
    from petlab.consensus import simulate_continuous

    def off(*a, **k):
        cont = simulate_continuous(*a, **k)
        return SimpleNamespace(V=cont.V, Vdot=cont.Vdot * (1 + 1e-4))

    monkeypatch.setattr(R, "simulate_continuous", off)
    assert status(R._lemma2, R.ReportContext(paper_config.replace(horizon=4.0), printed_rule=False)) == "differs"


def _with(ctx_cfg, **cached):
    """A report context whose cached computations are replaced by the given values."""
    ctx = R.ReportContext(ctx_cfg, substeps=2, printed_rule=False)
    ctx.__dict__.update(cached)
    return ctx


def test_eta_rows_read_their_own_condition(paper_config):
    """A Hurwitz system with η between the infima of eq:eta and eq:etadel: one condition holds there and the
    other does not, so the two rows must give different statuses (each reads its own condition)."""
    base = paper_config.replace(A=np.array([[-100.0]]), B=np.array([[1.0]]), P=np.array([[1.0]]), alpha=0.5,
                                agents=2, edges=[[1, 2]], x0=np.array([[1.0], [-1.0]]), sampling_period=1e-4,
                                b=0.1, delay_bound=1e-4, delay_set=[1e-4], horizon=0.05, strategy="theorem3")
    c2, c3 = R.ReportContext(base).eta_conditions[:2]
    assert c2.feasible and c3.feasible and c2.eta_min != c3.eta_min
    lo, hi = sorted((c2.eta_min, c3.eta_min))
    ctx = R.ReportContext(base.replace(eta=float(np.sqrt(lo * hi))), substeps=2)
    assert {status(R._eta_eta, ctx), status(R._eta_etadel, ctx)} == {"match", "differs"}
    assert status(R._eta_eta, ctx) == ("match" if c2.eta_min < c3.eta_min else "differs")


@pytest.mark.parametrize("floor, expected", [(0.999, "match"), (1.0, "differs"), (1.5, "differs")])
def test_remark_small_h_matches_iff_the_slope_floor_is_below_one(paper_config, floor, expected):
    """Some η exists for small h iff the slope's floor over h, d, b is < 1 (RHS ≥ floor·V_M ≥ floor·Nη/β)."""
    ctx = _with(paper_config, eta_conditions=(None, None, None, floor))
    assert status(R._remark_small_h, ctx) == expected


@pytest.mark.parametrize("const, expected", [([1.0, 10.84], "match"), ([1.0, 10.85], "differs"),
                                             ([10.86, 1.0], "differs")])
def test_constant_terms_must_stay_strictly_below_eta(const, expected):
    ctx = SimpleNamespace(constant_terms=np.array(const), cfg=SimpleNamespace(eta=10.85), values={})
    assert status(R._constant_terms, ctx) == expected


@pytest.mark.parametrize("w, expected", [
    ([0.0, 1.0, 2.0], "differs"),  # one zero eigenvalue (n = 1): L̂ singular
    ([1e-13, 1.0, 2.0], "differs"), ([1e-3, 1.0, 2.0], "match"),
])
def test_lambda_min_Lhat_reads_the_smallest_eigenvalue(w, expected):
    stub = _stub(Lhat=np.diag(w), n=1, lambda_min_nonzero_Lhat=1.0)
    assert status(R._lambda_min_Lhat, stub) == expected


@pytest.mark.parametrize("mie, expected", [([0.016, 0.02], "holds empirically"), ([0.014, 0.02], "differs"),
                                           ([0.012, 0.02], "differs")])
def test_tk_rows_need_inter_event_times_strictly_above_d(mie, expected):
    """eq:tkdelay: t_(k+1) − t_k > d; an inter-event time of exactly d = 0.014 s (7 samples) is not."""
    main = SimpleNamespace(min_inter_event_time=np.array(mie), broadcast_counts=np.array([1, 1]), steps=10)
    ctx = SimpleNamespace(main=main, cfg=SimpleNamespace(delay_bound=0.014, horizon=1.0), values={})
    assert status(R._tk_state, ctx) == expected
    ctx.printed = (main, None)
    assert status(R._tk_printed, ctx) == ("match" if expected == "holds empirically" else "differs")


def test_the_pair_named_by_the_any_pair_row_is_the_farthest_pair(paper_config):
    """The row names the two agents farthest apart at the worst instant: recomputed here pair by pair."""
    import re

    ctx = R.ReportContext(paper_config.replace(horizon=4.0), substeps=4, printed_rule=False)
    text = R._pair_bound_any_pair.spec.evaluate(ctx)[0].reproduced_value
    i, j, t = re.search(r"agents (\d+) and (\d+), t = ([\d.e+-]+) s", text).groups()
    chk = ctx.main_check
    kt = int(np.argmax(chk.sq_disagreement / chk.pair_bound))
    x = ctx.main.state_at(chk.t[kt])[0]
    N = x.shape[0]
    d2 = {(a, b): sum((x[a, k] - x[b, k]) ** 2 for k in range(x.shape[1])) for a in range(N) for b in range(a + 1, N)}
    far = max(d2, key=d2.get)
    assert (int(i), int(j)) == (far[0] + 1, far[1] + 1)


def test_the_farthest_pair_is_by_euclidean_distance_not_by_the_sum_of_coordinates():
    """Agents at (0, 0), (1, −1), (−1, 1), (0.1, 0.1): agents 2 and 3 are farthest apart (squared distance 8), while
    their coordinates sum to 0 like agent 1's (a 'distance' linear in the coordinates would name another pair)."""
    x = np.array([[0.0, 0.0], [1.0, -1.0], [-1.0, 1.0], [0.1, 0.1]])
    chk = SimpleNamespace(t=np.array([0.0, 1.0]), sq_disagreement=np.array([1.0, 8.0]), pair_bound=np.array([4.0, 4.0]),
                          max_adjacent_ratio=0.5, max_pair_ratio=2.0, all_pairs_under_bound=False)
    ctx = SimpleNamespace(main_check=chk, main=SimpleNamespace(state_at=lambda t: x[None]), values={})
    row = R._pair_bound_any_pair.spec.evaluate(ctx)[0]
    assert "(agents 2 and 3, t = 1 s)" in row.reproduced_value and row.status == "differs"


# -- petlab/products/claims.py ----------------------------------------------------------------------------------------
def test_a_claim_outside_its_declared_statuses_is_an_error():
    @claims.claim("t_only", claim="c", where="w", statuses=("match",), module="tests.not_collected_m")
    def f(ctx):
        return claims.Outcome("p", "r", ctx, "e")

    assert f.spec.evaluate("match")[0].status == "match"
    with pytest.raises(ValueError, match=r"claim 't_only' \(tests.not_collected_m\) gave status 'differs', which its "
                                         r"declaration does not allow"):
        f.spec.evaluate("differs")
    with pytest.raises(ValueError, match="statuses must be some of"):
        claims.claim("t_none", claim="c", where="w", statuses=(), module="tests.not_collected_m")(lambda ctx: None)


def test_a_group_gives_its_rows_and_a_claim_none_gives_no_row():
    @claims.claim_group("g_only", statuses=("match", "differs"), module="tests.not_collected_g")
    def g(ctx):
        return [("k1", "c1", "w1", "p1", "r1", "match", "e1"), claims.Claim("k2", "c2", "w2", "p2", "r2", "differs",
                                                                               "e2")]

    rows = g.spec.evaluate(None)
    assert [(r.key, r.status) for r in rows] == [("k1", "match"), ("k2", "differs")]

    @claims.claim("n_only", claim=lambda ctx: f"text {ctx}", where="w", module="tests.not_collected_g")
    def n(ctx):
        return None if ctx == 0 else claims.Outcome("p", "r", "match", "e")

    assert n.spec.evaluate(0) == []
    assert n.spec.evaluate(7)[0].claim == "text 7"
    assert [s.key for s in claims.registered(["tests.not_collected_g"])] == ["g_only", "n_only"]
    # declaring the same key again replaces the declaration, it does not add a second
    claims.claim("n_only", claim="again", where="w", module="tests.not_collected_g")(lambda ctx: None)
    assert [s.claim for s in claims.registered(["tests.not_collected_g"])] == [None, "again"]


def test_a_computed_row_cannot_be_rewritten():
    """Claim, Outcome and ClaimSpec are frozen: a status, once computed, cannot be set by hand afterwards."""
    import dataclasses

    row = claims.Claim("k", "c", "w", "p", "r", "differs", "e")
    out = claims.Outcome("p", "r", "differs", "e")
    spec = claims.ClaimSpec("k", "c", "w", ("match",), lambda ctx: None, "m")
    for obj, field in ((row, "status"), (out, "status"), (spec, "statuses")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, field, "match")
