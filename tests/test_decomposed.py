"""The decomposed certificate with delays (petlab.certificates.decomposed): its structure, soundness and re-check.

* the map of every transition of the network is the flow followed by every agent's own reset (N = 2, 3, 4);
* an agent's trigger reads only the arrivals on its incoming channels; the mirror maps the loop to itself;
* two agents against the exact enumeration (the decomposed bound at most a few per cent above it);
* the vectorised re-check of every transition against the exact kind's own re-check (N = 2, 3);
* forgeries refused, one per term; a forged rate broken by the beam; the beam's sequence replayed in the kernel;
* both backends (SDPA and Clarabel) certify two agents.
"""

from itertools import product

import numpy as np
import pytest

import petlab
from petlab.certificates import (
    DecomposedCertificate,
    Delayed,
    DelayedCertificate,
    agent_modes,
    beam_search,
    certify_delayed,
    delayed_loop,
    path_delays,
    trigger_forms,
    verify_certificate,
)
from petlab.certificates.agents import AgentPieces, Mirror
from petlab.certificates.modes import inflight, selection
from petlab.certificates.product import DecomposedStorage

H = 0.002


def _path(paper_system, N):
    s = paper_system
    return petlab.MultiAgentSystem((s.A, s.B), petlab.path_graph(N), P=s.P, alpha=s.alpha)


@pytest.fixture(scope="module")
def small(two_agents):
    """Two agents, delays 2–3 steps, theorem3-state with a dead time of 3: exact and decomposed at one rate."""
    kw = dict(sampling_period=H, delays=(0.004, 0.006), sigma=0.5, eta=1.0, rate=0.3)
    dec = certify_delayed(two_agents, "theorem3-state:dead_time=3", method="decomposed", **kw)
    exact = certify_delayed(two_agents, "theorem3-state:dead_time=3", method="exact", **kw)
    assert dec.certified and exact.certified, (dec.message, exact.message)
    return dec, exact


@pytest.mark.parametrize("N,delays,mode", [(2, (0.010, 0.014), "same"), (3, (0.004, 0.006), "per-neighbour"),
                                           (4, (0.010, 0.014), "same"), (4, 0.006, "same"),
                                           (4, (0.004, 0.006), "per-neighbour")])
def test_the_map_is_the_flow_then_every_agents_own_reset(paper_system, N, delays, mode):
    """For every transition of the network, ``M_t − I`` has the flow's rows for x̃ and, for each agent, the rows of its
    own part of the transition alone (``agent_rows``: the others idle): ``M_t = R_t F``, to the last bit."""
    loop = delayed_loop(_path(paper_system, N), H, delays, mode=mode)
    agents = agent_modes(loop)
    n, nx, core = loop.n, loop.nx, loop.nx + loop.N * loop.n
    seen = set()
    for combo in product(*[range(len(a.transitions)) for a in agents]):
        arrived, fired, delayed = np.zeros(loop.C, bool), np.zeros(N, bool), np.zeros(loop.C, bool)
        for j, k in enumerate(combo):
            v = agents[j].transitions[k]
            for q, c in enumerate(agents[j].channels):
                arrived[c], delayed[c] = v.arrived[q], v.delayed[q]
            fired[j] = v.fires
        key = (arrived.tobytes(), fired.tobytes(), delayed.tobytes())
        if key in seen:
            continue
        seen.add(key)
        D = loop.step_delta(arrived, fired, delayed)
        assert np.array_equal(D[:nx], loop.flow_delta[:nx])
        for j, k in enumerate(combo):
            rows = loop.agent_rows(j, agents[j].transitions[k])
            assert np.array_equal(D[nx + j * n:nx + (j + 1) * n], rows["e"])
            for c in agents[j].channels:
                assert np.array_equal(D[core + c * n:core + (c + 1) * n], rows[c])
    assert len(seen) > 10


def test_a_trigger_reads_only_its_incoming_arrivals(paper_system):
    """Agent i's form with any arrivals equals its form with only the arrivals on the channels into i."""
    loop = delayed_loop(paper_system, H, (0.010, 0.014), mode="per-neighbour")
    rng = np.random.default_rng(0)
    agents = agent_modes(loop)
    for _ in range(12):
        arr = rng.random(loop.C) < 0.5
        f = trigger_forms(loop, "theorem2:dead_time=7", sigma=0.5, eta=1.0, delay_bound=0.014, arrived=arr)
        for i, a in enumerate(agents):
            only = np.zeros(loop.C, bool)
            only[list(a.incoming)] = arr[list(a.incoming)]
            g = trigger_forms(loop, "theorem2:dead_time=7", sigma=0.5, eta=1.0, delay_bound=0.014, arrived=only)
            assert np.array_equal(f.Q[i], g.Q[i]) and f.kappa[i] == g.kappa[i]
        outside = [c for c in range(loop.C) if c not in agents[1].incoming]
        flipped = arr.copy()
        flipped[outside] = ~flipped[outside]
        g = trigger_forms(loop, "theorem2:dead_time=7", sigma=0.5, eta=1.0, delay_bound=0.014, arrived=flipped)
        assert np.array_equal(f.Q[1], g.Q[1])


