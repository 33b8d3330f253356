"""Survivors of issue 29's product module under mutation (data/mutation/): the product's indexing, its sample, and the
pairwise and between-samples factors of a decomposed storage recomputed here, mode by mode, with numpy only."""

import math

import numpy as np
import pytest

import petlab
from petlab.certificates import delayed_loop, trigger_forms
from petlab.certificates.agents import AgentPieces
from petlab.certificates.product import DecomposedStorage, ProductIndex, pair_factors

H = 0.002


@pytest.fixture(scope="module")
def index(paper_system):
    s = paper_system
    mas = petlab.MultiAgentSystem((s.A, s.B), petlab.path_graph(3), P=s.P, alpha=s.alpha)
    loop = delayed_loop(mas, H, (0.004, 0.006), mode="per-neighbour")
    forms = trigger_forms(loop, "theorem3-state:dead_time=3", sigma=0.5, eta=1.0, delay_bound=0.006)
    return ProductIndex(loop, AgentPieces(loop, forms, storage="local").agents)


def _storage(index, seed=3, scale=1.0):
    """A positive definite storage of every mode: P_0 ≻ 0 on ξ and random positive semidefinite agent blocks."""
    rng = np.random.default_rng(seed)
    dim = index.loop.dim
    X = rng.standard_normal((dim, dim))
    E = []
    for a in index.agents:
        Y = rng.standard_normal((len(a.modes), dim, 2))
        E.append(Y @ np.transpose(Y, (0, 2, 1)))
    return DecomposedStorage(scale * (X @ X.T / dim + 0.5 * np.eye(dim)), [scale * e for e in E])


def test_a_decomposed_storage_is_frozen(index):
    """The storage a certificate was verified with cannot be replaced afterwards (as every part of a re-check)."""
    import dataclasses

    st = _storage(index)
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.P0 = np.eye(index.loop.dim)


def test_flat_is_the_position_in_modes_all(index):
    """``flat`` is documented as the row of a mode in ``modes_all`` (the per-mode norms are looked up by it)."""
    modes = index.modes_all()
    assert len(modes) == index.modes
    np.testing.assert_array_equal(index.flat(modes), np.arange(index.modes))
    np.testing.assert_array_equal(index.flat(modes[::-1]), np.arange(index.modes)[::-1])


def test_the_sample_is_reproducible_and_reaches_every_local_transition(index):
    """The re-check's sample beyond the enumeration limit: the same with the default seed on every run (seed 0), and
    every agent's part uniform over all its transitions, the first and the last included."""
    K = index.sample(4000)
    np.testing.assert_array_equal(K, index.sample(4000, seed=0))
    assert not np.array_equal(K, index.sample(4000, seed=1))
    for j, a in enumerate(index.agents):
        counts = np.bincount(K[:, j], minlength=len(a.transitions))
        assert len(counts) == len(a.transitions)
        assert counts.min() > 0, j
        assert abs(counts.mean() - 4000 / len(a.transitions)) < 1e-9
        assert counts.max() < 3 * 4000 / len(a.transitions)


def _coordinates(loop, flying):
    """x̃, e and the lags of the channels in flight (module notes of petlab.certificates.loops)."""
    core = loop.nx + loop.N * loop.n
    idx = list(range(core))
    for c in np.flatnonzero(flying):
        idx.extend(range(core + c * loop.n, core + (c + 1) * loop.n))
    return np.array(idx)


