"""Issue 7: every bad input gets a clear error (type, parameter name, what is wrong, what is allowed).

One test per bad input, through the public entry points: the Python API (Graph,
AgentDynamics, MultiAgentSystem, lmi_design, verify_lmi, simulate, simulate_continuous,
config_from_dict/load_config, Config.replace, run_config) and the command line.  Papermill
parameters reach the package through the same functions (run_config / Config.replace).
Each case asserts the exception class (a PetlabValueError/PetlabTypeError, so never a bare
LinAlgError, IndexError or KeyError) and the message.
"""

import copy
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from conftest import PAPER_A, PAPER_B, PAPER_P, PAPER_X0

import petlab
from petlab.config import config_from_dict
from petlab.paths import PAPER_EXAMPLE, ROOT

VE, TE = petlab.PetlabValueError, petlab.PetlabTypeError

with open(PAPER_EXAMPLE, "rb") as _fh:
    RAW = tomllib.load(_fh)

_DEL = object()


def _graph():
    return petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4]])


def _system():
    return petlab.MultiAgentSystem(petlab.AgentDynamics(PAPER_A, PAPER_B), _graph(), P=PAPER_P, alpha=0.1)


class _BoundedSigma(petlab.Theorem2):
    """A user's rule defined for σ < 1 only (``sigma_limit``): the kernel refuses σ ≥ 1 for it, with its name."""

    name = "bounded-sigma"
    sigma_limit = 1.0


def _sim(**kw):
    args = dict(sampling_period=0.002, horizon=0.05, eta=10.85, delays=[0.010, 0.012, 0.014], delay_bound=0.014)
    args.update(kw)
    x0 = args.pop("x0", PAPER_X0)
    system = args.pop("system", None) or _system()
    return petlab.simulate(system, x0, **args)


def _toml(table, key, value):
    raw = copy.deepcopy(RAW)
    if value is _DEL:
        raw[table].pop(key)
    else:
        raw.setdefault(table, {})[key] = value
    return config_from_dict(raw, source="case.toml")


def _nan_delay(sender, receivers, step, rng):
    return np.full(len(receivers), np.nan if step > 3 else 0.002)


