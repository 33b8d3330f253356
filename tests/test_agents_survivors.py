"""Survivors of issue 29's agents module under mutation (data/mutation/): each agent's slack support, the chop."""

import numpy as np
import pytest

import petlab
from petlab.certificates import delayed_loop, trigger_forms
from petlab.certificates.agents import AgentPieces

H = 0.002


def _path(paper_system, N):
    s = paper_system
    return petlab.MultiAgentSystem((s.A, s.B), petlab.path_graph(N), P=s.P, alpha=s.alpha)


@pytest.mark.parametrize("storage", ["local", "none"])
def test_each_agents_support_is_exactly_the_coordinates_its_terms_touch(paper_system, storage):
    """supports[j] (agent j's slack block): every coordinate of its storage rows and columns, its lags not in flight and
    its trigger forms is in it (complete: the agent's LMI misses no term), and nothing else (minimal: a column in it
    that no term of agent j touches would be a variable of nobody's). Also: the model's chopped entries are round-off
    (``zeroed`` below CHOP of the largest)."""
    from petlab.certificates.agents import CHOP

    loop = delayed_loop(_path(paper_system, 3), H, (0.004, 0.006), mode="per-neighbour")
    forms = trigger_forms(loop, "theorem3-state:dead_time=3", sigma=0.5, eta=1.0, delay_bound=0.006)
    st = AgentPieces(loop, forms, storage=storage)
    for j, a in enumerate(st.agents):
        touched = np.zeros(st.dim, dtype=bool)
        for v in a.transitions:
            J, D = st.delta_rows(j, v)
            touched |= np.any(np.abs(J + D) > 0, axis=0)
            touched[st.coords(j, v.source)] = True
            touched[st.phantoms(j, v.source)] = True
        trig = np.zeros(st.dim, dtype=bool)
        for alpha in st.patterns(j):
            Q = st.trigger(j, alpha)[0]
            assert Q.shape == (st.dim, st.dim)
            trig |= np.any(Q != 0, axis=0)
        assert trig.any()  # the trigger reads something
        assert np.array_equal(np.asarray(st.supports[j]), np.flatnonzero(touched | trig)), j
    big = max(np.abs(st.That @ loop.flow_delta @ st.Thinv).max(), 1.0)
    assert 0.0 <= st.zeroed < CHOP * big