@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
def test_the_mirror_maps_the_loop_to_itself(paper_system, mode):
    """On the path, i → N−1−i is a signed permutation of the tree coordinates that maps the flow, every agent's rows
    and the trigger forms onto their images (to rounding)."""
    loop = delayed_loop(paper_system, H, (0.010, 0.014), mode=mode)
    forms = trigger_forms(loop, "theorem3-state:dead_time=7", sigma=0.5, eta=10.85, delay_bound=0.014)
    mr = Mirror.of(AgentPieces(loop, forms))
    assert mr is not None and mr.agent == [3, 2, 1, 0]
    assert max(mr.errors().values()) < 1e-12
    assert np.array_equal(np.abs(mr.R) @ np.abs(mr.R).T, np.eye(loop.dim))


def test_two_agents_against_the_exact_enumeration(small):
    """At the same rate the exact method's V_inf is the smallest over all per-mode storages, which contain the
    decomposed ones: exact ≤ decomposed ≤ exact · 1.04 (FINDINGS: +3 % for theorem3-state with the paper's delays)."""
    dec, exact = small
    assert dec.method == "decomposed" and exact.method == "exact"
    assert isinstance(dec, DecomposedCertificate) and type(exact) is DelayedCertificate
    assert exact.V_inf * (1 - 1e-6) <= dec.V_inf <= exact.V_inf * 1.04
    assert dec.lmis == exact.lmis and dec.modes == exact.modes


def _exact_view(dec):
    """The decomposed certificate as the exact kind holds one (a storage per mode of ``network``, a multiplier row per
    transition), assembled here from the agents' tables without the library's product code."""
    loop = dec.loop
    exact = Delayed(loop, dec.forms, mirror=False)
    agents = agent_modes(loop)
    local = [{(v.source, v.arrived, v.fires, v.delayed): k for k, v in enumerate(a.transitions)} for a in agents]
    P = dec.storages.P0 + 0.0
    storages = []
    for m in exact.modes:
        full = P + sum(dec.storages.E[j][agents[j].modes.index(mj)] for j, mj in enumerate(m))
        T = selection(loop, inflight(loop, m))
        storages.append(T.T @ full @ T)
    tau = np.zeros((len(exact.trans), loop.N))
    for row, tr in enumerate(exact.trans):
        m = exact.modes[tr.source]
        for j, a in enumerate(agents):
            own = list(a.channels)
            k = local[j][(a.modes.index(m[j]), tuple(bool(tr.arrived[c]) for c in own), bool(tr.fired[j]),
                          tuple(bool(tr.delayed[c]) for c in own))]
            code = sum(1 << q for q, c in enumerate(a.incoming) if tr.arrived[c])
            tau[row, j] = dec.multipliers[j][k, code] if tr.free[j] else 0.0
    return DelayedCertificate(**{**dec.__dict__, "problem": exact, "storages": tuple(storages), "multipliers": tau})


@pytest.mark.parametrize("N", [2, 3])
def test_the_vectorised_recheck_is_the_exact_kinds_recheck(paper_system, small, N):
    """The batched re-check of every transition and mode gives the margins the exact kind's own loop over its
    inequalities gives, on the same storages and multipliers (to 1e-9 relative)."""
    if N == 2:
        dec = small[0]
    else:
        dec = certify_delayed(_path(paper_system, 3), "theorem2:dead_time=3", sampling_period=H,
                              delays=(0.004, 0.006), sigma=0.5, eta=1.0, rate=0.3, method="decomposed")
        assert dec.certified, dec.message
    mine, ref = verify_certificate(dec), verify_certificate(_exact_view(dec))
    assert mine.ok and ref.ok, (mine.failures, ref.failures)
    for key in ("lmi", "P", "bound", "multipliers"):
        np.testing.assert_allclose(mine.margins[key], ref.margins[key], rtol=1e-9, atol=1e-15)


def _forged(dec, **changes):
    return DecomposedCertificate(**{**dec.__dict__, **changes})


