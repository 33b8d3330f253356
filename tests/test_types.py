"""The ecosystem's types (python-control systems, networkx graphs) accepted, and type mistakes
reported as :class:`petlab.PetlabTypeError` by every public function (a walk over ``petlab.__all__``).
"""

from __future__ import annotations

import inspect

import control
import networkx as nx
import numpy as np
import pytest

import petlab
from petlab._validate import PetlabTypeError, PetlabValueError

A = np.array([[0.2, -0.8], [0.26, 0.05]])  # the paper's agents (Section VI)
B = np.array([[0.7], [-1.1]])
P = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])
X0 = np.array([[-5.5, -6.1], [-1.6, -1.5], [5.9, 2.5], [12.35, 15.1]])


@pytest.fixture(scope="module")
def system():
    return petlab.MultiAgentSystem((A, B), petlab.path_graph(4), P=P, alpha=0.1)


# ------------------------------------------------------------------------------------------------
# python-control
# ------------------------------------------------------------------------------------------------
def test_agent_dynamics_from_a_control_state_space_system():
    sys = control.ss(A, B, [[1.0, 0.0]], [[0.0]])
    agents = petlab.AgentDynamics(sys)
    np.testing.assert_array_equal(agents.A, A)
    np.testing.assert_array_equal(agents.B, B)
    # the same design as from the arrays: C and D play no role
    from_ss = petlab.MultiAgentSystem(sys, petlab.path_graph(4), P=P, alpha=0.1)
    from_arrays = petlab.MultiAgentSystem((A, B), petlab.path_graph(4), P=P, alpha=0.1)
    np.testing.assert_array_equal(from_ss.F, from_arrays.F)
    assert from_ss.c == from_arrays.c


def test_agent_dynamics_round_trip_through_control():
    sys = petlab.AgentDynamics(A, B).to_control()
    assert isinstance(sys, control.StateSpace) and control.isctime(sys, strict=True)
    np.testing.assert_array_equal(sys.A, A)
    np.testing.assert_array_equal(sys.C, np.eye(2))


@pytest.mark.parametrize("dt", [0.1, True])
def test_a_discrete_time_system_is_refused(dt):
    sysd = control.ss(A, B, np.eye(2), np.zeros((2, 1)), dt)
    with pytest.raises(PetlabValueError, match=r"discrete-time system \(dt = .*\); eq:agents is continuous-time"):
        petlab.AgentDynamics(sysd)
    with pytest.raises(PetlabValueError, match="discrete-time"):
        petlab.MultiAgentSystem(sysd, petlab.path_graph(4), P=P)


def test_a_transfer_function_is_refused_with_the_way_out():
    with pytest.raises(PetlabTypeError, match=r"python-control TransferFunction; give a state-space system .*control.ss"):
        petlab.AgentDynamics(control.tf([1], [1, 2, 1]))


def test_b_with_a_control_system_is_a_type_mistake():
    with pytest.raises(PetlabTypeError, match="B must be omitted when A is a python-control system"):
        petlab.AgentDynamics(control.ss(A, B, np.eye(2), 0), B)
    with pytest.raises(PetlabTypeError, match=r"B is missing"):
        petlab.AgentDynamics(A)


def test_an_uncontrollable_control_system_is_refused():
    with pytest.raises(PetlabValueError, match="not controllable"):
        petlab.AgentDynamics(control.ss([[1.0, 0.0], [0.0, 2.0]], [[1.0], [0.0]], np.eye(2), 0))


# ------------------------------------------------------------------------------------------------
# networkx
# ------------------------------------------------------------------------------------------------
def test_from_networkx_carries_weights_and_maps_nodes_in_their_order():
    G = nx.Graph()
    G.add_edge("c", "a", weight=2.5)
    G.add_edge("a", "b")  # no weight: a_ij = 1
    G.add_edge("b", "d", weight=0.5)
    g = petlab.Graph.from_networkx(G)
    # agents 1..4 are the nodes in G.nodes order: c, a, b, d
    assert list(G.nodes) == ["c", "a", "b", "d"]
    expected = np.array([[0, 2.5, 0, 0], [2.5, 0, 1, 0], [0, 1, 0, 0.5], [0, 0, 0.5, 0]])
    np.testing.assert_array_equal(g.adjacency, expected)
    # another order on request
    g2 = petlab.Graph.from_networkx(G, nodelist=["a", "b", "c", "d"])
    assert g2.neighbors(1) == [2, 3] and g2.adjacency[0, 2] == 2.5


