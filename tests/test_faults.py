"""Issue 7: faults injected on purpose (delays above the bound, lost messages, blackouts, overflow).

The theorems assume delays ``d_i <= d`` and no lost messages; these tests check that each
violation is an explicit option, that the simulator keeps running under it and reports what
happened (``SimulationResult.summary()``), and that an overflowing run stops with an error
naming the step and time.
"""

import csv
import json
import re
import subprocess
import sys

import numpy as np
import pytest

import petlab
from petlab.io import write_run
from petlab.paths import PAPER_EXAMPLE, ROOT

ABOVE = [0.010, 0.012, 0.014, 0.050]  # 0.050 s = 25 samples, above the bound p = 7


# -- delays above the bound ---------------------------------------------------------------------------------


def test_delays_above_the_bound_are_refused_unless_allowed(paper_config):
    with pytest.raises(petlab.PetlabValueError, match=r"delays go up to 0.05 s, above trigger.delay_bound = 0.014 s"):
        paper_config.replace(delay_set=ABOVE)
    with pytest.raises(petlab.PetlabValueError, match=r"produces delays up to 0.05 s, above delay_bound = 0.014 s"):
        petlab.simulate(paper_config.system(), paper_config.x0, sampling_period=0.002, horizon=0.1, eta=10.85,
                        delay_bound=0.014, delays=ABOVE)


def test_a_delay_trace_above_the_bound_stops_at_the_step_it_happens(paper_config):
    def trace(sender, receivers, step, rng):  # no declared maximum: only the drawn value can be checked
        return np.full(len(receivers), 0.05 if step >= 10 else 0.01)

    with pytest.raises(petlab.PetlabValueError, match=r"the delay model gave 0.05 s at step 1\d for agent \d, above"):
        petlab.simulate(paper_config.system(), paper_config.x0, sampling_period=0.002, horizon=0.2, eta=10.85,
                        strategy="periodic", delay_bound=0.014, delays=petlab.TraceDelay(trace))


def test_delays_above_the_bound_when_allowed_run_and_are_reported(paper_config):
    cfg = paper_config.replace(delay_set=ABOVE, faults={"allow_delay_above_bound": True}, horizon=5.0)
    res = petlab.run_config(cfg)
    m, s = res.messages, res.summary()
    late = m["delay_steps"] > 7
    assert set(np.unique(m["delay_steps"][m["event_step"] > 0])) == {5, 6, 7, 25}
    assert s["messages_above_bound"] == int(late.sum()) > 0
    np.testing.assert_array_equal(m["arrival_step"][late], m["event_step"][late] + 25)
    assert s["messages_lost"] == 0 and res.params["faults"]["allow_delay_above_bound"] is True
    assert isinstance(s["consensus_kept"], bool) and np.isfinite(s["final_disagreement"])


# -- lost messages --------------------------------------------------------------------------------------------


def _lossy(paper_config, seed, q=0.3, horizon=5.0):
    return petlab.run_config(paper_config, faults={"loss_probability": q}, seed=seed, horizon=horizon,
                             record_models=True)


def test_message_loss_is_seeded_and_reproducible(paper_config):
    a, b, c = _lossy(paper_config, 0), _lossy(paper_config, 0), _lossy(paper_config, 1)
    for k in a.messages:
        np.testing.assert_array_equal(a.messages[k], b.messages[k])
    np.testing.assert_array_equal(a.x, b.x)
    lost_a = a.messages["arrival_step"] < 0
    lost_c = c.messages["arrival_step"] < 0
    assert lost_a.shape != lost_c.shape or np.any(lost_a != lost_c)
    assert not np.any(lost_a[a.messages["event_step"] == 0])  # the initial exchange is never lost
    sent = int(np.sum(a.messages["event_step"] > 0))
    q_hat = lost_a.sum() / sent
    assert abs(q_hat - 0.3) < 4 * np.sqrt(0.3 * 0.7 / sent), (q_hat, sent)
    assert a.summary()["messages_lost"] == int(lost_a.sum())


def test_a_lost_message_never_updates_the_receivers_model(paper_config):
    res = _lossy(paper_config, 0)
    m = res.messages
    snd, rcv = res.neighbor_links
    G = petlab.c2d_zoh(res.system.A, res.system.B, res.h)[0]
    checked = 0
    for s_, r_, e_, p_, a_ in zip(m["sender"], m["receiver"], m["event_step"], m["delay_steps"], m["arrival_step"]):
        if a_ >= 0:
            continue
        due = e_ + p_
        if due > res.steps:
            continue
        # another message on the same link arriving at the same step would legitimately reset the model
        same = (m["sender"] == s_) & (m["receiver"] == r_) & (m["arrival_step"] == due)
        if same.any():
            continue
        link = int(np.flatnonzero((snd == s_ - 1) & (rcv == r_ - 1))[0])
        would_be = np.linalg.matrix_power(G, int(p_)) @ res.x[e_, s_ - 1]
        assert not np.allclose(res.y_neighbors[due, link], would_be, rtol=1e-12, atol=1e-12)
        checked += 1
    assert checked > 5


