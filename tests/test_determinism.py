"""Issue 7: determinism and provenance of the command line's output folder.

The same config and seed give byte-identical ``events.csv``, ``states.npz`` and ``meta.json``,
even from two separate processes with different hash seeds; different seeds give different
delay sequences; ``meta.json`` records the resolved parameters, the seed, the petlab version,
the versions of numpy, scipy, cvxpy, control and matplotlib and (an output outside ``data/`` and
``figures/``, so not committed) the git commit and whether the tree had uncommitted changes.
Issue 13: committed artefacts record no commit, and no absolute path.
"""

import json
import os
import shutil
import subprocess
import sys
from importlib import metadata

import numpy as np
import pytest

import petlab
from petlab.cli import main
from petlab.io import INPUTS_ENV, provenance
from petlab.paths import DATA, FIGURES, PAPER_EXAMPLE, ROOT

FILES = ("meta.json", "events.csv", "states.npz")
ARGS = ("simulate", "--config", str(PAPER_EXAMPLE), "--horizon", "2")


def _files(out):
    return {f: (out / f).read_bytes() for f in FILES}


def _in_process(out, *extra):
    assert main([*ARGS, *extra, "--out", str(out)]) == 0
    return _files(out)


def _subprocess(out, *extra, hashseed):
    """``python -m petlab`` in a fresh interpreter: the entry point, its exit status, another hash seed."""
    env = {**os.environ, "PYTHONHASHSEED": hashseed}
    r = subprocess.run([sys.executable, "-m", "petlab", *ARGS, *extra, "--out", str(out)], capture_output=True,
                       text=True, cwd=ROOT, env=env, timeout=180)
    assert r.returncode == 0, r.stderr
    assert "theorem3-state: broadcasts" in r.stdout
    return _files(out)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("det")
    other_seed = "12345" if os.environ.get("PYTHONHASHSEED") != "12345" else "54321"
    a = _in_process(base / "a", "--seed", "4")
    b = _subprocess(base / "b", "--seed", "4", hashseed=other_seed)
    c = _in_process(base / "c", "--seed", "5")
    return a, b, c, base


@pytest.mark.slow
def test_same_config_and_seed_give_byte_identical_files_across_processes(two_runs):
    a, b, _, _ = two_runs
    for f in FILES:
        assert a[f] == b[f], f


def test_different_seeds_give_different_delay_sequences(two_runs):
    a, _, c, base = two_runs
    assert a["events.csv"] != c["events.csv"]
    delays = []
    for name in ("a", "c"):
        rows = (base / name / "events.csv").read_text().splitlines()[1:]
        delays.append([int(r.split(",")[4]) for r in rows if r.split(",")[2] != "0"])
    n = min(len(delays[0]), len(delays[1]))
    assert n > 10 and delays[0][:n] != delays[1][:n]
    assert set(delays[0]) <= {5, 6, 7} and set(delays[1]) <= {5, 6, 7}


def test_api_delay_sequences_depend_on_the_seed_only():
    cfg = petlab.load_paper_example().replace(strategy="periodic", horizon=0.2, delay_mode="per-neighbour")
    runs = {s: petlab.run_config(cfg, seed=s) for s in (0, 1, 2)}
    again = petlab.run_config(cfg, seed=0)
    np.testing.assert_array_equal(runs[0].messages["delay_steps"], again.messages["delay_steps"])
    np.testing.assert_array_equal(runs[0].x, again.x)
    seqs = [runs[s].messages["delay_steps"] for s in (0, 1, 2)]
    assert all(len(q) == len(seqs[0]) for q in seqs)  # periodic: the same messages, only their delays differ
    assert not np.array_equal(seqs[0], seqs[1]) and not np.array_equal(seqs[1], seqs[2])


def test_same_seed_with_message_loss_is_byte_identical(tmp_path):
    cfg = tmp_path / "lossy.toml"
    cfg.write_text(PAPER_EXAMPLE.read_text() + "\n[faults]\nloss_probability = 0.3\n")
    for d in ("a", "b"):
        assert main(["simulate", "--config", str(cfg), "--horizon", "2", "--out", str(tmp_path / d)]) == 0
    for f in FILES:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert json.loads((tmp_path / "a" / "meta.json").read_text())["summary"]["messages_lost"] > 0


def test_meta_json_carries_the_provenance(two_runs):
    meta = json.loads(two_runs[0]["meta.json"])
    assert meta["petlab_version"] == petlab.__version__
    assert meta["package_versions"] == {p: metadata.version(p) for p in ("numpy", "scipy", "cvxpy", "control",
                                                                         "matplotlib")}
    if shutil.which("git") and (ROOT / ".git").exists():
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True)
        assert meta["git_commit"] == head.stdout.strip() and len(meta["git_commit"]) == 40
        assert meta["git_dirty"] is bool(status.stdout.strip())
    # the resolved parameters and the seed
    assert meta["seed"] == 4 and meta["strategy"] == "theorem3-state"
    assert (meta["h"], meta["eta"], meta["sigma"], meta["b"], meta["delay_bound"]) == (0.002, 10.85, 0.5, 1.0, 0.014)
    assert meta["delays"] == {"kind": "random", "set": [0.01, 0.012, 0.014], "mode": "same"}
    assert meta["faults"] == {"loss_probability": 0.0, "blackouts": [], "allow_delay_above_bound": False}
    assert meta["config"] == "paper_example.toml" and meta["steps"] == 1000
    np.testing.assert_allclose(meta["P"], [[0.5859, -0.1575], [-0.1575, 0.4274]])
    assert {"consensus_kept", "disagreement_bound", "messages_lost"} <= set(meta["summary"])


def test_committed_artefacts_get_no_commit_and_other_outputs_do(tmp_path):
    for committed in (None, DATA / "reproduction" / "meta.json", FIGURES / "meta.json", DATA / "sweeps" / "h"):
        prov = provenance(committed)
        assert not {"git_commit", "git_dirty"} & set(prov), committed
        assert set(prov) >= {"petlab_version", "packages"}
    elsewhere = provenance(tmp_path / "meta.json")
    assert {"git_commit", "git_dirty"} <= set(elsewhere)


def test_provenance_records_the_input_hashes_the_pipeline_passes(monkeypatch):
    monkeypatch.delenv(INPUTS_ENV, raising=False)
    assert "inputs" not in provenance()
    digests = {"environment.lock": "0" * 64, "notebooks/07_reproduction_report.ipynb": "1" * 64}
    monkeypatch.setenv(INPUTS_ENV, json.dumps(digests))
    assert provenance()["inputs"] == digests


def test_meta_json_has_no_volatile_fields(two_runs):
    text = two_runs[0]["meta.json"].decode()
    for word in ("time", "date", "host", "user", str(ROOT)):
        keys = [k for k in json.loads(text) if word in k.lower()]
        assert keys == [], (word, keys)
    assert str(ROOT) not in text  # no absolute paths: the same bytes from any checkout