# (id, call, exception class, regex on the message)
API_CASES = [
    # -- agent dynamics (eq:agents) -------------------------------------------------------------
    ("A-not-square", lambda: petlab.AgentDynamics(np.ones((2, 3)), PAPER_B), VE, r"A must be square; got shape \(2, 3\)"),
    ("B-wrong-rows", lambda: petlab.AgentDynamics(PAPER_A, np.ones((3, 1))), VE,
     r"B has the wrong number of rows; expected 2 instead of 3"),
    ("A-non-finite", lambda: petlab.AgentDynamics([[np.nan, 0], [0, 1]], PAPER_B), VE,
     r"A has a non-finite entry nan at index \(0, 0\); every entry must be finite"),
    ("B-non-finite", lambda: petlab.AgentDynamics(PAPER_A, [[np.inf], [1]]), VE, r"B has a non-finite entry inf"),
    ("A-a-string", lambda: petlab.AgentDynamics("A", PAPER_B), TE, r"A must be a numeric array, not the string"),
    ("A-ragged", lambda: petlab.AgentDynamics([[1, 2], [3]], PAPER_B), TE, r"A must be a numeric array .*equal length"),
    ("AB-uncontrollable", lambda: petlab.AgentDynamics(np.eye(2), [[1], [1]]), VE,
     r"\(A, B\) is not controllable: the controllability matrix has rank 1 < n = 2"),
    # -- design (eq:LMI, Theorem 1) -------------------------------------------------------------
    ("P-wrong-shape", lambda: petlab.MultiAgentSystem((PAPER_A, PAPER_B), _graph(), P=np.eye(3)), VE,
     r"P has the wrong number of rows; expected 2 instead of 3"),
    ("P-not-symmetric", lambda: petlab.MultiAgentSystem((PAPER_A, PAPER_B), _graph(), P=[[1, 0.5], [0, 1]]), VE,
     r"P must be symmetric; entry \(0, 1\) = 0.5 but \(1, 0\) = 0"),
    ("P-not-positive-definite", lambda: petlab.MultiAgentSystem((PAPER_A, PAPER_B), _graph(), P=-PAPER_P), VE,
     r"P must be positive definite; its smallest eigenvalue is -0.68"),
    ("P-non-finite", lambda: petlab.verify_lmi([[np.nan, 0], [0, 1]], PAPER_A, PAPER_B), VE, r"P has a non-finite entry"),
    ("P-fails-LMI-for-alpha", lambda: petlab.MultiAgentSystem((PAPER_A, PAPER_B), _graph(), P=PAPER_P, alpha=0.3), VE,
     r"P does not satisfy eq:LMI for alpha = 0.3: .* is 0.038\d* \(must be < 0\); this P admits alpha < 0.2437"),
    ("P-fails-LMI-for-any-alpha", lambda: petlab.verify_lmi(np.diag([1.0, 1e-3]), PAPER_A, PAPER_B), VE,
     r"P does not satisfy eq:LMI for any alpha > 0"),
    ("alpha-not-positive", lambda: petlab.lmi_design(PAPER_A, PAPER_B, alpha=-1), VE,
     r"alpha = -1 is out of range; allowed: alpha > 0"),
    ("LMI-infeasible", lambda: petlab.lmi_design(PAPER_A, PAPER_B, alpha=100), VE,
     r"eq:LMI has no verified solution for alpha = 100.*try a smaller alpha"),
    ("c-below-1/lambda2", lambda: petlab.MultiAgentSystem((PAPER_A, PAPER_B), _graph(), P=PAPER_P, c=0.1), VE,
     r"c = 0.1 is too small; Theorem 1 needs c >= 1/lambda2 = 1.70711"),
    ("graph-not-a-Graph", lambda: petlab.MultiAgentSystem((PAPER_A, PAPER_B), [[1, 2]], P=PAPER_P), TE,
     r"graph must be a petlab.Graph or a networkx graph; got list"),
    # -- graph (Section II-A) ------------------------------------------------------------------
    ("adjacency-not-symmetric", lambda: petlab.Graph([[0, 1], [0, 0]]), VE,
     r"adjacency is not symmetric \(the graph must be undirected\): a_12 = 1 but a_21 = 0"),
    ("adjacency-not-square", lambda: petlab.Graph(np.ones((2, 3))), VE, r"adjacency must be square"),
    ("graph-disconnected", lambda: petlab.Graph.from_edges([[1, 2], [3, 4]]), VE,
     r"the graph is not connected \(2 components\): agent\(s\) \[3, 4\] cannot be reached from agent 1"),
    ("edge-self-loop", lambda: petlab.Graph.from_edges([[1, 1], [1, 2]]), VE, r"edge \[1, 1\] is a self loop"),
    ("adjacency-self-loop", lambda: petlab.Graph([[1, 1], [1, 0]]), VE, r"self loops at agent\(s\) \[1\]"),
    ("adjacency-negative-weight", lambda: petlab.Graph([[0, -1], [-1, 0]]), VE,
     r"negative weight -1 on edge \(1, 2\); weights must be >= 0"),
    ("weights-negative", lambda: petlab.Graph.from_edges([[1, 2], [2, 3]], weights=[1, -1]), VE,
     r"edge weights must be > 0"),
    ("weights-wrong-length", lambda: petlab.Graph.from_edges([[1, 2], [2, 3]], weights=[1]), VE,
     r"weights has the wrong number of rows; expected 2 instead of 1"),
    ("agent-number-zero", lambda: petlab.Graph.from_edges([[0, 1], [1, 2]]), VE,
     r"edges name agent 0, out of range; agents are numbered 1..2"),
    ("agent-number-above-N", lambda: petlab.Graph.from_edges([[1, 2], [2, 5]], agents=4), VE,
     r"edges name agent 5, out of range; agents are numbered 1..4"),
    ("edges-not-pairs", lambda: petlab.Graph.from_edges([[1, 2, 3]]), VE, r"edges must be a non-empty list of pairs"),
    ("edges-ragged", lambda: petlab.Graph.from_edges([[1, 2], [3]]), VE, r"edges must be .*pairs.*not pairs"),
    ("edges-fractional", lambda: petlab.Graph.from_edges([[1, 2.5]]), VE, r"edges must hold whole agent numbers"),
    ("edges-duplicate", lambda: petlab.Graph.from_edges([[1, 2], [2, 1]]), VE, r"the same undirected edge twice"),
    # -- simulate ------------------------------------------------------------------------------
    ("system-not-a-MultiAgentSystem", lambda: petlab.simulate("sys", PAPER_X0, sampling_period=0.002, horizon=1, eta=1),
     TE, r"system must be a petlab.MultiAgentSystem; got str"),
    ("x0-wrong-rows", lambda: _sim(x0=PAPER_X0[:3]), VE, r"x0 has the wrong number of rows; expected 4 instead of 3"),
    ("x0-wrong-columns", lambda: _sim(x0=PAPER_X0[:, :1]), VE,
     r"x0 has the wrong number of columns; expected 2 instead of 1"),
    ("x0-non-finite", lambda: _sim(x0=np.where(PAPER_X0 > 12, np.inf, PAPER_X0)), VE,
     r"x0 has a non-finite entry inf at index \(3, 0\)"),
    ("sigma-beyond-the-rule", lambda: _sim(sigma=1.0, strategy=_BoundedSigma()), VE,
     r"sigma of rule 'bounded-sigma' = 1 is out of range; allowed: sigma of rule 'bounded-sigma' > 0 and sigma of "
     r"rule 'bounded-sigma' < 1"),
    ("sigma-equal-0", lambda: _sim(sigma=0.0), VE, r"sigma = 0 is out of range; allowed: sigma > 0$"),
    ("eta-zero", lambda: _sim(eta=0), VE, r"eta = 0 is out of range; allowed: eta > 0"),
    ("eta-negative", lambda: _sim(eta=-1), VE, r"eta = -1 is out of range; allowed: eta > 0"),
    ("eta-a-string", lambda: _sim(eta="10"), TE, r"eta must be a real number; got str '10'"),
    ("eta-nan", lambda: _sim(eta=float("nan")), VE, r"eta must be a finite number; got nan"),
    ("b-zero", lambda: _sim(b=0), VE, r"b = 0 is out of range; allowed: b > 0"),
    ("h-zero", lambda: _sim(sampling_period=0), VE, r"sampling_period = 0 is out of range; allowed: sampling_period > 0"),
    ("h-negative", lambda: _sim(sampling_period=-0.002), VE, r"sampling_period = -0.002 is out of range"),
    ("d-negative", lambda: _sim(delay_bound=-0.01), VE, r"delay_bound = -0.01 is out of range; allowed: delay_bound >= 0"),
    ("delay-set-above-bound", lambda: _sim(delay_bound=0.010), VE,
     r"delays up to 0.014 s, above delay_bound = 0.01 s; .*allow_delay_above_bound"),
    ("horizon-zero", lambda: _sim(horizon=0), VE, r"horizon = 0 is out of range; allowed: horizon > 0"),
    ("horizon-negative", lambda: _sim(horizon=-5), VE, r"horizon = -5 is out of range"),
    ("strategy-unknown", lambda: _sim(strategy="theorem4"), VE,
     r"unknown strategy 'theorem4'; allowed: 'theorem2', 'theorem3', 'theorem3-state'"),
    ("seed-negative", lambda: _sim(seed=-1), VE, r"seed = -1 is out of range; allowed: seed >= 0"),
    ("seed-fractional", lambda: _sim(seed=1.5), TE, r"seed must be an integer; got float 1.5"),
    ("delay-negative", lambda: _sim(delays=[-0.01, 0.01]), VE, r"delays.set has a negative delay -0.01"),
    ("delay-model-returns-nan", lambda: _sim(delays=petlab.TraceDelay(_nan_delay), delay_bound=0.01, strategy="periodic"), VE,
     r"the delay model returned .*nan.* for agent \d at step \d+; expected \d finite delays >= 0"),
    ("delay-mode-misspelt", lambda: petlab.RandomDelay([0.01], mode="per-neighbor"), VE,
     r"unknown delays.mode 'per-neighbor'; allowed: 'same', 'per-neighbour'"),
    ("loss-probability-1", lambda: _sim(faults=petlab.Faults(loss_probability=1.0)), VE,
     r"faults.loss_probability = 1 is out of range; allowed: .*loss_probability < 1"),
    ("blackout-agent-out-of-range", lambda: _sim(faults=petlab.Faults(blackouts=((5, 0.0, 1.0),))), VE,
     r"faults.blackouts\[0\] agent = 5 is out of range"),
    ("blackout-ends-before-start", lambda: _sim(faults=petlab.Faults(blackouts=((1, 2.0, 1.0),))), VE,
     r"faults.blackouts\[0\] t_end = 1 is out of range; allowed: faults.blackouts\[0\] t_end >= 2"),
    ("faults-wrong-type", lambda: _sim(faults=0.1), TE, r"faults must be a petlab.Faults or a dict .*; got float"),
    ("faults-unknown-key", lambda: _sim(faults={"loss": 0.1}), VE,
     r"unknown key\(s\) \['loss'\] in faults; allowed keys: loss_probability, blackouts"),
    ("faults-with-continuous-baseline",
     lambda: _sim(strategy="continuous", faults=petlab.Faults(loss_probability=0.2)), VE,
     r"need a sampled strategy; the 'continuous' baseline"),
    ("continuous-x0-wrong-rows", lambda: petlab.simulate_continuous(_system(), PAPER_X0[:2], [0.0, 1.0]), VE,
     r"x0 has the wrong number of rows; expected 4 instead of 2"),
    ("continuous-t-decreasing", lambda: petlab.simulate_continuous(_system(), PAPER_X0, [1.0, 0.0]), VE,
     r"t must be non-negative and non-decreasing"),
    ("run_config-not-a-Config", lambda: petlab.run_config({"trigger": {}}), TE,
     r"cfg must be a petlab.Config .*; got dict"),
]