def test_to_networkx_round_trip():
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 1]], weights=[1.0, 2.0, 3.0, 4.0])
    H = g.to_networkx()
    assert sorted(H.nodes) == [1, 2, 3, 4]
    assert H[4][1]["weight"] == 4.0 and H[2][3]["weight"] == 2.0
    np.testing.assert_array_equal(petlab.Graph.from_networkx(H).adjacency, g.adjacency)
    np.testing.assert_allclose(nx.laplacian_matrix(H, nodelist=[1, 2, 3, 4]).toarray(), g.laplacian)


def test_a_networkx_graph_is_accepted_wherever_a_graph_is(system):
    G = nx.path_graph(4)  # nodes 0..3 -> agents 1..4
    from_nx = petlab.MultiAgentSystem((A, B), G, P=P, alpha=0.1)
    np.testing.assert_array_equal(from_nx.graph.laplacian, system.graph.laplacian)
    assert from_nx.c == system.c
    np.testing.assert_allclose(petlab.lyapunov_value(X0, G, P), petlab.lyapunov_value(X0, system.graph, P))


@pytest.mark.parametrize("G, match", [
    (nx.DiGraph([(0, 1), (1, 0)]), "directed networkx graph"),
    (nx.MultiGraph([(0, 1), (0, 1), (1, 2)]), "multigraph"),
    (nx.Graph([(0, 1), (2, 3)]), "not connected"),
    (nx.Graph([(0, 1), (1, 1)]), "self loops"),
    (nx.Graph([(0, 1, {"weight": -1.0})]), "negative weight"),
])
def test_networkx_graphs_outside_the_papers_assumptions_are_refused(G, match):
    with pytest.raises(PetlabValueError, match=match):
        petlab.Graph.from_networkx(G)


def test_a_non_numeric_networkx_weight_is_a_type_mistake():
    with pytest.raises(PetlabTypeError, match=r"the weight of edge \(0, 1\) must be a number; got 'heavy'"):
        petlab.Graph.from_networkx(nx.Graph([(0, 1, {"weight": "heavy"})]))
    with pytest.raises(PetlabTypeError, match="use petlab.Graph.from_networkx"):
        petlab.Graph(nx.path_graph(3))


def test_graph_family_matches_the_builders():
    assert petlab.Graph.family("ring", 10).edge_list() == petlab.ring_graph(10).edge_list()
    assert petlab.Graph.family("path", 5).edge_list() == petlab.path_graph(5).edge_list()
    chords = petlab.Graph.family("ring_with_chords", 50, seed=3)
    assert chords.edge_list() == petlab.ring_with_chords(50, seed=3).edge_list()
    with pytest.raises(PetlabValueError, match="unknown graph family 'star'"):
        petlab.Graph.family("star", 5)


def _config(graph: dict, agents: int = 10) -> dict:
    return {
        "system": {"A": A.tolist(), "B": B.tolist()},
        "graph": graph,
        "trigger": {"sampling_period": 0.002, "eta": 10.85},
        "initial": {"x0": np.linspace(-5, 5, 2 * agents).reshape(agents, 2).tolist()},
    }


def test_a_toml_config_names_a_graph_family():
    cfg = petlab.config_from_dict(_config({"family": "ring", "agents": 10}))
    assert cfg.agents == 10 and cfg.edges == petlab.ring_graph(10).edge_list()
    cfg = petlab.config_from_dict(_config({"family": "ring_with_chords", "agents": 10, "seed": 2}))
    assert cfg.edges == petlab.ring_with_chords(10, seed=2).edge_list()
    # round trip: the family is resolved into its edges
    assert petlab.config_from_dict(cfg.to_dict()).edges == cfg.edges


