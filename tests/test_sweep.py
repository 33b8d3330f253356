"""petlab.sweep: grid files, expansion, one run's row, local processes vs dask, resume, CLI."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import petlab
from petlab import sweep
from petlab._validate import PetlabTypeError, PetlabValueError
from petlab.paths import PAPER_EXAMPLE, ROOT

DETERMINISTIC = [c for c in sweep.TABLE_COLUMNS if c != "wall_s"]


def small_grid(**grid) -> dict:
    return {
        "base": {"config": str(PAPER_EXAMPLE), "run": {"horizon": 1.0}},
        "grid": grid or {"eta": [2.0, 10.85], "delay_bound": [0.006, 0.014], "seed": [0, 1]},
    }


def write_grid(tmp_path: Path, raw_text: str) -> Path:
    p = tmp_path / "grid.toml"
    p.write_text(raw_text)
    return p


# -- grid files ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "raw, exc, match",
    [
        ({"grid": {"eta": [1.0]}}, PetlabValueError, r"\[base\] is missing"),
        ({**small_grid(), "grids": {}}, PetlabValueError, r"unknown table\(s\) \['grids'\]"),
        ({**small_grid(), "grid": {"etta": [1.0]}}, PetlabValueError, r"unknown key\(s\) \['etta'\] in \[grid\]"),
        ({**small_grid(), "sweep": {"delay": "scale"}}, PetlabValueError, r"unknown key\(s\) \['delay'\] in \[sweep\]"),
        ({"base": {"config": str(PAPER_EXAMPLE), "runs": {}}}, PetlabValueError, r"unknown key\(s\) \['runs'\] in \[base\]"),
        ({"base": {"config": str(PAPER_EXAMPLE), "run": {"horizn": 1.0}}}, PetlabValueError, r"horizn"),
        ({**small_grid(), "grid": {"sigma": [0.5, 1.5]}}, PetlabValueError, r"grid.sigma\[1\] = 1.5 is out of range"),
        ({**small_grid(), "grid": {"eta": 2.0}}, PetlabTypeError, r"\[grid\] eta must be a non-empty list"),
        ({**small_grid(), "grid": {"eta": [2.0, 2.0]}}, PetlabValueError, r"repeated values"),
        ({**small_grid(), "grid": {"graph": ["star"]}}, PetlabValueError, r"unknown grid.graph\[0\] 'star'"),
        ({**small_grid(), "grid": {"strategy": ["theorem9"]}}, PetlabValueError, r"unknown grid.strategy\[0\]"),
        ({"base": {"config": "no/such/file.toml"}}, PetlabValueError, r"does not exist"),
        ({"base": {"config": 3}}, PetlabTypeError, r"\[base\] config must be a path string"),
    ],
)
def test_bad_grid_is_a_clear_error(raw, exc, match):
    with pytest.raises(exc, match=match):
        sweep.grid_from_dict(raw)


@pytest.mark.parametrize(
    "raw, match",
    [
        ({**small_grid(), "grid": {"agents": [6, 4]}}, r"agents = 6 differs from the base graph"),
        ({**small_grid(), "grid": {"graph": ["ring"], "agents": [2, 4]}}, r"N = 2 is out of range"),
        ({**small_grid(), "grid": {"delay_bound": [0.0, 0.014]}}, r"needs delay_bound > 0"),
        ({**small_grid(), "sweep": {"delays": "keep"}, "grid": {"delay_bound": [0.01, 0.014]}},
         r"above trigger.delay_bound"),
        ({**small_grid(), "grid": {"delay_set": [[0.002, 0.02], [0.002, 0.014]], "delay_bound": [0.014]}},
         r"above trigger.delay_bound"),
    ],
)
def test_a_refused_point_is_a_failed_row_and_the_sweep_goes_on(tmp_path, raw, match):
    """A grid point whose configuration is refused becomes a row with the error; the others run."""
    grid = sweep.grid_from_dict(raw)
    res = sweep.run_sweep(grid, tmp_path, workers=1)
    t = res.table
    assert len(t) == 2
    assert re.search(match, t.loc[0, "status"]) and t.loc[1, "status"] == "ok"
    assert np.isnan(t.loc[0, "broadcasts_total"]) and t.loc[1, "broadcasts_total"] > 0


def test_bad_grid_files(tmp_path):
    with pytest.raises(PetlabValueError, match="does not exist"):
        sweep.load_grid(tmp_path / "missing.toml")
    with pytest.raises(PetlabValueError, match="is not valid TOML"):
        sweep.load_grid(write_grid(tmp_path, "[grid\neta = [1"))


def test_grid_file_relative_base_and_inline_override(tmp_path):
    (tmp_path / "cfg.toml").write_text(PAPER_EXAMPLE.read_text())
    g = sweep.load_grid(write_grid(tmp_path, 'grid = {eta = [3.0]}\n[base]\nconfig = "cfg.toml"\n'
                                             "[base.run]\nhorizon = 2.5\n[base.trigger]\nsigma = 0.25\n"))
    (spec,) = g.runs()
    assert spec["config"]["run"]["horizon"] == 2.5
    assert spec["config"]["trigger"]["sigma"] == 0.25
    assert spec["config"]["trigger"]["eta"] == 3.0
    assert spec["config"]["trigger"]["sampling_period"] == 0.002  # from the file


def test_expansion_order_and_keys_are_deterministic():
    raw = small_grid(seed=[1, 0], eta=[10.85, 2.0])  # file order must not matter
    g = sweep.grid_from_dict(raw)
    specs = g.runs()
    assert [(s["config"]["trigger"]["eta"], s["config"]["run"]["seed"]) for s in specs] == [
        (10.85, 1), (10.85, 0), (2.0, 1), (2.0, 0)]  # GRID_KEYS order: eta before seed, values as given
    assert [s["run"] for s in specs] == [0, 1, 2, 3]
    again = sweep.grid_from_dict(json.loads(json.dumps(raw))).runs()
    assert [s["key"] for s in specs] == [s["key"] for s in again]
    assert len({s["key"] for s in specs}) == 4
    assert all(len(s["key"]) == 16 for s in specs)


def test_delay_set_scaled_with_the_bound_or_kept():
    scaled = sweep.grid_from_dict(small_grid(delay_bound=[0.007, 0.028])).runs()
    assert scaled[0]["config"]["delays"]["set"] == [0.005, 0.006, 0.007]
    assert scaled[1]["config"]["delays"]["set"] == [0.02, 0.024, 0.028]
    assert [s["config"]["trigger"]["delay_bound"] for s in scaled] == [0.007, 0.028]
    kept = sweep.grid_from_dict({**small_grid(delay_bound=[0.014, 0.02]), "sweep": {"delays": "keep"}}).runs()
    assert all(s["config"]["delays"]["set"] == [0.010, 0.012, 0.014] for s in kept)
    given = sweep.grid_from_dict(small_grid(delay_set=[[0.002], [0.004, 0.006]])).runs()
    assert [s["config"]["trigger"]["delay_bound"] for s in given] == [0.002, 0.006]
    assert [s["config"]["delays"]["set"] for s in given] == [[0.002], [0.004, 0.006]]


def test_graph_families_and_drawn_initial_states():
    g = sweep.grid_from_dict(small_grid(graph=["path", "ring", "ring_with_chords"], agents=[4, 8], seed=[0, 1]))
    specs = g.runs()
    by = {(s["labels"]["graph"], s["config"]["graph"]["agents"], s["config"]["run"]["seed"]): s for s in specs}
    assert len(by["path", 8, 0]["config"]["graph"]["edges"]) == 7
    assert len(by["ring", 8, 0]["config"]["graph"]["edges"]) == 8
    assert len(by["ring_with_chords", 8, 0]["config"]["graph"]["edges"]) == 16  # mean degree 4
    # N = 4 keeps the paper's x0; N = 8 draws it from (seed, N), inside the base range
    assert by["path", 4, 1]["config"]["initial"]["x0"] == petlab.load_paper_example().x0.tolist()
    assert by["path", 4, 1]["labels"]["x0"] == "base" and by["path", 8, 1]["labels"]["x0"] == "drawn"
    x8 = np.array(by["ring", 8, 1]["config"]["initial"]["x0"])
    assert x8.shape == (8, 2) and x8.min() >= -6.1 and x8.max() <= 15.1
    assert by["path", 8, 1]["config"]["initial"]["x0"] == by["ring", 8, 1]["config"]["initial"]["x0"]
    assert by["path", 8, 0]["config"]["initial"]["x0"] != by["path", 8, 1]["config"]["initial"]["x0"]


# -- one run ------------------------------------------------------------------------------------
def test_row_of_the_paper_example_matches_the_simulator():
    g = sweep.grid_from_dict({"base": {"config": str(PAPER_EXAMPLE)}})
    (spec,) = g.runs()
    row = sweep.run_one(spec)
    assert list(row) == list(sweep.TABLE_COLUMNS)
    # theorem3-state, 20 s, seed 0 (see the brief): broadcasts [16, 8, 10, 26]
    assert row["status"] == "ok"
    assert row["broadcasts_total"] == 60 and row["broadcasts_max"] == 26 and row["broadcasts_mean"] == 15.0
    assert row["min_inter_event_time"] == pytest.approx(0.08, abs=1e-12)
    assert row["min_inter_event_above_d"] is True
    assert row["final_disagreement"] == pytest.approx(2.06, abs=0.005)
    assert row["V0"] == pytest.approx(109.28, abs=0.01)
    assert row["beta"] == pytest.approx(0.04110, abs=1e-5)
    assert row["V_M"] == pytest.approx(1055.9, abs=0.1)
    assert row["upsilon"] == pytest.approx(0.02570, abs=1e-5)
    system = petlab.load_paper_example().system()
    lam_min_P = np.linalg.eigvalsh(system.P)[0]
    assert row["disagreement_bound"] == pytest.approx(np.sqrt(4 * 10.85 / (system.beta * lam_min_P)), rel=1e-12)
    assert row["final_within_bound"] is True
    assert row["upsilon_condition"] is True and row["be_upsilon_max"] == pytest.approx(4.90 * 0.02570, rel=2e-3)
    # eq:etadel / eq:eta at eta = 10.85: the right-hand sides are far above eta, and grow faster than
    # eta (slope >> 1), so no eta satisfies them on the example
    assert row["etadel_rhs"] > 1e5 and row["etadel_holds"] is False and row["etadel_slope"] > 1e3
    assert row["eta_rhs"] > 1e5 and row["eta_holds"] is False


def _etadel_rhs_from_theorem3_constants(system, k3):
    """eq:etadel written out a second time, from theorem3_constants (an independent cross-check)."""
    c1, b, be = system.c1, k3.b, np.asarray(k3.b_e)
    ups, ups_h = k3.Upsilon.value, k3.Upsilon_h.value
    t1 = (c1 * (1 + b) ** 2 * np.linalg.eigvalsh(system.PBBP)[-1] * system.graph.lambda_max ** 2
          / system.lambda_min_nonzero_Lhat * k3.V_M * (1 / (1 - be * ups) + 1 / (1 - be * ups_h)) ** 2)
    t2 = c1 * (1 + 1 / b) * (np.linalg.norm(k3.Gp, 2) + 1) ** 2 * ups ** 2 * k3.zbar ** 2
    t3 = (c1 * (1 + b) * (1 + 1 / b) * (np.linalg.norm(k3.GmIGp1, 2) * ups + k3.norm_GmI * ups_h + k3.norm_E) ** 2
          * k3.zbar ** 2)
    return t1 + t2 + t3


@pytest.mark.parametrize("d, eta", [(0.004, 2.0), (0.014, 10.85), (0.02, 50.0)])
def test_etadel_column_agrees_with_a_second_derivation(d, eta):
    raw = small_grid(delay_bound=[d], eta=[eta])
    (spec,) = sweep.grid_from_dict(raw).runs()
    row = sweep.run_one(spec)
    cfg = petlab.load_paper_example()
    system = cfg.system()
    k3 = petlab.bounds.theorem3_constants(system, cfg.x0, 0.002, d, 1.0, eta)
    assert row["etadel_rhs"] == pytest.approx(np.max(_etadel_rhs_from_theorem3_constants(system, k3)), rel=1e-12)
    assert row["upsilon"] == pytest.approx(k3.Upsilon.value, rel=1e-12)
    assert row["be_upsilon_max"] == pytest.approx(np.max(k3.b_e) * k3.Upsilon.value, rel=1e-12)
    # once N eta / beta > V(0) the RHS is linear in eta: RHS / eta is the slope
    assert row["etadel_rhs"] / eta == pytest.approx(row["etadel_slope"], rel=1e-12)


def test_a_failing_run_becomes_a_row_with_its_error(monkeypatch, tmp_path):
    """A batch that raises is run again run by run; only the failing run gets a failed row."""
    def boom(system, x0, **kw):
        if 2.0 in kw["eta"]:
            raise petlab.NonFiniteStateError("the state became non-finite at step 7")
        return real(system, x0, **kw)

    real = sweep.simulate_batch
    monkeypatch.setattr(sweep, "simulate_batch", boom)
    res = sweep.run_sweep(sweep.grid_from_dict(small_grid(eta=[2.0, 10.85])), tmp_path, workers=1)
    t = res.table
    assert t["status"].tolist() == ["the state became non-finite at step 7", "ok"]
    assert np.isnan(t.loc[0, "final_disagreement"]) and t.loc[1, "final_disagreement"] > 0


def test_second_sweep_on_the_same_folder_is_refused(tmp_path):
    grid = sweep.grid_from_dict(small_grid(eta=[2.0, 10.85]))
    (tmp_path / "runs").mkdir(parents=True)
    with sweep._FolderLock(tmp_path):
        with pytest.raises(PetlabValueError, match=r"another sweep is running in .* \(it holds sweep.lock\)"):
            sweep.run_sweep(grid, tmp_path, workers=1)
    assert len(sweep.run_sweep(grid, tmp_path, workers=1).table) == 2  # the lock is released with its holder


_REAL_RUN_BATCH = sweep.run_batch


def _dies_at_d_0008(batch):
    """A worker that dies (as if killed) on the batches with delay_bound = 0.008 (module level: picklable)."""

    if batch[0]["config"]["trigger"]["delay_bound"] == 0.008:
        os._exit(9)
    return _REAL_RUN_BATCH(batch)


def test_a_killed_worker_is_one_error_and_the_sweep_resumes(tmp_path, monkeypatch):
    """A worker process that dies gives one PetlabValueError; running the sweep again completes it."""
    grid = sweep.grid_from_dict(small_grid(delay_bound=[0.004, 0.008, 0.014], seed=[0, 1]))
    monkeypatch.setattr(sweep, "run_batch", _dies_at_d_0008)
    with pytest.raises(PetlabValueError, match="a sweep worker process died"):
        sweep.run_sweep(grid, tmp_path, workers=2)
    monkeypatch.setattr(sweep, "run_batch", _REAL_RUN_BATCH)
    again = sweep.run_sweep(grid, tmp_path, workers=1)
    assert again.n_computed >= 2 and len(again.table) == 6
    fresh = sweep.run_sweep(grid, tmp_path / "fresh", workers=1)
    assert_same_results(again.table, fresh.table)


# -- executors: in-process, local processes, dask ------------------------------------------------
@pytest.fixture(scope="module")
def reference_sweep(tmp_path_factory):
    """~20 runs in this process: the reference for the other executors."""
    raw = small_grid(eta=[2.0, 10.85], delay_bound=[0.004, 0.014], seed=[0, 1, 2, 3, 4])
    grid = sweep.grid_from_dict(raw)
    out = tmp_path_factory.mktemp("sweep_ref")
    return grid, sweep.run_sweep(grid, out, workers=1)


def assert_same_results(a: pd.DataFrame, b: pd.DataFrame):
    pd.testing.assert_frame_equal(a[DETERMINISTIC], b[DETERMINISTIC], check_exact=True)


def test_reference_sweep_table_and_meta(reference_sweep):
    grid, res = reference_sweep
    assert res.n_runs == 20 and res.n_computed == 20 and res.n_reused == 0
    t = sweep.read_table(res.out_dir)
    assert list(t.columns) == list(sweep.TABLE_COLUMNS) and len(t) == 20
    assert t["run"].tolist() == list(range(20))
    assert (t["status"] == "ok").all()
    # the CSV holds the results at the precision policy's 6 significant digits (petlab.precision), the rest exactly
    floats = [c for c in DETERMINISTIC if res.table[c].dtype.kind == "f"]
    np.testing.assert_allclose(t[floats].to_numpy(float), res.table[floats].to_numpy(float), rtol=5e-6, atol=0)
    pd.testing.assert_frame_equal(t[[c for c in DETERMINISTIC if c not in floats]],
                                  res.table[[c for c in DETERMINISTIC if c not in floats]], check_exact=True)
    assert sorted(p.stem for p in (res.out_dir / "runs").glob("*.json")) == sorted(t["key"])
    meta = json.loads((res.out_dir / "meta.json").read_text())
    assert meta["runs"] == 20 and meta["seeds"] == [0, 1, 2, 3, 4]
    assert meta["axes"]["eta"] == [2.0, 10.85] and meta["keys"] == t["key"].tolist()
    assert set(meta["provenance"]["packages"]) >= {"numpy", "scipy", "cvxpy", "control", "matplotlib"}
    assert meta["provenance"]["petlab_version"] == petlab.__version__
    assert meta["base"]["trigger"]["eta"] == 10.85
    # more eta, fewer broadcasts (every seed and bound): the Remark after Theorem 2
    piv = t.pivot_table(index=["delay_bound", "seed"], columns="eta", values="broadcasts_total")
    assert (piv[10.85] < piv[2.0]).all()


def test_local_processes_equal_in_process(reference_sweep, tmp_path):
    _, ref = reference_sweep
    # a 6-run sub-grid of the reference (same points, hence the same keys), to keep CI quick
    sub = sweep.grid_from_dict(small_grid(eta=[2.0, 10.85], delay_bound=[0.004], seed=[0, 1, 2]))
    res = sweep.run_sweep(sub, tmp_path, workers=2)
    assert res.executor == "local processes (2)" and res.n_computed == 6
    expected = ref.table.set_index("key").loc[res.table["key"]].reset_index()
    cols = [c for c in DETERMINISTIC if c != "run"]
    pd.testing.assert_frame_equal(res.table[cols], expected[cols], check_exact=True)
    assert res.table["run"].tolist() == list(range(6))
    assert not res.table["wall_s"].equals(expected["wall_s"])  # the one non-deterministic column


def test_dask_local_cluster_equals_local(reference_sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    grid, ref = reference_sweep
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            by_client = sweep.run_sweep(grid, tmp_path / "client", scheduler=client)
        # an address, with no default client in this process (as from the command line)
        sub = sweep.grid_from_dict(small_grid(eta=[2.0], delay_bound=[0.014], seed=[0, 1, 2]))
        by_address = sweep.run_sweep(sub, tmp_path / "address", scheduler=cluster.scheduler_address)
    assert by_client.executor.startswith("dask ") and by_client.n_computed == 20
    assert_same_results(by_client.table, ref.table)
    expected = ref.table.set_index("key").loc[by_address.table["key"]].reset_index()
    cols = [c for c in DETERMINISTIC if c != "run"]
    pd.testing.assert_frame_equal(by_address.table[cols], expected[cols], check_exact=True)


def test_bad_scheduler_and_workers(reference_sweep, tmp_path):
    grid, _ = reference_sweep
    with pytest.raises(PetlabTypeError, match="scheduler must be a dask scheduler address"):
        sweep.run_sweep(grid, tmp_path, scheduler=3)
    with pytest.raises(PetlabValueError, match="workers = 0 is out of range"):
        sweep.run_sweep(grid, tmp_path, workers=0)


# -- resume -------------------------------------------------------------------------------------
class Interrupt(Exception):
    pass


def test_interrupted_sweep_resumes_with_only_the_missing_runs(reference_sweep, tmp_path):
    _, ref = reference_sweep
    grid = sweep.grid_from_dict(small_grid(eta=[2.0, 10.85], delay_bound=[0.004, 0.014], seed=[0, 1]))  # 8 runs
    seen = []

    def stop_after_3(row):
        seen.append(row["key"])
        if len(seen) == 3:
            raise Interrupt

    with pytest.raises(Interrupt):
        sweep.run_sweep(grid, tmp_path, workers=1, on_result=stop_after_3)
    files = sorted(p.stem for p in (tmp_path / "runs").glob("*.json"))
    assert files == sorted(seen) and len(files) == 3
    assert not (tmp_path / "sweep.csv").exists()  # no table that looks complete

    redone = []
    res = sweep.run_sweep(grid, tmp_path, workers=1, on_result=lambda row: redone.append(row["key"]))
    assert res.n_reused == 3 and res.n_computed == 5
    assert set(redone).isdisjoint(seen) and len(set(redone)) == 5
    expected = ref.table.set_index("key").loc[res.table["key"]].reset_index()
    cols = [c for c in DETERMINISTIC if c != "run"]
    pd.testing.assert_frame_equal(res.table[cols], expected[cols], check_exact=True)
    assert sweep.read_table(tmp_path)["key"].tolist() == [s["key"] for s in grid.runs()]
    # the reused rows are the stored ones, wall time included
    stored = {k: json.loads((tmp_path / "runs" / f"{k}.json").read_text())["row"]["wall_s"] for k in seen}
    assert all(res.table.set_index("key").loc[k, "wall_s"] == w for k, w in stored.items())
    # a third start has nothing to do; no_resume redoes everything
    assert sweep.run_sweep(grid, tmp_path, workers=1).n_computed == 0
    assert sweep.run_sweep(sweep.grid_from_dict(small_grid(eta=[2.0])), tmp_path, workers=1,
                           resume=False).n_computed == 1


def test_a_stale_or_foreign_run_file_is_run_again(tmp_path):
    grid = sweep.grid_from_dict(small_grid(eta=[2.0]))
    (spec,) = grid.runs()
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / f"{spec['key']}.json").write_text('{"key": "%s", "row": {"trunc' % spec["key"])
    res = sweep.run_sweep(grid, tmp_path, workers=1)
    assert res.n_reused == 0 and res.n_computed == 1
    assert json.loads((tmp_path / "runs" / f"{spec['key']}.json").read_text())["key"] == spec["key"]


def test_killed_cli_sweep_leaves_complete_files_and_resumes(tmp_path):
    # six batches (one per delay bound) of long runs, so that the kill lands while batches remain
    grid_file = write_grid(tmp_path, f'[base]\nconfig = "{PAPER_EXAMPLE}"\n[base.run]\nhorizon = 100.0\n'
                                     "[grid]\ndelay_bound = [0.004, 0.006, 0.008, 0.010, 0.012, 0.014]\n"
                                     "seed = [0, 1]\n")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "petlab", "sweep", "--grid", str(grid_file), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    # synchronised on events, not on a clock: wait for the second result file (or the process's end), freeze the
    # process at once (SIGSTOP) so nothing more is written while we look, then kill it
    running_when_stopped = False
    try:
        hang_guard = time.monotonic() + 900  # only against a hung sweep; the assertions below do not depend on it
        while proc.poll() is None and len(list((out / "runs").glob("*.json"))) < 2:
            assert time.monotonic() < hang_guard, "the sweep wrote no second result file in 900 s"
            time.sleep(0.005)
        if proc.poll() is None:
            proc.send_signal(signal.SIGSTOP)
            running_when_stopped = proc.poll() is None
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    done = list((out / "runs").glob("*.json"))
    assert running_when_stopped, "the sweep finished before the second result file was seen"
    assert 2 <= len(done) < 12, "the sweep was not interrupted in the middle"
    for p in done:  # every result file is complete JSON (atomic rename)
        assert json.loads(p.read_text())["row"]["status"] == "ok"
    assert not (out / "sweep.csv").exists()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"12 runs ({len(done)} reused, {12 - len(done)} computed" in r.stdout
    assert len(sweep.read_table(out)) == 12


# -- command line -------------------------------------------------------------------------------
def test_cli_sweep_in_process(tmp_path, capsys):
    from petlab.cli import main

    grid_file = write_grid(tmp_path, f'[base]\nconfig = "{PAPER_EXAMPLE}"\n[base.run]\nhorizon = 0.5\n'
                                     "[grid]\nseed = [0, 1]\n")
    assert main(["sweep", "--grid", str(grid_file), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    assert "sweep: 2 runs (0 reused, 2 computed; in-process)" in capsys.readouterr().out
    assert main(["sweep", "--grid", str(grid_file), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    assert "sweep: 2 runs (2 reused, 0 computed" in capsys.readouterr().out


@pytest.mark.parametrize(
    "text, match",
    [
        ("[base]\nconfig = 'nope.toml'\n", "does not exist"),
        (f"[base]\nconfig = '{PAPER_EXAMPLE}'\n[grid]\nh = [0.001]\n", r"unknown key\(s\) \['h'\] in \[grid\]"),
        (f"[base]\nconfig = '{PAPER_EXAMPLE}'\n[grid]\neta = [-1.0]\n", r"grid.eta\[0\] = -1 is out of range"),
    ],
)
def test_cli_bad_grid_is_one_error_line(tmp_path, capsys, text, match):
    from petlab.cli import main

    grid_file = write_grid(tmp_path, text)
    assert main(["sweep", "--grid", str(grid_file), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("petlab: error: ") and err.count("\n") == 1
    assert __import__("re").search(match, err)
    assert not (tmp_path / "o").exists()  # nothing was done


def test_example_grid_file_has_200_runs():
    g = sweep.load_grid(ROOT / "data" / "sweep_example.toml")
    assert len(g) == 200  # load_grid has resolved and validated every run
    assert isinstance(g.base, petlab.Config) and g.base.horizon == 5.0


def test_batched_runs_equal_runs_one_by_one():
    """Runs sharing a system are one simulate_batch call; each row equals that run alone."""
    g = sweep.grid_from_dict(small_grid(eta=[2.0, 10.85], strategy=["theorem3-state", "zoh"], seed=[0, 1]))
    specs = g.runs()
    batches = sweep.make_batches(specs, 1)
    assert sorted(len(b) for b in batches) == [4, 4]  # one batch per strategy: eta and seed vary per run
    together = {s["key"]: row for b in batches for s, row in sweep.run_batch(b)}
    for spec in specs:
        alone = sweep.run_one(spec)
        both = together[spec["key"]]
        for col in DETERMINISTIC:
            a, b = alone[col], both[col]
            assert (a == b) or (isinstance(a, float) and np.isnan(a) and np.isnan(b)), col
    with pytest.raises(PetlabValueError, match=r"unknown key\(s\) \['engine'\] in \[sweep\]"):
        sweep.grid_from_dict({**small_grid(), "sweep": {"engine": "batch"}})


def test_without_wall_times_the_written_table_is_byte_identical(tmp_path):
    grid = sweep.grid_from_dict({"base": {"config": str(PAPER_EXAMPLE), "run": {"horizon": 0.2}},
                                 "grid": {"eta": [5.0, 10.85]}})
    a = sweep.run_sweep(grid, tmp_path / "a", workers=1, wall_times=False)
    b = sweep.run_sweep(grid, tmp_path / "b", workers=1, wall_times=False)
    assert "wall_s" not in a.table.columns and "wall_s" not in b.table.columns
    assert (tmp_path / "a" / "sweep.csv").read_bytes() == (tmp_path / "b" / "sweep.csv").read_bytes()