TOML_CASES = [
    ("toml-unknown-key", lambda: _toml("trigger", "etta", 10.85), VE,
     r"case.toml: unknown key\(s\) \['etta'\] in \[trigger\]; allowed keys: sampling_period, delay_bound, eta"),
    ("toml-unknown-table", lambda: _toml("trigers", "eta", 1.0), VE,
     r"unknown table\(s\) \['trigers'\]; allowed tables: system, graph"),
    ("toml-missing-table", lambda: config_from_dict({k: v for k, v in RAW.items() if k != "initial"}), VE,
     r"the table \[initial\] is missing"),
    ("toml-missing-key", lambda: _toml("trigger", "eta", _DEL), VE, r"\[trigger\] is missing the required key 'eta'"),
    ("toml-table-not-a-table", lambda: config_from_dict({**RAW, "run": 5}), TE, r"\[run\] must be a table; got int"),
    ("toml-eta-a-string", lambda: _toml("trigger", "eta", "10.85"), TE, r"trigger.eta must be a real number; got str"),
    ("toml-eta-not-positive", lambda: _toml("trigger", "eta", 0.0), VE, r"trigger.eta = 0 is out of range"),
    ("toml-sigma-out-of-range", lambda: _toml("trigger", "sigma", -0.5), VE,
     r"trigger.sigma = -0.5 is out of range; allowed: trigger.sigma > 0$"),
    ("toml-b-not-positive", lambda: _toml("trigger", "b", -1.0), VE, r"trigger.b = -1 is out of range"),
    ("toml-h-not-positive", lambda: _toml("trigger", "sampling_period", 0.0), VE,
     r"trigger.sampling_period = 0 is out of range"),
    ("toml-d-negative", lambda: _toml("trigger", "delay_bound", -1.0), VE, r"trigger.delay_bound = -1 is out of range"),
    ("toml-delays-above-bound", lambda: _toml("trigger", "delay_bound", 0.01), VE,
     r"the delays go up to 0.014 s, above trigger.delay_bound = 0.01 s; .*faults.allow_delay_above_bound = true"),
    ("toml-A-a-string", lambda: _toml("system", "A", "A"), TE, r"system.A must be a numeric array"),
    ("toml-A-not-square", lambda: _toml("system", "A", [[1.0, 2.0]]), VE, r"system.A must be square"),
    ("toml-B-wrong-rows", lambda: _toml("system", "B", [[1.0]]), VE,
     r"system.B has the wrong number of rows; expected 2 instead of 1"),
    ("toml-uncontrollable", lambda: _toml("system", "B", [[0.0], [0.0]]), VE, r"case.toml: \(A, B\) is not controllable"),
    ("toml-x0-wrong-rows", lambda: _toml("initial", "x0", PAPER_X0[:3].tolist()), VE,
     r"initial.x0 has the wrong number of rows; expected 4 instead of 3"),
    ("toml-P-wrong-shape", lambda: _toml("design", "P", np.eye(3).tolist()), VE,
     r"design.P has the wrong number of rows; expected 2 instead of 3"),
    ("toml-P-not-symmetric", lambda: _toml("design", "P", [[1.0, 0.5], [0.0, 1.0]]), VE, r"design.P must be symmetric"),
    ("toml-P-not-positive-definite", lambda: _toml("design", "P", (-PAPER_P).tolist()), VE,
     r"design.P must be positive definite"),
    ("toml-P-fails-LMI", lambda: _toml("design", "alpha", 0.3), VE, r"case.toml: P does not satisfy eq:LMI for alpha = 0.3"),
    ("toml-c-below-1/lambda2", lambda: _toml("design", "c", 0.1), VE,
     r"case.toml: c = 0.1 is too small; Theorem 1 needs c >= 1/lambda2"),
    ("toml-weights-wrong-length", lambda: _toml("graph", "weights", [1.0, 2.0]), VE,
     r"graph.weights has the wrong number of rows; expected 3 instead of 2"),
    ("toml-weights-a-string", lambda: _toml("graph", "weights", "1"), TE, r"graph.weights must be a numeric array"),
    ("toml-edges-a-string", lambda: _toml("graph", "edges", "1-2, 2-3"), TE, r"graph.edges must be a list of \[i, j\]"),
    ("toml-edges-bad-pair", lambda: _toml("graph", "edges", [[1, 2], [2]]), VE,
     r"graph.edges\[1\] = \[2\] is not a pair \[i, j\] of whole agent numbers"),
    ("toml-edges-empty", lambda: _toml("graph", "edges", []), VE, r"graph.edges is empty"),
    ("toml-edge-agent-out-of-range", lambda: _toml("graph", "edges", [[1, 2], [2, 3], [3, 5]]), VE,
     r"edges name agent 5, out of range; agents are numbered 1..4"),
    ("toml-graph-disconnected", lambda: _toml("graph", "edges", [[1, 2], [3, 4]]), VE, r"the graph is not connected"),
    ("toml-delays-mode-misspelt", lambda: _toml("delays", "mode", "per-neighbor"), VE,
     r"unknown delays.mode 'per-neighbor'; allowed: 'same', 'per-neighbour'"),
    ("toml-delays-set-and-fixed", lambda: _toml("delays", "fixed", 0.01), VE, r"\[delays\] takes either 'set' or 'fixed'"),
    ("toml-delays-set-empty", lambda: _toml("delays", "set", []), VE, r"delays.set is empty"),
    ("toml-delay-negative", lambda: _toml("delays", "set", [-0.01, 0.01]), VE, r"delays.set has a negative delay -0.01"),
    ("toml-strategy-unknown", lambda: _toml("run", "strategy", "theorem-3"), VE,
     r"unknown run.strategy 'theorem-3'; allowed: 'theorem2'"),
    ("toml-horizon-not-positive", lambda: _toml("run", "horizon", -1.0), VE,
     r"run.horizon = -1 is out of range; allowed: run.horizon > 0"),
    ("toml-seed-a-string", lambda: _toml("run", "seed", "0"), TE, r"run.seed must be an integer; got str"),
    ("toml-faults-unknown-key", lambda: _toml("faults", "loss_probabilty", 0.1), VE,
     r"unknown key\(s\) \['loss_probabilty'\] in \[faults\]"),
    ("toml-loss-a-string", lambda: _toml("faults", "loss_probability", "0.1"), TE,
     r"faults.loss_probability must be a real number"),
    ("toml-blackouts-not-a-list", lambda: _toml("faults", "blackouts", 5), TE,
     r"faults.blackouts must be a list of \[agent, t_start, t_end\]; got 5"),
    ("toml-blackout-not-a-triple", lambda: _toml("faults", "blackouts", [[1, 2.0]]), VE,
     r"faults.blackouts\[0\] must be \[agent, t_start, t_end\]"),
    ("toml-allow-above-bound-not-bool", lambda: _toml("faults", "allow_delay_above_bound", "yes"), TE,
     r"faults.allow_delay_above_bound must be true or false; got str 'yes'"),
    ("replace-unknown-field", lambda: petlab.load_paper_example().replace(etta=1.0), VE,
     r"unknown config field\(s\) \['etta'\]; allowed: \['A', 'B'"),
    ("replace-faults-unknown-key", lambda: petlab.load_paper_example().replace(faults={"los": 0.1}), VE,
     r"unknown key\(s\) \['los'\] in faults"),
    ("run_config-override-bad-value", lambda: petlab.run_config(petlab.load_paper_example(), eta=-1.0), VE,
     r"trigger.eta = -1 is out of range; allowed: trigger.eta > 0"),
]


