"""Survivors of design.py's mutation run (data/mutation/), each killed by what it got wrong."""

import numpy as np
import pytest

import petlab
from petlab.design import feedback_gain, lmi_design

P = np.array([[2.0, 0.3], [0.3, 1.0]])


def test_the_gain_is_minus_b_transpose_p_for_one_and_for_two_inputs():
    """F = −BᵀP (eq:F), B given as a column, as a vector (one input) or with two inputs."""
    B1 = np.array([[0.5], [-1.5]])
    np.testing.assert_allclose(feedback_gain(P, B1), -(B1.T @ P), rtol=1e-15)
    np.testing.assert_allclose(feedback_gain(P, B1.ravel()), -(B1.T @ P), rtol=1e-15)
    B2 = np.array([[0.5, 1.0], [-1.5, 0.25]])
    F = feedback_gain(P, B2)
    assert F.shape == (2, 2)
    np.testing.assert_allclose(F, [[-(0.5 * 2.0 - 1.5 * 0.3), -(0.5 * 0.3 - 1.5 * 1.0)],
                                   [-(1.0 * 2.0 + 0.25 * 0.3), -(1.0 * 0.3 + 0.25 * 1.0)]], rtol=1e-15)


def test_the_designs_defaults_are_the_documented_ones():
    """lmi_design's margin is LMI_MARGIN = 1e-6 (above the solvers' 1e-8, its comment); riccati_design's α is 0.1,
    the paper's (as lmi_design's)."""
    import inspect

    from petlab.design import LMI_MARGIN, lmi_design, riccati_design

    assert LMI_MARGIN == 1e-6 and inspect.signature(lmi_design).parameters["margin"].default == LMI_MARGIN
    cfg = petlab.load_paper_example()
    res = riccati_design(cfg.A, cfg.B)
    assert res.alpha == 0.1 == inspect.signature(lmi_design).parameters["alpha"].default
    np.testing.assert_allclose(res.P, riccati_design(cfg.A, cfg.B, alpha=0.1).P, rtol=0, atol=0)


@pytest.mark.parametrize("alpha", [0.1, 0.3])
def test_the_lmi_design_sits_on_its_margin_and_its_normalisation(alpha):
    """max t subject to tI ⪯ W ⪯ I and sym(AW + WAᵀ − 2BBᵀ + 2αW) ⪯ −LMI_MARGIN·I (eq:LMI in W = P⁻¹): at the
    paper's example both the normalisation (λ_max(W) = 1) and the LMI's margin (−1e-6) are active; recomputed here
    from P with numpy, and eq:LMI itself holds for P."""
    cfg = petlab.load_paper_example()
    A, B = np.asarray(cfg.A), np.asarray(cfg.B)
    res = lmi_design(A, B, alpha)
    P = res.P
    W = np.linalg.inv(P)
    L = A @ W + W @ A.T - 2 * B @ B.T + 2 * alpha * W
    assert np.linalg.eigvalsh((L + L.T) / 2)[-1] == pytest.approx(-1e-6, rel=0.01)
    assert np.linalg.eigvalsh(W)[-1] == pytest.approx(1.0, rel=1e-6)
    M = P @ A + A.T @ P - 2 * P @ B @ B.T @ P + 2 * alpha * P
    assert np.linalg.eigvalsh((M + M.T) / 2)[-1] < 0 and res.max_eig == pytest.approx(np.linalg.eigvalsh(M)[-1])


def test_verify_lmi_takes_half_the_largest_alpha_and_refuses_what_is_not_a_design():
    """Without α, verify_lmi checks α = max_alpha / 2; P must be positive definite and α > 0."""
    from petlab.design import max_alpha, verify_lmi

    cfg = petlab.load_paper_example()
    A, B, P = np.asarray(cfg.A), np.asarray(cfg.B), np.asarray(cfg.P)
    res = verify_lmi(P, A, B)
    assert res.alpha == pytest.approx(max_alpha(P, A, B) / 2, rel=1e-12) and res.status == "verified"
    with pytest.raises(petlab.PetlabValueError, match="alpha"):
        verify_lmi(P, A, B, alpha=0.0)
    with pytest.raises(petlab.PetlabValueError, match="P must be .*positive definite"):
        verify_lmi(-P, A, B, alpha=0.1)
