"""Every status of the reproduction report that a comparison decides, seen on both sides of that comparison.

For each claim whose status can change, a configuration on which it flips is built and both outcomes are
asserted: the paper's example (horizon 4 s, as in test_report's small report) on one side, and on the other a
Hurwitz scalar system on which eq:eta / eq:etadel admit an η (the η rows, the constant terms, the printed
rule's inter-event times, the certification of the figures), a long delay (Υ), a wide initial state (the
disagreement rows), a periodic loop at an h where sampling diverges (the V(t) rows), a complete graph (the
bound for any pair), the eigenvalues the paper prints (eig_A).  Where no valid configuration can reach the
other side (an uncontrollable pair, a non-singular L̂, a P outside eq:LMI, a run breaking eq:Voft under the
printed rule) the claim's function is given a context holding just the numbers its comparison reads.

Not flipped here, and why: ``lemma2`` (a finite-difference error of the exact trajectory; it differs only if
the library's L̄ or integration is wrong) and ``E_c_vs_c1`` (the one-step error is −2Ez by construction of
the inputs: the status says the paper's E is off by c₁/c, and only a wrong simulator changes it).
"""

from types import SimpleNamespace

import numpy as np
import pytest

from petlab import bounds
from petlab.products import report as R


def status(claim_function, ctx):
    """The status the claim's comparison gives on ``ctx`` (through its declaration, which checks it)."""
    rows = claim_function.spec.evaluate(ctx)
    assert len(rows) == 1
    return rows[0].status


@pytest.fixture(scope="module")
def paper(paper_config):
    return R.ReportContext(paper_config.replace(horizon=4.0), substeps=4)


@pytest.fixture(scope="module")
def hurwitz(paper_config):
    """ẋ = −100x, two agents: eq:eta and eq:etadel have slopes < 1; η twice the larger infimum; the printed rule."""
    base = paper_config.replace(A=np.array([[-100.0]]), B=np.array([[1.0]]), P=np.array([[1.0]]), alpha=0.5,
                                agents=2, edges=[[1, 2]], x0=np.array([[1.0], [-1.0]]), sampling_period=1e-4,
                                b=0.1, delay_bound=1e-4, delay_set=[1e-4], horizon=0.05, strategy="theorem3")
    c2, c3 = R.ReportContext(base).eta_conditions[:2]
    assert c2.feasible and c3.feasible
    return R.ReportContext(base.replace(eta=2 * max(c2.eta_min, c3.eta_min)), substeps=2)


# -- the η rows and what hangs on them --------------------------------------------------------------------
@pytest.mark.parametrize("claim", ["_eta_eta", "_eta_etadel", "_remark_small_h", "_constant_terms", "_tk_printed"])
def test_the_eta_rows_differ_on_the_example_and_match_on_a_hurwitz_system(paper, hurwitz, claim):
    f = getattr(R, claim)
    assert status(f, paper) == "differs"
    assert status(f, hurwitz) == "match"


def test_figures_are_certified_only_for_the_printed_rule_with_an_admissible_eta(paper, hurwitz):
    assert status(R._figures_certified, paper) == "not certified"  # theorem3-state, and no η satisfies eq:etadel
    assert status(R._figures_certified, hurwitz) == "match"
    # the same admissible η with the state-only rule: the theorem does not cover that rule
    state_rule = R.ReportContext(hurwitz.cfg.replace(strategy="theorem3-state"), substeps=2)
    assert status(R._figures_certified, state_rule) == "not certified"


def test_lambda_bar_row_matches_when_lambda_bar_is_at_most_one(paper, hurwitz):
    assert paper.k3.lambda_bar > 1 and status(R._lambda_bar_etadel, paper) == "differs"
    assert hurwitz.k3.lambda_bar == pytest.approx(1.0) and status(R._lambda_bar_etadel, hurwitz) == "match"


def test_upsilon_row_flips_with_a_long_delay(paper, paper_config):
    assert status(R._upsilon, paper) == "match"
    long = R.ReportContext(paper_config.replace(horizon=4.0, delay_bound=0.5, delay_set=[0.5]))
    assert status(R._upsilon, long) == "differs"


# -- the simulated rows ---------------------------------------------------------------------------------
def test_disagreement_rows_flip_with_a_wide_initial_state(paper, paper_config):
    assert status(R._disagreement_state, paper) == "holds empirically"
    assert status(R._disagreement_printed, paper) == "match"
    wide = R.ReportContext(paper_config.replace(horizon=4.0, x0=30 * np.asarray(paper_config.x0)), substeps=4)
    assert wide.main_check.max_limit_ratio > 1  # the squared disagreement starts 200 times above the limit
    assert status(R._disagreement_state, wide) == "differs"
    assert status(R._disagreement_printed, wide) == "differs"


def test_V_rows_flip_on_a_diverging_sampled_loop(paper, paper_config):
    assert status(R._Voft_state, paper) == "holds empirically"
    assert status(R._Voft_printed, paper) == "match"
    # periodic sampling at h = 0.3 s diverges for the example's A (the pre-flight refuses it unless allowed)
    unstable = R.ReportContext(paper_config.replace(horizon=6.0, strategy="periodic", sampling_period=0.3,
                                                    delay_set=[0.3], delay_bound=0.3, eta=1e-3, allow_unstable=True),
                               substeps=4, printed_rule=False)
    assert unstable.main_check.max_V_ratio > 1e3
    assert status(R._Voft_state, unstable) == "differs"
    # the printed rule's row on a run whose V leaves the envelope (the consensus check of a growing trajectory)
    t = np.linspace(0, 5, 51)
    x = paper_config.x0[None] * np.exp(2 * t)[:, None, None]
    grown = bounds.consensus_check(paper.s, t, x, paper_config.eta)
    assert status(R._Voft_printed, SimpleNamespace(printed=(None, grown))) == "differs"
    assert status(R._disagreement_printed, SimpleNamespace(printed=(None, grown))) == "differs"