@pytest.mark.parametrize("call, exc, match", [c[1:] for c in API_CASES + TOML_CASES],
                         ids=[c[0] for c in API_CASES + TOML_CASES])
def test_bad_input_raises_a_clear_error(call, exc, match):
    with pytest.raises(exc, match=match) as info:
        call()
    assert isinstance(info.value, petlab.PetlabError)


def test_case_ids_are_unique():
    ids = [c[0] for c in API_CASES + TOML_CASES]
    assert len(ids) == len(set(ids)) == 107


def test_config_file_missing(tmp_path):
    with pytest.raises(VE, match=r"config file '.*nope.toml' does not exist"):
        petlab.load_config(tmp_path / "nope.toml")


def test_config_file_is_a_folder(tmp_path):
    with pytest.raises(VE, match=r"is not a file; expected a TOML file"):
        petlab.load_config(tmp_path)


def test_config_file_does_not_parse(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[trigger]\neta = = 3\n")
    with pytest.raises(VE, match=r"config file '.*bad.toml' is not valid TOML: .*line 2"):
        petlab.load_config(bad)


def test_config_file_is_not_utf8(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'# caf\xe9\n[run]\nseed = 0\n')
    with pytest.raises(VE, match=r"is not valid TOML: 'utf-8' codec can't decode"):
        petlab.load_config(bad)


def test_config_file_with_misspelt_key_is_rejected(tmp_path):
    text = PAPER_EXAMPLE.read_text().replace("sampling_period = 0.002", "sampling_periode = 0.002")
    f = tmp_path / "typo.toml"
    f.write_text(text)
    with pytest.raises(VE, match=r"typo.toml: unknown key\(s\) \['sampling_periode'\] in \[trigger\]"):
        petlab.load_config(f)


# -- command line: one line on stderr, no traceback, exit status 2 ---------------------------------------------


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "petlab", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=120)


