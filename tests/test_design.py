"""Issue 2: the design layer on the paper's example and on random systems (eq:LMI, eq:F)."""

import numpy as np
import pytest
from conftest import PAPER_A, PAPER_B, PAPER_P
from hypothesis import given
from hypothesis import strategies as st

import petlab
from petlab.design import LMI_MARGIN, lmi_matrix


def test_eigenvalues_of_A_differ_from_printed_value():
    # The paper prints λ(A) = 0.125 ± 0.5i; the exact values are 0.125 ± sqrt(0.202375) i.
    ev = petlab.AgentDynamics(PAPER_A, PAPER_B).eigenvalues
    np.testing.assert_allclose(ev.real, [0.125, 0.125], rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.abs(ev.imag), [np.sqrt(0.202375)] * 2, rtol=1e-12)
    assert abs(abs(ev[0].imag) - 0.5) > 0.04  # the printed 0.5 is not a rounding of 0.4499


def test_paper_pair_is_controllable():
    sv = petlab.AgentDynamics(PAPER_A, PAPER_B).ctrb_singular_values
    assert sv[-1] / sv[0] > 0.5


def test_printed_P_satisfies_lmi_and_its_largest_alpha():
    a = petlab.max_alpha(PAPER_P, PAPER_A, PAPER_B)
    assert a == pytest.approx(0.243766, abs=1e-6)
    for alpha in (0.01, 0.1, 0.24):
        assert np.linalg.eigvalsh(lmi_matrix(PAPER_P, PAPER_A, PAPER_B, alpha))[-1] < 0
    assert np.linalg.eigvalsh(lmi_matrix(PAPER_P, PAPER_A, PAPER_B, a + 1e-6))[-1] > 0


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.2])
def test_lmi_solver_finds_a_verified_P(solver, alpha):
    r = petlab.lmi_design(PAPER_A, PAPER_B, alpha, solver=solver)
    assert r.solver == solver
    assert np.linalg.eigvalsh(r.P)[0] > 0
    assert np.linalg.eigvalsh(lmi_matrix(r.P, PAPER_A, PAPER_B, alpha))[-1] < 0
    np.testing.assert_allclose(r.P, r.P.T, atol=0)


def test_riccati_design_gives_minus_qI_and_agrees_with_lmi_feasibility():
    for q in (0.5, 1.0, 2.0):
        r = petlab.riccati_design(PAPER_A, PAPER_B, alpha=0.1, q=q)
        np.testing.assert_allclose(lmi_matrix(r.P, PAPER_A, PAPER_B, 0.1), -q * np.eye(2), atol=1e-9)
    # both routes produce P that the independent verifier accepts for the same alpha
    P_lmi = petlab.lmi_design(PAPER_A, PAPER_B, 0.1).P
    P_care = petlab.riccati_design(PAPER_A, PAPER_B, 0.1).P
    for P in (P_lmi, P_care):
        assert petlab.verify_lmi(P, PAPER_A, PAPER_B, 0.1).max_eig < 0
        assert petlab.max_alpha(P, PAPER_A, PAPER_B) > 0.1


def test_verify_lmi_rejects_a_P_that_fails():
    with pytest.raises(petlab.PetlabValueError, match="does not satisfy eq:LMI for alpha = 0.3"):
        petlab.verify_lmi(PAPER_P, PAPER_A, PAPER_B, alpha=0.3)
    with pytest.raises(ValueError, match="positive definite"):
        petlab.verify_lmi(-PAPER_P, PAPER_A, PAPER_B, 0.1)
    with pytest.raises(ValueError, match="symmetric"):
        petlab.verify_lmi(PAPER_P + np.array([[0, 0.1], [0, 0]]), PAPER_A, PAPER_B, 0.1)


def test_feedback_gain_is_minus_BtP():
    np.testing.assert_allclose(petlab.feedback_gain(PAPER_P, PAPER_B), -(PAPER_B.T @ PAPER_P))


def test_uncontrollable_pair_is_rejected():
    with pytest.raises(petlab.PetlabValueError, match="not controllable.*rank 1 < n = 2"):
        petlab.AgentDynamics(np.diag([1.0, 2.0]), [[1.0], [0.0]])


@st.composite
def controllable_pairs(draw):
    n = draw(st.integers(1, 4))
    m = draw(st.integers(1, 2))
    seed = draw(st.integers(0, 2**31 - 1))
    r = np.random.default_rng(seed)
    A = r.normal(size=(n, n))
    B = r.normal(size=(n, m))
    return A, B


@given(controllable_pairs())
def test_riccati_and_lmi_on_random_systems(pair):
    A, B = pair
    sv = np.linalg.svd(np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(len(A))]), compute_uv=False)
    if sv[-1] < 1e-6 * sv[0]:
        return  # nearly uncontrollable draws are not this test's subject
    r = petlab.riccati_design(A, B, alpha=0.1)
    assert np.linalg.eigvalsh(lmi_matrix(r.P, A, B, 0.1))[-1] < 0
    s = petlab.lmi_design(A, B, alpha=0.1)
    assert np.linalg.eigvalsh(lmi_matrix(s.P, A, B, 0.1))[-1] <= -LMI_MARGIN * 0.5