@pytest.mark.parametrize("graph, error, match", [
    ({"family": "ring"}, PetlabValueError, r"family = 'ring' needs 'agents'"),
    ({"family": "ring", "agents": 10, "edges": [[1, 2]]}, PetlabValueError, "either 'edges'.*or 'family', not both"),
    ({"family": "star", "agents": 10}, PetlabValueError, "unknown graph.family 'star'"),
    ({"family": 3, "agents": 10}, PetlabTypeError, "graph.family must be a string"),
    ({"family": "ring", "agents": 2.5}, PetlabTypeError, "graph.agents must be an integer"),
    ({"agents": 10}, PetlabValueError, r"\[graph\] needs 'edges'"),
    ({"edges": [[1, 2]], "seed": 1}, PetlabValueError, "graph.seed is the seed of a graph family"),
])
def test_graph_family_mistakes(graph, error, match):
    with pytest.raises(error, match=match):
        petlab.config_from_dict(_config(graph))


# ------------------------------------------------------------------------------------------------
# a walk over the public functions: a wrong type is a PetlabTypeError
# ------------------------------------------------------------------------------------------------
class _Opaque:
    """A value of no type petlab accepts anywhere."""

    def __repr__(self):
        return "<opaque>"


WRONG = _Opaque()


def _valid_calls(system, paper_config):
    """One valid call per public callable: ``name -> (callable, kwargs)``; every keyword is then made wrong."""
    g = petlab.path_graph(4)
    return {
        "Graph": (petlab.Graph, {"adjacency": g.adjacency}),
        "Graph.from_edges": (petlab.Graph.from_edges, {"edges": [[1, 2], [2, 3]], "agents": 3, "weights": [1.0, 2.0]}),
        "Graph.from_networkx": (petlab.Graph.from_networkx, {"G": nx.path_graph(3), "weight": "weight",
                                                             "nodelist": [0, 1, 2]}),
        "Graph.family": (petlab.Graph.family, {"name": "ring", "N": 5, "seed": 0}),
        "Graph.coerce": (petlab.Graph.coerce, {"value": g}),
        "Graph.neighbors": (g.neighbors, {"i": 2}),
        "path_graph": (petlab.path_graph, {"N": 4}),
        "ring_graph": (petlab.ring_graph, {"N": 4}),
        "ring_with_chords": (petlab.ring_with_chords, {"N": 12, "mean_degree": 3.0, "seed": 0}),
        "AgentDynamics": (petlab.AgentDynamics, {"A": A, "B": B}),
        "AgentDynamics.coerce": (petlab.AgentDynamics.coerce, {"value": (A, B)}),
        "MultiAgentSystem": (petlab.MultiAgentSystem, {"dynamics": (A, B), "graph": g, "P": P, "alpha": 0.1,
                                                       "c": 2.0}),
        "MultiAgentSystem.V": (system.V, {"x": X0, "Q": P}),
        "c2d_zoh": (petlab.c2d_zoh, {"A": A, "B": B, "h": 0.01}),
        "intersample_matrices": (petlab.intersample_matrices, {"A": A.tolist(), "B": B.tolist(), "tau": 0.01}),
        "lyapunov_value": (petlab.lyapunov_value, {"x": X0, "graph": g, "Q": P}),
        "disagreement": (petlab.disagreement, {"x": X0}),
        "simulate_continuous": (petlab.simulate_continuous, {"system": system, "x0": X0, "t": [0.0, 0.1, 0.2]}),
        "lmi_design": (petlab.lmi_design, {"A": A, "B": B, "alpha": 0.1, "solver": "CLARABEL", "margin": 1e-6}),
        "riccati_design": (petlab.riccati_design, {"A": A, "B": B, "alpha": 0.1, "q": 1.0}),
        "verify_lmi": (petlab.verify_lmi, {"P": P, "A": A, "B": B, "alpha": 0.1}),
        "max_alpha": (petlab.max_alpha, {"P": P, "A": A, "B": B}),
        "lmi_matrix": (petlab.lmi_matrix, {"P": P, "A": A, "B": B, "alpha": 0.1}),
        "feedback_gain": (petlab.feedback_gain, {"P": P, "B": B}),
        "FixedDelay": (petlab.FixedDelay, {"seconds": 0.01}),
        "RandomDelay": (petlab.RandomDelay, {"values": [0.01, 0.02], "mode": "same"}),
        "TraceDelay": (petlab.TraceDelay, {"func": lambda s, r, k, rng: 0.0, "max_seconds": 0.01, "mode": "same"}),
        "TraceDelay.from_sequence": (petlab.TraceDelay.from_sequence, {"seconds": [0.01, 0.02], "mode": "same"}),
        "make_delay_model": (petlab.make_delay_model, {"spec": 0.01}),
        "load_config": (petlab.load_config, {"path": petlab.paths.PAPER_EXAMPLE}),
        "config_from_dict": (petlab.config_from_dict, {"raw": paper_config.to_dict(), "source": "case"}),
        "run_config": (petlab.run_config, {"cfg": paper_config.replace(horizon=0.1)}),
        "simulate": (petlab.simulate, {"system": system, "x0": X0, "sampling_period": 0.002, "horizon": 0.05,
                                       "strategy": "theorem3-state", "eta": 10.85, "sigma": 0.5, "b": 1.0,
                                       "delay_bound": 0.014, "seed": 0}),
        "get_strategy": (petlab.get_strategy, {"strategy": "theorem2"}),
    }