def _assert_one_error_line(r, pattern):
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    import re

    assert re.fullmatch(r"petlab: error: " + pattern, lines[0]), lines[0]


def test_cli_missing_config_file(tmp_path):
    r = _cli("simulate", "--config", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o"))
    _assert_one_error_line(r, r"config file '.*missing.toml' does not exist")
    assert not (tmp_path / "o").exists()


def test_cli_config_that_does_not_parse(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[system\nA = 1\n")
    r = _cli("simulate", "--config", str(bad), "--out", str(tmp_path / "o"))
    _assert_one_error_line(r, r"config file '.*bad.toml' is not valid TOML: .*")


def test_cli_unknown_key(tmp_path):
    f = tmp_path / "typo.toml"
    f.write_text(PAPER_EXAMPLE.read_text().replace("[run]\n", "[run]\nhorizn = 3.0\n"))
    r = _cli("simulate", "--config", str(f), "--out", str(tmp_path / "o"))
    _assert_one_error_line(r, r"typo.toml: unknown key\(s\) \['horizn'\] in \[run\]; "
                          r"allowed keys: horizon, seed, strategy, allow_unstable, memory_limit")


def test_cli_eta_not_positive_on_the_command_line(tmp_path):
    r = _cli("simulate", "--config", str(PAPER_EXAMPLE), "--eta", "-1", "--out", str(tmp_path / "o"))
    _assert_one_error_line(r, r"trigger.eta = -1 is out of range; allowed: trigger.eta > 0")


def test_cli_eta_not_positive_in_the_file(tmp_path):
    f = tmp_path / "eta0.toml"
    f.write_text(PAPER_EXAMPLE.read_text().replace("eta = 10.85", "eta = 0.0"))
    r = _cli("simulate", "--config", str(f), "--out", str(tmp_path / "o"))
    _assert_one_error_line(r, r"trigger.eta = 0 is out of range; allowed: trigger.eta > 0")


def test_cli_out_is_an_existing_file(tmp_path):
    f = tmp_path / "taken"
    f.write_text("keep me\n")
    r = _cli("simulate", "--config", str(PAPER_EXAMPLE), "--horizon", "0.01", "--out", str(f))
    _assert_one_error_line(r, r"cannot write the results '.*taken': File exists")
    assert f.read_text() == "keep me\n"


def test_cli_unknown_strategy_is_one_error_line(tmp_path):
    """--strategy takes names with options ("dynamic:theta=2"), so it is checked by get_strategy, not argparse."""
    r = _cli("simulate", "--config", str(PAPER_EXAMPLE), "--strategy", "nope", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("petlab: error: unknown run.strategy 'nope'; allowed: 'theorem2'")


# ------------------------------------------------------------------------------------------------
# one error type per kind of bad input: a wrong type is a PetlabTypeError, a wrong value a PetlabValueError,
# whichever entry point receives it
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [3, 2.5, ["tcp://127.0.0.1:1"], object()])
def test_a_scheduler_of_the_wrong_type_is_a_type_error(value):
    from petlab._validate import check_scheduler

    with pytest.raises(TE, match="scheduler must be a dask scheduler address 'tcp://host:port' or a distributed.Client"):
        check_scheduler(value)
    assert check_scheduler("tcp://127.0.0.1:1") == "tcp://127.0.0.1:1"  # an address is only parsed by dask


@pytest.mark.parametrize("entry", ["simulate", "simulate_batch", "certify", "lifted_loop", "simulate_continuous"])
@pytest.mark.parametrize("system", ["two agents", 3, None])
def test_a_system_of_the_wrong_type_is_the_same_type_error_everywhere(entry, system):
    call = {"simulate": lambda: petlab.simulate(system, PAPER_X0, sampling_period=0.002, horizon=0.01, eta=1.0),
            "simulate_batch": lambda: petlab.simulate_batch(system, PAPER_X0, sampling_period=0.002, horizon=0.01,
                                                            eta=1.0),
            "certify": lambda: petlab.certify(system, "theorem2", sampling_period=0.002, sigma=0.3, eta=1.0),
            "lifted_loop": lambda: petlab.certificates.lifted_loop(system, 0.002),
            "simulate_continuous": lambda: petlab.simulate_continuous(system, PAPER_X0, [0.0, 0.1])}[entry]
    with pytest.raises(TE, match=rf"^system must be a petlab.MultiAgentSystem; got {type(system).__name__}$"):
        call()


@pytest.mark.parametrize("value, error", [(3, TE), (["theorem2"], TE), ("nope", VE)])
def test_a_bad_strategy_is_the_same_error_in_the_simulator_and_the_certificate(value, error):
    two = petlab.MultiAgentSystem(petlab.AgentDynamics(PAPER_A, PAPER_B), petlab.path_graph(2), P=PAPER_P, alpha=0.1)
    with pytest.raises(error) as sim:
        petlab.simulate(two, PAPER_X0[:2], sampling_period=0.002, horizon=0.01, eta=1.0, strategy=value)
    with pytest.raises(error) as cert:
        petlab.certify(two, value, sampling_period=0.002, sigma=0.3, eta=1.0)
    assert str(sim.value) == str(cert.value)
