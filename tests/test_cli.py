"""Issue 3: the command line and its three files (a contract other tools read)."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from petlab.cli import main
from petlab.io import EVENTS_HEADER
from petlab.paths import PAPER_EXAMPLE, ROOT
from petlab.strategies import STRATEGY_NAMES

META_KEYS = {"A", "B", "P", "F", "c", "c1", "h", "steps", "horizon", "x0", "edges", "strategy", "eta", "sigma",
             "b", "delay_bound_steps", "delay_set_steps", "seed", "petlab_version", "package_versions"}


#: dfj (Dimarogonas, Frazzoli & Johansson) is for single integrators only: the paper's example is refused
#: (tests/test_literature.py checks that refusal through the CLI).
RUNS_ON_THE_PAPER_EXAMPLE = [s for s in STRATEGY_NAMES if s != "dfj"]


@pytest.mark.parametrize("strategy", RUNS_ON_THE_PAPER_EXAMPLE)
def test_simulate_writes_the_three_files(tmp_path, strategy, capsys):
    out = tmp_path / strategy
    rc = main(["simulate", "--config", str(PAPER_EXAMPLE), "--strategy", strategy, "--horizon", "0.5",
               "--seed", "3", "--out", str(out)])
    assert rc == 0
    assert strategy in capsys.readouterr().out
    meta = json.loads((out / "meta.json").read_text())
    assert META_KEYS <= set(meta)
    assert meta["strategy"] == strategy and meta["seed"] == 3 and meta["steps"] == 250
    assert meta["edges"] == [[1, 2], [2, 3], [3, 4]]
    assert meta["delay_set_steps"] == [5, 6, 7] and meta["delay_bound_steps"] == 7
    assert set(meta["package_versions"]) == {"numpy", "scipy", "cvxpy", "control", "matplotlib"}
    np.testing.assert_allclose(meta["c1"], 2 * meta["c"])
    with (out / "events.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == EVENTS_HEADER
    body = rows[1:]
    if strategy == "continuous":
        assert body == []
    else:
        initial = [r for r in body if r[2] == "0"]
        assert len(initial) == 6 and all(r[4] == "0" and r[5] == "0" for r in initial)
        for r in body:
            assert int(r[5]) == int(r[2]) + int(r[4])
            assert float(r[3]) == pytest.approx(int(r[2]) * 0.002)
    with np.load(out / "states.npz") as z:
        assert z["t"].shape == (251,) and z["x"].shape == (251, 4, 2)
        assert z["delta"].shape == z["threshold"].shape == (251, 4)
        np.testing.assert_allclose(z["x"][0], meta["x0"])


def test_rerun_is_byte_identical_and_options_override_the_file(tmp_path):
    args = ["simulate", "--config", str(PAPER_EXAMPLE), "--horizon", "1", "--eta", "5", "--sigma", "0.3",
            "--b", "2"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    for f in ("meta.json", "events.csv", "states.npz"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    meta = json.loads((tmp_path / "a" / "meta.json").read_text())
    assert (meta["eta"], meta["sigma"], meta["b"], meta["horizon"]) == (5.0, 0.3, 2.0, 1.0)


def test_bad_input_is_one_error_line_and_status_2_in_process(tmp_path, capsys):
    assert main(["simulate", "--config", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("petlab: error: config file") and "does not exist" in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_python_m_petlab_exits_with_status_2_and_one_line_on_a_bad_input(tmp_path):
    """The real entry point (the other CLI tests call ``main`` in this process)."""
    r = subprocess.run([sys.executable, "-m", "petlab", "simulate", "--config", str(PAPER_EXAMPLE), "--eta", "-1",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == ["petlab: error: trigger.eta = -1 is out of range; allowed: trigger.eta > 0"]