def test_forgeries_are_refused_one_per_term(small):
    """A storage block halved, a multiplier's sign flipped, the constant 1 % short, the rate raised, a lag not in
    flight given storage, another agent's error read: each is refused, and names what failed."""
    dec = small[0]
    assert verify_certificate(dec).ok
    S = dec.storages
    j, m = 1, next(m for m in range(len(S.E[1])) if np.abs(S.E[1][m]).max() > 0)
    halved = [e.copy() for e in S.E]
    halved[j][m] = 0.5 * halved[j][m]
    assert not verify_certificate(_forged(dec, storages=DecomposedStorage(S.P0, halved))).ok
    tau = [t.copy() for t in dec.multipliers]
    k, col = np.unravel_index(np.argmax(tau[0]), tau[0].shape)
    tau[0][k, col] = -tau[0][k, col]
    ver = verify_certificate(_forged(dec, multipliers=tau))
    assert not ver.ok and any("multiplier is negative" in f for f in ver.failures)
    ver = verify_certificate(_forged(dec, c=dec.c * 0.99))
    assert not ver.ok and any("homogenised constant" in f for f in ver.failures)
    ver = verify_certificate(_forged(dec, rate=dec.rate * 50))
    assert not ver.ok and any("largest eigenvalue" in f for f in ver.failures)
    pieces = dec.problem.pieces
    m0 = next(m for m, md in enumerate(pieces.agents[0].modes) if not any(md[1]))  # nothing of agent 1 in flight
    lag = pieces.idc[pieces.agents[0].channels[0]]
    for rows in (lag, pieces.ie[1]):
        phantom = [e.copy() for e in S.E]
        phantom[0][m0][np.ix_(rows, rows)] += np.eye(len(rows))
        ver = verify_certificate(_forged(dec, storages=DecomposedStorage(S.P0, phantom)))
        assert not ver.ok and any("outside its own" in f for f in ver.failures)


def test_a_shrunk_slack_breaks_the_local_proof(paper_system, monkeypatch):
    """Beyond GLOBAL_LIMIT the proof is the decomposed LMIs themselves (Weyl): it holds on the solver's numbers, and
    fails once one agent's slack S_j is shrunk (while P and τ, hence every transition's LMI, are unchanged)."""
    import petlab.certificates.decomposed as D

    monkeypatch.setattr(D, "GLOBAL_LIMIT", 10)
    monkeypatch.setattr(D, "SAMPLED_TRANSITIONS", 500)
    dec = certify_delayed(_path(paper_system, 3), "theorem2:dead_time=3", sampling_period=H, delays=(0.004, 0.006),
                          sigma=0.5, eta=1.0, rate=0.3, method="decomposed")
    assert dec.certified and "decomposed LMIs re-checked" in dec.message, dec.message
    prob = dec.problem
    x = np.array(dec.slacks)
    S = prob.S[0]
    idx = S.pairs()[2]
    x[idx] *= 0.5
    ver = verify_certificate(_forged(dec, slacks=x))
    assert not ver.ok and any("local proof" in f for f in ver.failures)


def test_the_beam_breaks_a_forged_rate_and_its_sequence_replays_in_the_kernel(small, two_agents):
    """The beam's worst path, as a delay trace, gives the kernel the same V at every instant (1e-12 relative);
    a certificate whose rate is forged × 50 is broken by the beam (ratio > 1)."""
    dec = small[0]
    loop = dec.loop
    Pxx = dec.start_storage()[:loop.nx, :loop.nx]
    v = np.linalg.eigh(Pxx)[1][:, -1]
    x = v * np.sqrt(100 * dec.V_inf / (v @ Pxx @ v))
    path = beam_search(dec, x, steps=500, after=300)
    assert path.arrivals.sum() > 0 and path.delayed.sum() > 0  # the sequence has broadcasts and chosen arrivals
    X0 = (np.kron(loop.W, np.eye(loop.n)) @ x).reshape(2, 2)
    res = petlab.simulate(two_agents, X0, sampling_period=H, horizon=H * 500, strategy=dec.rule, eta=dec.eta,
                          sigma=dec.sigma, delays=path_delays(dec, path), delay_bound=dec.delay_bound, record="full",
                          record_models=True)
    _, V, _ = dec.storage_trace(res)
    K = len(path.V)
    np.testing.assert_allclose(V[:K], path.V, rtol=1e-12)
    forged = _forged(dec, rate=dec.rate * 50, lam=1 - H * dec.rate * 50)
    assert beam_search(forged, x, steps=300).ratio > 1