def test_lost_messages_have_an_empty_arrival_in_events_csv(paper_config, tmp_path):
    res = _lossy(paper_config, 0)
    write_run(res, tmp_path)
    with (tmp_path / "events.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    empty = [r for r in rows if r["arrival_step"] == ""]
    assert len(empty) == res.summary()["messages_lost"] > 0
    assert all(r["event_step"] != "0" for r in empty)


# -- a sender that stops broadcasting -------------------------------------------------------------------------


def test_blackout_silences_one_agent_and_is_reported(paper_config):
    res = petlab.run_config(paper_config, faults={"blackouts": [[4, 2.0, 8.0]]}, horizon=10.0)
    mu0, mu1 = 1000, 4000  # 2 s and 8 s at h = 0.002
    assert not res.triggered[mu0:mu1, 3].any()
    assert not res.suppressed[:mu0, 3].any() and not res.suppressed[mu1:, 3].any()
    assert res.suppressed[mu0:mu1, 3].sum() == res.summary()["triggers_suppressed"] > 0
    assert res.triggered[mu1:mu1 + 5, 3].any()  # the trigger still holds when the blackout ends: it speaks at once
    assert res.triggered[mu0:mu1, :3].any()  # the others keep going
    sent_by_4 = res.messages["event_step"][res.messages["sender"] == 4]
    assert not np.any((sent_by_4 >= mu0) & (sent_by_4 < mu1))


def test_blackout_at_time_zero_keeps_the_initial_exchange(paper_config):
    res = petlab.run_config(paper_config, faults={"blackouts": [[2, 0.0, 1.0]]}, horizon=1.5)
    assert res.triggered[0].all()
    assert not res.triggered[1:500, 1].any()


# -- consensus kept or lost -------------------------------------------------------------------------------------


def test_disagreement_bound_is_eq_disagreement_on_the_paper_example(paper_config):
    res = petlab.run_config(paper_config, horizon=0.1)
    s = res.system
    expected = np.sqrt(4 * 10.85 / (s.beta * np.linalg.eigvalsh(s.P)[0]))
    assert res.disagreement_bound() == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(56.54, abs=0.01)  # beta = 0.04110, lambda_min(P) = 0.3303


def test_heavy_message_loss_loses_consensus_on_the_paper_example(paper_config):
    ok = petlab.run_config(paper_config).summary()
    bad = petlab.run_config(paper_config, faults={"loss_probability": 0.9}).summary()
    assert ok["consensus_kept"] is True and ok["final_disagreement"] < 3
    assert bad["consensus_kept"] is False
    assert bad["final_disagreement"] > bad["disagreement_bound"] > ok["final_disagreement"]


# -- overflow -----------------------------------------------------------------------------------------------------

UNSTABLE = """
[system]
A = [[20.0, 1.0], [0.0, 20.0]]
B = [[0.0], [1.0]]
[graph]
edges = [[1, 2], [2, 3], [3, 4]]
[trigger]
sampling_period = 0.01
eta = 10.85
[initial]
x0 = [[-5.5, -6.1], [-1.6, -1.5], [5.9, 2.5], [12.35, 15.1]]
[run]
horizon = 60.0
strategy = "theorem2"
"""


def test_an_overflowing_run_stops_with_an_error_naming_step_and_time(tmp_path):
    f = tmp_path / "unstable.toml"
    f.write_text(UNSTABLE)
    cfg = petlab.load_config(f)
    # the sampled loop itself diverges at this h (issue 14): refused before simulating, unless allowed
    with pytest.raises(petlab.PetlabValueError, match=r"sampling_period = 0.01 is too large for this design"):
        petlab.run_config(cfg)
    with pytest.raises(petlab.NonFiniteStateError, match=r"overflowed at step (\d+) \(t = ([\d.]+) s\)") as info:
        petlab.run_config(cfg, allow_unstable=True)
    assert isinstance(info.value, FloatingPointError) and isinstance(info.value, petlab.PetlabError)
    step, t = re.search(r"step (\d+) \(t = ([\d.]+) s\)", str(info.value)).groups()
    assert float(t) == pytest.approx(int(step) * 0.01) and 0 < int(step) < 6000


def test_an_overflowing_run_on_the_command_line_is_one_error_line(tmp_path):
    f = tmp_path / "unstable.toml"
    f.write_text(UNSTABLE)
    r = subprocess.run([sys.executable, "-m", "petlab", "simulate", "--config", str(f), "--allow-unstable",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("petlab: error: the trigger quantities") and "step" in lines[0]
    assert not (tmp_path / "o" / "meta.json").exists()


# -- the [faults] table through run_config and the CLI ----------------------------------------------------------


def _faulty_toml(tmp_path):
    text = PAPER_EXAMPLE.read_text().replace("horizon = 20.0", "horizon = 3.0")
    text += ("\n[faults]\nloss_probability = 0.25\nblackouts = [[4, 0.5, 1.5]]\n"
             "allow_delay_above_bound = true\n")
    text = text.replace("set = [0.010, 0.012, 0.014]", "set = [0.010, 0.012, 0.014, 0.050]")
    f = tmp_path / "faulty.toml"
    f.write_text(text)
    return f


def test_faults_table_through_run_config(tmp_path):
    cfg = petlab.load_config(_faulty_toml(tmp_path))
    assert cfg.faults == petlab.Faults(0.25, ((4, 0.5, 1.5),), True)
    s = petlab.run_config(cfg).summary()
    assert s["messages_lost"] > 0 and s["messages_above_bound"] > 0 and s["triggers_suppressed"] > 0
    assert cfg.replace(seed=5).faults == cfg.faults  # replace keeps the faults


def test_faults_table_through_the_cli(tmp_path):
    from petlab.cli import main

    out = tmp_path / "o"
    assert main(["simulate", "--config", str(_faulty_toml(tmp_path)), "--out", str(out)]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["faults"] == {"loss_probability": 0.25, "blackouts": [[4, 0.5, 1.5]], "allow_delay_above_bound": True}
    assert meta["summary"]["messages_lost"] > 0
    with (out / "events.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert sum(r["arrival_step"] == "" for r in rows) == meta["summary"]["messages_lost"]
    assert not any(r["sender"] == "4" and 250 <= int(r["event_step"]) < 750 for r in rows)