@pytest.mark.parametrize("batch,which", [(4096, "all"), (5, "all"), (4096, "one")])
def test_pair_factors_agree_with_a_mode_by_mode_recomputation(index, batch, which):
    """f_ij = max_m λ_max(D_ij C(0) P_m⁻¹ C(0)ᵀ D_ijᵀ); the grid's largest value over τ; and the bound between grid
    points max_m (√grid_m + h/(2(points−1))·√2·e^{‖A‖h}(‖A‖‖X P_m^{-1/2}‖ + ‖B‖‖U P_m^{-1/2}‖))², each mode's P_m
    inverted here (not through a Cholesky factor), in batches of any size, for every mode or for one."""
    loop, storage, points = index.loop, _storage(index, scale=1000.0), 5
    modes = index.modes_all() if which == "all" else index.modes_all()[7:8]
    pf, grid, bound = pair_factors(index, storage, modes, points=points, batch=batch)
    N, n, h = loop.N, loop.n, loop.h
    flight = np.zeros((len(modes), loop.C), dtype=bool)
    for j, a in enumerate(index.agents):
        for q, m in enumerate(modes[:, j]):
            flight[q, a.in_flight(int(m))] = True
    nA, nB = np.linalg.norm(loop.system.A, 2), np.linalg.norm(loop.system.B, 2)
    want_pf, want_grid, want_bound, slopes = np.zeros((N, N)), 0.0, 0.0, []
    for q, m in enumerate(modes):
        r = _coordinates(loop, flight[q])
        P = (storage.P0 + sum(storage.E[j][m[j]] for j in range(N)))[np.ix_(r, r)]
        Pinv = np.linalg.inv(P)
        mode_grid = 0.0
        for k, tau in enumerate(np.linspace(0.0, h, points)):
            C = loop.flow_matrix(float(tau))[:, r]
            for i in range(N):
                for l in range(i + 1, N):
                    D = C[i * n:(i + 1) * n] - C[l * n:(l + 1) * n]
                    top = np.linalg.eigvalsh(D @ Pinv @ D.T)[-1]
                    want_grid, mode_grid = max(want_grid, top), max(mode_grid, top)
                    if k == 0:
                        want_pf[i, l] = want_pf[l, i] = max(want_pf[i, l], top)
        X, U = loop.x_prev[:, r], loop.u_prev[:, r]
        nX = math.sqrt(np.linalg.eigvalsh(X @ Pinv @ X.T)[-1])
        nU = math.sqrt(np.linalg.eigvalsh(U @ Pinv @ U.T)[-1])
        slope = math.sqrt(2) * math.exp(nA * h) * (nA * nX + nB * nU)
        want_bound = max(want_bound, (math.sqrt(mode_grid) + h / (2 * (points - 1)) * slope) ** 2)
        slopes.append(slope)
    if which == "all":
        assert 0 < want_grid < 1 and 0 < max(slopes) < 1  # below 1: a maximum started at 1 instead of 0 would show
    np.testing.assert_allclose(pf, want_pf, rtol=1e-9, atol=0)
    assert abs(grid - want_grid) <= 1e-9 * want_grid
    assert abs(bound - want_bound) <= 1e-9 * want_bound
    assert np.all(np.diag(pf) == 0)


def test_a_batch_of_many_channels_gives_every_transition_its_own_lmi(paper_system):
    """A path of 12 agents with per-neighbour delays has 22 channels: the batches are grouped by the channels in flight
    before and after and by the arrivals (3 × 22 flags), more than the 63 bits of an integer key hold.  Every LMI of a
    batch equals that transition's LMI re-checked alone.  (Keys packed into int64 bits mixed up transitions here that
    differ only in a high channel's flight, and gave them another's coordinates: 2 of these 157 transitions, found
    under mutation.)"""
    from petlab.certificates.decomposed import Decomposed
    from petlab.certificates.product import transition_lmis

    s = paper_system
    mas = petlab.MultiAgentSystem((s.A, s.B), petlab.path_graph(12), P=s.P, alpha=s.alpha)
    loop = delayed_loop(mas, H, (0.004, 0.006), mode="per-neighbour")
    forms = trigger_forms(loop, "theorem3-state:dead_time=3", sigma=0.5, eta=1.0, delay_bound=0.006)
    dec = Decomposed(loop, forms, mirror=False)
    index, storage = dec.index, _storage(dec.index)
    assert loop.C == 22
    tau_of, forms_of = (lambda K, arr: np.ones((len(K), loop.N))), dec._forms_of()
    base = index.sample(1, seed=2)[0]
    K = np.array([np.where(np.arange(loop.N) == j, v, base) for j, a in enumerate(index.agents)
                  for v in range(len(a.transitions))])  # every agent's every transition, the others fixed
    K = np.unique(K, axis=0)
    together = {}
    for L in transition_lmis(index, storage, tau_of, forms_of, K, always=False):
        for q in range(L.core.shape[0]):
            together[L.label(q)] = (L.core[q], L.storage[q], [t[2][q] if np.ndim(t[2]) == 3 else t[2] for t in L.terms])
    assert len(together) == len(K)
    for t in range(len(K)):
        (L,) = transition_lmis(index, storage, tau_of, forms_of, K[t:t + 1], always=False)
        core, P, Qs = together[L.label(0)]
        assert core.shape == L.core[0].shape, t
        np.testing.assert_array_equal(core, L.core[0])
        np.testing.assert_array_equal(P, L.storage[0])
        for Q, term in zip(Qs, L.terms):
            np.testing.assert_array_equal(Q, term[2])
