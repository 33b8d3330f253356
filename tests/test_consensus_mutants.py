"""Lemma 1, Theorem 1 and Lemma 2 (petlab.consensus) on the general case: weighted graphs, non-symmetric states.

Every quantity is recomputed here from its definition with numpy (eq:LyapV, eq:Lbar, Theorem 1, Lemma 2), on a
graph whose weights all differ, so that a formula that drops a weight a_ij, a transpose or a factor is seen.
"""

import numpy as np
import pytest
import scipy.linalg as sla

import petlab
from petlab.consensus import ZERO_EIG_RTOL, Theorem1Report, lyapunov_value

A = np.array([[0.2, -0.8], [0.26, 0.05]])
B = np.array([[0.7], [-1.1]])
P = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])
EDGES = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1], [1, 3]]
WEIGHTS = [0.5, 2.0, 1.0, 3.0, 0.25, 1.5]


@pytest.fixture(scope="module")
def weighted():
    return petlab.MultiAgentSystem((A, B), petlab.Graph.from_edges(EDGES, weights=WEIGHTS), P=P)


def _adjacency():
    Ad = np.zeros((5, 5))
    for (i, j), w in zip(EDGES, WEIGHTS):
        Ad[i - 1, j - 1] = Ad[j - 1, i - 1] = w
    return Ad


def _laplacian():
    Ad = _adjacency()
    return np.diag(Ad.sum(axis=1)) - Ad


def test_the_weighted_laplacian_and_its_eigenvalues(weighted):
    L = _laplacian()
    np.testing.assert_allclose(np.asarray(weighted.graph.laplacian), L, atol=0)
    w = np.linalg.eigvalsh(L)
    assert weighted.graph.lambda2 == pytest.approx(w[1], rel=1e-12)
    assert weighted.graph.lambda_max == pytest.approx(w[-1], rel=1e-12)
    assert weighted.c == pytest.approx(1 / w[1], rel=1e-12) and weighted.c1 == pytest.approx(2 / w[1], rel=1e-12)


def test_lemma1_V_carries_the_weights(weighted, rng):
    """V = Σ_{i<j} a_ij (x_i − x_j)ᵀ Q (x_i − x_j) (eq:LyapV3) = χᵀ(ℒ ⊗ Q)χ (eq:LyapV), for a batch of states."""
    Ad = _adjacency()
    Q = np.array([[2.0, 0.3], [0.3, 0.5]])
    x = rng.normal(size=(3, 5, 2)) * np.array([1.0, 3.0])
    want = np.array([sum(Ad[i, j] * (x[b, i] - x[b, j]) @ Q @ (x[b, i] - x[b, j]) for i in range(5)
                         for j in range(i + 1, 5)) for b in range(3)])
    np.testing.assert_allclose(lyapunov_value(x, weighted.graph, Q), want, rtol=1e-12)
    np.testing.assert_allclose(weighted.V(x, Q), want, rtol=1e-12)
    np.testing.assert_allclose(weighted.V(x[0]), x[0].ravel() @ np.kron(_laplacian(), P) @ x[0].ravel(), rtol=1e-12)
    np.testing.assert_allclose(weighted.Lhat, np.kron(_laplacian(), P), atol=0)
    with pytest.raises(petlab.PetlabValueError, match=r"x must have shape \(\.\.\., N, n\) with N = 5"):
        lyapunov_value(x[:, :4], weighted.graph, Q)