def test_inter_event_row_of_the_state_rule_flips_with_a_tiny_eta(paper, paper_config):
    assert status(R._tk_state, paper) == "holds empirically"
    tiny = R.ReportContext(paper_config.replace(horizon=4.0, eta=1e-6), printed_rule=False)
    assert tiny.main.min_inter_event_time.min() <= paper_config.delay_bound
    assert status(R._tk_state, tiny) == "differs"


def test_pair_bound_holds_when_every_pair_is_a_pair_of_neighbours(paper, paper_config):
    assert status(R._pair_bound_any_pair, paper) == "differs"  # agents 1 and 4 are not neighbours
    complete = R.ReportContext(paper_config.replace(horizon=4.0, edges=[[1, 2], [1, 3], [1, 4], [2, 3], [2, 4],
                                                                         [3, 4]]), substeps=4, printed_rule=False)
    assert status(R._pair_bound_any_pair, complete) == "match"


def test_sparser_row_flips_for_the_periodic_rule(paper_config):
    full = R.ReportContext(paper_config, printed_rule=False)  # the paper's 20 s: (0, 3] s against (3, 20] s
    assert status(R._sparser, full) == "match"
    periodic = R.ReportContext(paper_config.replace(strategy="periodic"), printed_rule=False)
    assert status(R._sparser, periodic) == "differs"


# -- the design rows ----------------------------------------------------------------------------------
def test_eig_A_matches_for_the_printed_eigenvalues(paper, paper_config):
    assert status(R._eig_A, paper) == "differs"  # the printed 0.125 ± 0.5i is not A's 0.125 ± 0.4i
    printed = R.ReportContext(paper_config.replace(A=np.array([[0.125, -0.5], [0.5, 0.125]]), P=None))
    assert status(R._eig_A, printed) == "match"


def _design_stub(**s):
    return SimpleNamespace(s=SimpleNamespace(**s), values={})


def test_ctrb_lmi_theorem1_and_lambda_min_rows_flip_on_the_numbers_they_read(paper):
    assert status(R._ctrb, paper) == "match"
    assert status(R._ctrb, _design_stub(dynamics=SimpleNamespace(ctrb_singular_values=np.array([1.0, 0.0])),
                                        n=2)) == "differs"
    assert status(R._lmi, paper) == "match"
    stub = _design_stub(P=np.eye(2), alpha=0.1)
    stub.max_alpha = -0.5  # no α > 0 makes eq:LMI hold
    assert status(R._lmi, stub) == "differs"
    assert status(R._theorem1, paper) == "match"
    th1 = SimpleNamespace(holds=False, n_zero=1, max_nonzero=-1.0, null_space_residual=0.0)
    assert status(R._theorem1, _design_stub(theorem1=lambda: th1, n=2, N=4, c=1.0)) == "differs"
    # L̂ = ℒ ⊗ P is singular on every graph: the printed λ_min(L̂) = 0 differs from what is used ...
    assert status(R._lambda_min_Lhat, paper) == "differs"
    # ... and a non-singular L̂ (not a Laplacian's) would make the printed quantity usable
    assert status(R._lambda_min_Lhat, _design_stub(Lhat=np.diag([1.0, 2.0, 3.0]), n=1,
                                                   lambda_min_nonzero_Lhat=1.0)) == "match"


def test_every_claim_of_the_report_module_with_two_statuses_is_flipped_here():
    """The claims of petlab.products.report that declare more than one status are all exercised above (or named in the
    module docstring as not flippable)."""
    from pathlib import Path

    from petlab.products import claims

    here = Path(__file__).read_text()
    specs = [s for s in claims.registered(["petlab.products.report"]) if len(s.statuses) > 1]
    assert specs
    for s in specs:
        assert f"R.{s.func.__name__}" in here or f'"{s.func.__name__}"' in here or s.key in ("lemma2", "E_c_vs_c1"), \
            s.key


# -- the atlas's rows (petlab.products.atlas, read from data/atlas/atlas.csv) ----------------------------------------
def test_atlas_non_hurwitz_row_flips_when_the_table_has_a_non_hurwitz_row_with_an_eta():
    from petlab.products import atlas

    def row_status(df):
        rows = {r[0]: r for r in atlas.atlas_claims(df)}
        st = rows["atlas_non_hurwitz"][5]
        assert st in atlas._atlas_report_rows.spec.statuses  # what the report's declaration allows
        return st

    df = atlas.read_atlas()
    non_hurwitz = df.index[~df.hurwitz.astype(bool)]
    assert len(non_hurwitz) > 1 and not df.loc[non_hurwitz, "eta_exists"].any()  # the committed table: no η
    assert row_status(df) == "differs"
    one = df.copy()
    one.loc[non_hurwitz[0], "eta_exists"] = True  # one non-Hurwitz case with a solution
    assert row_status(one) == "depends on the system"
    every = df.copy()
    every.loc[non_hurwitz, "eta_exists"] = True
    assert row_status(every) == "match"