#: Callables of modules being rewritten: walked, expected to fail until they meet the rule.
PENDING: set = set()


def _cases():
    # the names only; the calls are built in the test (they need the fixtures)
    return [
        "Graph", "Graph.from_edges", "Graph.from_networkx", "Graph.family", "Graph.coerce", "Graph.neighbors",
        "path_graph", "ring_graph", "ring_with_chords", "AgentDynamics", "AgentDynamics.coerce",
        "MultiAgentSystem", "MultiAgentSystem.V", "c2d_zoh", "intersample_matrices", "lyapunov_value",
        "disagreement", "simulate_continuous", "lmi_design", "riccati_design", "verify_lmi", "max_alpha",
        "lmi_matrix", "feedback_gain", "FixedDelay", "RandomDelay", "TraceDelay", "TraceDelay.from_sequence",
        "make_delay_model", "load_config", "config_from_dict", "run_config", "simulate", "get_strategy",
    ]


@pytest.fixture(scope="module")
def calls(system):
    return _valid_calls(system, petlab.load_paper_example())


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=[pytest.mark.xfail(reason="module being rewritten", strict=False)] if n in PENDING else [])
    for n in _cases()
])
def test_a_wrong_type_is_a_petlab_type_error(name, calls):
    func, kwargs = calls[name]
    func(**kwargs)  # the valid call works
    failures = []
    for key in kwargs:
        bad = dict(kwargs, **{key: WRONG})
        try:
            func(**bad)
        except PetlabTypeError as exc:
            if key not in str(exc) and "must be" not in str(exc):
                failures.append(f"{key}: the message does not say what is wrong: {exc}")
        except Exception as exc:  # noqa: BLE001 - the point is which exception
            failures.append(f"{key}: {type(exc).__name__}: {exc}")
        else:
            failures.append(f"{key}: accepted {WRONG!r}")
    assert not failures, f"{name}:\n" + "\n".join(failures)


def test_the_walk_covers_every_exported_function_of_these_modules(calls):
    modules = {"petlab.graph", "petlab.system", "petlab.consensus", "petlab.design", "petlab.delays", "petlab.config"}
    exported = {n for n in petlab.__all__ if n != "__version__" and inspect.isfunction(getattr(petlab, n))
                and getattr(petlab, n).__module__ in modules}
    assert exported - {"load_paper_example"} <= set(calls)


@pytest.mark.parametrize("nodelist", [["a", "b"], ["a", "b", "c", "c"], ["a", "b", "x"]])
def test_a_nodelist_must_list_every_node_once(nodelist):
    with pytest.raises(PetlabValueError, match="nodelist must list every node of G exactly once"):
        petlab.Graph.from_networkx(nx.path_graph(["a", "b", "c"]), nodelist=nodelist)
