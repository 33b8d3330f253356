"""Issue 2: Lemma 1 (eq:LyapV), Theorem 1 (eq:Lbar), Lemma 2 (eq:ContInput), discretisation."""

import numpy as np
import pytest
import scipy.integrate as sint
import scipy.linalg as sla
from conftest import PAPER_A, PAPER_B, PAPER_P, PAPER_X0
from hypothesis import given
from hypothesis import strategies as st

import petlab
from petlab.bounds import E_matrix


def test_theorem1_on_the_paper_example(paper_system):
    rep = paper_system.theorem1()
    assert rep.holds
    assert rep.n_zero == 2
    assert rep.max_nonzero < -0.09
    assert rep.null_space_residual < 1e-12
    assert paper_system.beta == pytest.approx(0.0411028, rel=1e-5)


def test_c_default_and_rejection(paper_system):
    assert paper_system.c == pytest.approx(1 / (2 - np.sqrt(2)))
    assert paper_system.c1 == pytest.approx(2 * paper_system.c)
    g = petlab.path_graph(4)
    with pytest.raises(petlab.PetlabValueError, match=r"c = 1 is too small; Theorem 1 needs c >= 1/lambda2 = 1.70711"):
        petlab.MultiAgentSystem((PAPER_A, PAPER_B), g, P=PAPER_P, c=1.0)


def test_lemma1_V_is_kron_form_and_zero_exactly_at_consensus(paper_system, rng):
    Lhat = np.kron(paper_system.graph.laplacian, PAPER_P)
    for _ in range(5):
        x = rng.normal(size=(4, 2))
        assert paper_system.V(x) == pytest.approx(x.ravel() @ Lhat @ x.ravel(), rel=1e-12)
        assert paper_system.V(x) > 0
    common = np.tile(rng.normal(size=2), (4, 1))
    assert abs(paper_system.V(common)) < 1e-12


@st.composite
def random_setups(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    r = np.random.default_rng(seed)
    n = draw(st.integers(1, 3))
    N = draw(st.integers(2, 7))
    A = r.normal(size=(n, n))
    B = r.normal(size=(n, 1))
    # random connected graph: random spanning tree plus random extra edges
    edges = [[int(r.integers(1, k + 1)), k + 1] for k in range(1, N)]
    for _ in range(int(r.integers(0, N))):
        i, j = r.choice(N, size=2, replace=False) + 1
        if [min(i, j), max(i, j)] not in [sorted(e) for e in edges]:
            edges.append([int(i), int(j)])
    return A, B, N, edges, seed


@given(random_setups())
def test_theorem1_and_lemma1_on_random_systems(setup):
    A, B, N, edges, seed = setup
    try:
        dyn = petlab.AgentDynamics(A, B)
    except petlab.PetlabValueError:
        return  # uncontrollable draw
    if dyn.ctrb_singular_values[-1] < 1e-5 * dyn.ctrb_singular_values[0]:
        return
    g = petlab.Graph.from_edges(edges, agents=N)
    P = petlab.riccati_design(A, B, alpha=0.1).P
    s = petlab.MultiAgentSystem(dyn, g, P=P, alpha=0.1)
    rep = s.theorem1()
    assert rep.holds, (rep.n_zero, rep.max_nonzero, rep.null_space_residual)
    r = np.random.default_rng(seed)
    x = r.normal(size=(N, len(A)))
    assert s.V(x) == pytest.approx(x.ravel() @ s.Lhat @ x.ravel(), rel=1e-10, abs=1e-12)
    assert abs(s.V(np.tile(x[0], (N, 1)))) < 1e-10


def test_lemma2_V_decays_and_dVdt_matches_xLbarx(paper_system):
    t = np.linspace(0, 20, 20001)
    res = petlab.simulate_continuous(paper_system, PAPER_X0, t)
    # central differences of V against x^T Lbar x; with dt = 1 ms the O(dt^2) error is about 1.3e-5 of
    # max|dV/dt| near t = 0, where V is most curved; 5e-5 is the stated tolerance
    dV = np.gradient(res.V, t, edge_order=2)
    scale = np.max(np.abs(res.Vdot))
    np.testing.assert_allclose(dV[1:-1], res.Vdot[1:-1], rtol=0, atol=5e-5 * scale)
    # and in integral form: V(t) - V(0) = int_0^t x^T Lbar x ds (cumulative Simpson)
    integral = sint.cumulative_simpson(res.Vdot, x=t, initial=0)
    np.testing.assert_allclose(res.V - res.V[0], integral, rtol=0, atol=1e-8 * res.V[0])
    assert np.all(res.Vdot <= 1e-9 * scale)  # Theorem 1: x^T Lbar x <= 0
    assert np.all(np.diff(res.V) <= 1e-12)
    assert res.V[-1] < 1e-3 * res.V[0]
    # exactness: the grid recursion equals a direct expm at the final time
    np.testing.assert_allclose(res.x[-1].ravel(), sla.expm(paper_system.Ac * 20) @ PAPER_X0.ravel(), rtol=1e-9)


@pytest.mark.parametrize("h", [0.002, 0.01, 0.1])
def test_c2d_matches_expm_and_quadrature(h):
    G, Gam = petlab.c2d_zoh(PAPER_A, PAPER_B, h)
    np.testing.assert_allclose(G, sla.expm(PAPER_A * h), rtol=1e-12)
    quad = np.array([sint.quad(lambda s, i=i: (sla.expm(PAPER_A * s) @ PAPER_B)[i, 0], 0, h, epsabs=1e-14)[0]
                     for i in range(2)])
    np.testing.assert_allclose(Gam[:, 0], quad, rtol=1e-9)
    Phi, Gt = petlab.intersample_matrices(PAPER_A, PAPER_B, h)
    np.testing.assert_allclose(Phi, G, rtol=1e-12)
    np.testing.assert_allclose(Gt, Gam, rtol=1e-10)


def test_E_is_the_integral_of_eq_E(paper_system):
    h = 0.002
    cBF = paper_system.c * PAPER_B @ paper_system.F
    E_quad = np.array([[sint.quad(lambda s, i=i, j=j: (sla.expm(PAPER_A * (h - s)) @ cBF)[i, j], 0, h,
                                  epsabs=1e-15)[0] for j in range(2)] for i in range(2)])
    np.testing.assert_allclose(E_matrix(paper_system, h), E_quad, rtol=1e-9)