@pytest.mark.parametrize("backend", ["SDPA", "CLARABEL"])
def test_both_backends_certify_two_agents(small, two_agents, backend):
    """SDPA (the optional extra) and Clarabel (its dual form) certify the same problem within 1 % of each other."""
    if backend == "SDPA" and not petlab.certificates.sdpa_available():
        pytest.skip("sdpa-python is not installed (petlab[sdp])")
    cert = certify_delayed(two_agents, "theorem3-state:dead_time=3", sampling_period=H, delays=(0.004, 0.006),
                           sigma=0.5, eta=1.0, rate=0.3, method="decomposed", solver=backend)
    assert cert.certified and cert.solver == backend, cert.message
    np.testing.assert_allclose(cert.V_inf, small[0].V_inf, rtol=0.01)


def test_auto_chooses_the_method_and_says_which(two_agents, paper_system):
    """``method="auto"``: the exact enumeration for two agents, the decomposed method for the paper's four; an unknown
    method is refused with the choices; without delays the decomposed method is refused."""
    from petlab.certificates.search import delayed_problem

    kw = dict(sampling_period=H, delays=(0.010, 0.014), sigma=0.5, eta=10.85)
    assert type(delayed_problem(two_agents, "theorem2:dead_time=7", **kw)).__name__ == "Delayed"
    assert type(delayed_problem(paper_system, "theorem2:dead_time=7", **kw)).__name__ == "Decomposed"
    with pytest.raises(petlab.PetlabValueError, match=r"unknown method 'fast'; allowed: 'auto', 'exact', 'decomposed'"):
        delayed_problem(two_agents, "theorem2:dead_time=7", method="fast", **kw)
    with pytest.raises(petlab.PetlabValueError, match=r"more than 20000\); method='decomposed'"):
        delayed_problem(paper_system, "theorem2:dead_time=7", method="exact", **kw)
    with pytest.raises(petlab.PetlabValueError, match=r"method='decomposed' is the certificate with delays"):
        petlab.certify(two_agents, "theorem2", sampling_period=H, sigma=0.5, eta=1.0, method="decomposed")


def test_a_certificate_carried_to_another_eta_is_re_checked_and_scales(small, two_agents):
    """``at_eta``: the same storages and multipliers at 4η, re-checked; V_inf four times (as a solve at 4η gives, to
    the solver's tolerance); a rule whose constant is not η (the relative rule's own option) is refused."""
    dec = small[0]
    four = dec.at_eta(4.0 * dec.eta)
    assert four.certified and four.method == "decomposed" and four.V_inf == pytest.approx(4 * dec.V_inf, rel=1e-12)
    assert four.intersample_bound == pytest.approx(4 * dec.intersample_bound, rel=1e-12)
    solved = certify_delayed(two_agents, "theorem3-state:dead_time=3", sampling_period=H, delays=(0.004, 0.006),
                             sigma=0.5, eta=4.0, rate=0.3, method="decomposed")
    assert four.V_inf == pytest.approx(solved.V_inf, rel=1e-3)
    rel = certify_delayed(two_agents, "relative:models=1,eta=1,dead_time=3", sampling_period=H, delays=(0.004, 0.006),
                          sigma=0.05, eta=1.0, rate=0.05, method="decomposed")
    assert rel.certified, rel.message
    with pytest.raises(petlab.PetlabValueError, match="do not scale with η"):
        rel.at_eta(2.0)
    two = rel.at_eta(2.0, strategy="relative:models=1,eta=2,dead_time=3")  # its η is its own option: named
    assert two.certified and two.V_inf == pytest.approx(2 * rel.V_inf, rel=1e-12)
    with pytest.raises(petlab.PetlabValueError, match="dead time of 2 steps"):
        rel.at_eta(2.0, strategy="relative:models=1,eta=2,dead_time=2")
    with pytest.raises(petlab.PetlabValueError, match="do not scale with η"):  # the option left at 1
        rel.at_eta(2.0, strategy="relative:models=1,eta=1,dead_time=3")


def test_the_sigma_search_without_each_re_check_finds_the_same_sigma(two_agents):
    """``verify_each=False`` (the solver's feasibility at each σ, the final certificate re-checked) ends where the search
    that re-checks every σ ends, with a certified certificate there."""
    kw = dict(sampling_period=H, delays=(0.004, 0.006), eta=1.0, tol=0.05, method="decomposed")
    every = petlab.max_sigma(two_agents, "theorem2:dead_time=3", **kw)
    last = petlab.max_sigma(two_agents, "theorem2:dead_time=3", verify_each=False, **kw)
    assert every.sigma_max is not None and every.sigma_max > 1
    assert last.sigma_max == pytest.approx(every.sigma_max, rel=0.05) and last.certificate.certified