def test_theorem1_and_beta_from_the_definitions(weighted):
    """A_c = I ⊗ A + cℒ ⊗ BF, L̄ = L̂A_c + A_cᵀL̂ (eq:Lbar): n zero eigenvalues on span{1 ⊗ ς}, the rest negative;
    β = λ_min≠0(−L̄)/λ_max(L̂)."""
    L, c = _laplacian(), weighted.c
    F = -B.T @ P
    np.testing.assert_allclose(weighted.F, F, atol=0)
    Ac = np.kron(np.eye(5), A) + c * np.kron(L, B @ F)
    Lhat = np.kron(L, P)
    Lbar = Lhat @ Ac + Ac.T @ Lhat
    np.testing.assert_allclose(weighted.Ac, Ac, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(weighted.Lbar, (Lbar + Lbar.T) / 2, rtol=1e-12, atol=1e-12)
    rep = weighted.theorem1()
    w = np.linalg.eigvalsh((Lbar + Lbar.T) / 2)
    np.testing.assert_allclose(rep.eigenvalues, w, rtol=1e-9, atol=1e-12)
    assert rep.holds and rep.n_zero == rep.n_expected == 2
    assert rep.max_nonzero == pytest.approx(w[w < -1e-9].max(), rel=1e-9)
    assert rep.null_space_residual < 1e-10
    wl = np.linalg.eigvalsh(Lhat)
    nz = -w[-w > 1e-9 * np.abs(w).max()]
    assert weighted.beta == pytest.approx(nz.min() / wl[-1], rel=1e-9)
    assert weighted.lambda_max_Lhat == pytest.approx(wl[-1], rel=1e-12)
    assert weighted.lambda_min_nonzero_Lhat == pytest.approx(wl[wl > 1e-9 * wl[-1]].min(), rel=1e-12)
    np.testing.assert_allclose(weighted.PBBP, P @ B @ B.T @ P, rtol=1e-14)


def test_the_report_holds_only_when_every_part_of_theorem1_does():
    base = dict(eigenvalues=np.zeros(3), n_zero=2, n_expected=2, max_nonzero=-0.1, null_space_residual=1e-8,
                beta=0.1)
    assert Theorem1Report(**base).holds
    assert not Theorem1Report(**{**base, "n_zero": 3}).holds
    assert not Theorem1Report(**{**base, "max_nonzero": 0.0}).holds
    assert not Theorem1Report(**{**base, "null_space_residual": 1.0000001e-8}).holds
    assert ZERO_EIG_RTOL == 1e-9


def test_c_below_one_over_lambda2_is_refused_on_a_weighted_graph(weighted):
    g = weighted.graph
    lam2 = g.lambda2
    assert petlab.MultiAgentSystem((A, B), g, P=P, c=1 / lam2).c == 1 / lam2
    assert petlab.MultiAgentSystem((A, B), g, P=P, c=(1 / lam2) * (1 - 1e-13)).c < 1 / lam2
    with pytest.raises(petlab.PetlabValueError, match=r"Theorem 1 needs c >= 1/lambda2"):
        petlab.MultiAgentSystem((A, B), g, P=P, c=(1 / lam2) * (1 - 1e-11))
    with pytest.raises(petlab.PetlabValueError, match="c"):
        petlab.MultiAgentSystem((A, B), g, P=P, c=0.0)
    big = petlab.MultiAgentSystem((A, B), g, P=P, c=3.0)
    assert big.c == 3.0 and big.c1 == 6.0


def test_lemma2_on_a_weighted_graph_with_a_non_uniform_grid(weighted, rng):
    """χ(t) = e^{A_c t}χ(0) at every t (uniform and not, t₀ > 0); dV/dt = χᵀL̄χ (Lemma 2) by central differences."""
    x0 = rng.normal(size=(5, 2)) * np.arange(1, 6)[:, None]
    Ac = weighted.Ac
    for t in (np.linspace(0.0, 2.0, 201), np.array([0.3, 0.35, 0.9, 1.7, 1.71]), np.linspace(0.5, 1.5, 11)):
        res = petlab.simulate_continuous(weighted, x0, t)
        want = np.array([sla.expm(Ac * s) @ x0.ravel() for s in t]).reshape(len(t), 5, 2)
        np.testing.assert_allclose(res.x, want, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(res.V, [weighted.V(w) for w in want], rtol=1e-9)
        np.testing.assert_allclose(res.Vdot, [w.ravel() @ weighted.Lbar @ w.ravel() for w in want], rtol=1e-9)
        np.testing.assert_allclose(res.disagreement, petlab.disagreement(want), rtol=1e-9)
    t = np.linspace(0.0, 1.0, 2001)
    res = petlab.simulate_continuous(weighted, x0, t)
    dV = (res.V[2:] - res.V[:-2]) / (t[2] - t[0])
    np.testing.assert_allclose(dV, res.Vdot[1:-1], rtol=1e-5, atol=1e-6 * np.abs(res.Vdot).max())
    assert np.all(res.Vdot[1:] < 0)
    with pytest.raises(petlab.PetlabValueError, match="non-negative and non-decreasing"):
        petlab.simulate_continuous(weighted, x0, [0.0, 0.2, 0.1])
    with pytest.raises(petlab.PetlabValueError, match="non-negative and non-decreasing"):
        petlab.simulate_continuous(weighted, x0, [-0.1, 0.2])


@pytest.mark.parametrize("N", [2, 64, 65, 130])
def test_the_disagreement_is_the_largest_pairwise_distance(N, rng):
    x = rng.normal(size=(2, N, 3)) * np.linspace(1, 4, N)[:, None]
    want = [max(np.linalg.norm(x[b, i] - x[b, j]) for i in range(N) for j in range(N)) for b in range(2)]
    np.testing.assert_allclose(petlab.disagreement(x), want, rtol=1e-13)
    assert petlab.disagreement(x[0]) == pytest.approx(want[0], rel=1e-13)
    with pytest.raises(petlab.PetlabValueError, match=r"x must have shape \(\.\.\., N, n\)"):
        petlab.disagreement(np.zeros(3))


def test_the_dense_matrices_are_refused_beyond_3000_rows():
    one = (np.array([[0.1]]), np.array([[1.0]]))
    ok = petlab.MultiAgentSystem(one, petlab.path_graph(3000), P=[[1.0]])
    assert ok.Lhat.shape == (3000, 3000)
    big = petlab.MultiAgentSystem(one, petlab.path_graph(3001), P=[[1.0]])
    for what in ("Lhat", "Ac"):
        with pytest.raises(petlab.PetlabValueError, match=f"{what} is a dense"):
            getattr(big, what)


def _with_Lbar(diagonal):
    """A scalar system on a path whose L̄ is replaced by ``diag(diagonal)`` (the eigenvalue rule of Theorem 1's
    report and of β, tested on eigenvalues chosen next to the zero tolerance)."""
    one = petlab.MultiAgentSystem((np.array([[0.0]]), np.array([[1.0]])), petlab.path_graph(len(diagonal)), P=[[1.0]])
    one.__dict__["Lbar"] = np.diag(np.asarray(diagonal, dtype=float))  # cached_property: the instance's value wins
    return one


def test_an_eigenvalue_is_zero_below_1e9_of_the_larger_of_one_and_the_spectrum():
    """|λ| ≤ 1e-9·max(1, max|λ|): with every |λ| < 1 the floor 1 sets the tolerance to 1e-9 exactly."""
    rep = _with_Lbar([0.0, -1.5e-9]).theorem1()
    assert rep.n_zero == 1 and rep.max_nonzero == -1.5e-9
    assert _with_Lbar([0.0, -1.5e-9]).beta == pytest.approx(1.5e-9 / 2.0, rel=1e-12)  # λ_max(L̂) = λ_max(ℒ)·1 = 2
    assert _with_Lbar([0.0, -0.5e-9, -0.7]).theorem1().n_zero == 2
    # a spectrum above 1: the tolerance scales with it
    assert _with_Lbar([0.0, -3e-9, -10.0]).theorem1().n_zero == 2


def test_no_zero_eigenvalue_has_an_empty_null_space_with_no_residual():
    rep = _with_Lbar([-1.0, -2.0]).theorem1()
    assert rep.n_zero == 0 and rep.null_space_residual == 0.0 and not rep.holds


def test_V_and_the_disagreement_of_a_diverged_state_are_infinite_not_an_error(weighted):
    """A diverging run reaches inf: V and the disagreement report a non-finite value, they do not refuse it."""
    x = np.ones((5, 2))
    x[2, 0] = np.inf
    with np.errstate(invalid="ignore"):  # inf·0 in the quadratic form, inf − inf on the diagonal: nan
        assert not np.isfinite(lyapunov_value(x, weighted.graph, P))
        assert not np.isfinite(petlab.disagreement(x))
        big = np.zeros((70, 1))
        big[3, 0] = np.inf
        assert not np.isfinite(petlab.disagreement(big))


@pytest.mark.parametrize("N", [3, 65])
def test_the_disagreement_keeps_every_batch_axis(N, rng):
    x = rng.normal(size=(2, 3, N, 2))
    want = np.array([[max(np.linalg.norm(x[a, b, i] - x[a, b, j]) for i in range(N) for j in range(N))
                      for b in range(3)] for a in range(2)])
    got = petlab.disagreement(x)
    assert got.shape == (2, 3)
    np.testing.assert_allclose(got, want, rtol=1e-13)


def test_a_repeated_instant_is_allowed_in_the_continuous_flow(weighted, rng):
    """t non-decreasing (not increasing): a repeated instant gives the same state twice."""
    x0 = rng.normal(size=(5, 2))
    t = np.array([0.0, 0.4, 0.4, 1.0])
    res = petlab.simulate_continuous(weighted, x0, t)
    want = np.array([sla.expm(weighted.Ac * s) @ x0.ravel() for s in t]).reshape(4, 5, 2)
    np.testing.assert_allclose(res.x, want, rtol=1e-9, atol=1e-12)


def test_a_system_without_p_is_designed_at_alpha_one_tenth():
    """MultiAgentSystem without P and α: P from eq:LMI at α = 0.1 (lmi_design's default, the paper's)."""
    from petlab.design import lmi_design

    sys_ = petlab.MultiAgentSystem((A, B), petlab.Graph.from_edges(EDGES, weights=WEIGHTS))
    np.testing.assert_allclose(sys_.P, lmi_design(A, B, 0.1).P, rtol=1e-9)
    assert sys_.lmi.alpha == 0.1
