"""Issue 27: ``make reproduce`` (petlab.products.reproduce) compares re-made products with the committed ones."""

import json
import subprocess
import sys
import zlib

import pytest

from petlab.paths import ROOT
from petlab.products import reproduce as R


def _csv(path, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def test_tables_are_compared_column_by_column_at_their_tolerances(tmp_path):
    a = _csv(tmp_path / "a" / "t.csv", [("system", "broadcasts", "level", "status"), ("paper", 104, 3.58012, "ok"),
                                         ("unstable-3", 636, 1.11111, "ok")])
    same = _csv(tmp_path / "b" / "t.csv", [("system", "broadcasts", "level", "status"), ("paper", 104, 3.58013, "ok"),
                                            ("unstable-3", 636, 1.11111, "ok")])
    rows = {r.quantity: r for r in R.compare_csv("data/x/t.csv", a, same)}
    assert rows["level"].verdict == "within tolerance" and rows["broadcasts"].verdict == "identical"
    worse = _csv(tmp_path / "c" / "t.csv", [("system", "broadcasts", "level", "status"), ("paper", 105, 3.58012, "ok"),
                                             ("unstable-3", 636, 1.11111, "failed")])
    rows = {r.quantity: r for r in R.compare_csv("data/x/t.csv", a, worse)}
    assert rows["broadcasts"].verdict == "differs" and (rows["broadcasts"].committed, rows["broadcasts"].here) == ("104", "105")
    assert rows["status"].verdict == "differs" and rows["level"].verdict == "identical"


def test_the_comparison_s_counts_of_decisions_have_a_tolerance_of_their_own(tmp_path):
    head = ("system", "rule", "broadcasts_median")
    a = _csv(tmp_path / "a.csv", [head, ("paper", "zoh", 107), ("unstable-3", "zoh", 312)])
    b = _csv(tmp_path / "b.csv", [head, ("paper", "zoh", 107), ("unstable-3", "zoh", 318)])  # 1.9 %: within 2 %
    (row,) = [r for r in R.compare_csv("data/comparison/points.csv", a, b) if r.quantity == "broadcasts_median"]
    assert row.verdict == "within tolerance" and "rtol 0.02" in row.note
    c = _csv(tmp_path / "c.csv", [head, ("paper", "zoh", 107), ("unstable-3", "zoh", 330)])
    (row,) = [r for r in R.compare_csv("data/comparison/points.csv", a, c) if r.quantity == "broadcasts_median"]
    assert row.verdict == "differs"
    (row,) = [r for r in R.compare_csv("data/sweeps/d/sweep.csv", a, b) if r.quantity == "broadcasts_median"]
    assert row.verdict == "differs"  # elsewhere a count is exact: a broadcast more is a difference


def test_a_machine_dependent_search_outcome_is_reported_not_judged(tmp_path):
    a = _csv(tmp_path / "a.csv", [("system", "design_factor", "eta_exists"), ("random-n4m4-2", 178.561, "False")])
    b = _csv(tmp_path / "b.csv", [("system", "design_factor", "eta_exists"), ("random-n4m4-2", 190.014, "False")])
    rows = {r.quantity: r for r in R.compare_csv("data/atlas/atlas.csv", a, b)}
    assert rows["design_factor"].verdict == "reported" and "Nelder-Mead" in rows["design_factor"].note
    c = _csv(tmp_path / "c.csv", [("system", "design_factor", "eta_exists"), ("random-n4m4-2", 178.561, "True")])
    assert {r.quantity: r for r in R.compare_csv("data/atlas/atlas.csv", a, c)}["eta_exists"].verdict == "differs"


def _notebook(path, *outputs):
    cells = [{"cell_type": "code", "source": "# NBVAL_CHECK_OUTPUT\nprint()", "metadata": {}, "outputs": [
        {"output_type": "stream", "name": "stdout", "text": text}]} for text in outputs]
    cells.append({"cell_type": "code", "source": "x = 1", "metadata": {}, "outputs": [
        {"output_type": "stream", "name": "stdout", "text": "ignored 1.234\n"}]})
    path.write_text(json.dumps({"cells": cells}))
    return path


def test_notebooks_are_compared_by_the_outputs_nbval_checks(tmp_path):
    a = _notebook(tmp_path / "a.ipynb", "beta = 0.04110\nresidual < 1e-12\n", "at 0x7f3a1b2c: 5 events\n")
    b = _notebook(tmp_path / "b.ipynb", "beta = 0.04110\nresidual < 1e-12\n", "at 0x55aa00ff: 5 events\n")  # sanitised
    assert {r.verdict for r in R.compare_notebook("notebooks/x.ipynb", a, b)} == {"identical"}
    c = _notebook(tmp_path / "c.ipynb", "beta = 0.04111\nresidual 3.6e-15\n", "at 0x1: 6 events\n")
    rows = R.compare_notebook("notebooks/x.ipynb", a, c)
    assert [r.verdict for r in rows] == ["differs", "differs"]
    assert rows[0].committed == "residual < 1e-12" or rows[0].committed.startswith("beta")


def _pdf(path, drawing: bytes):
    path.write_bytes(b"%PDF-1.4\n1 0 obj\n<< /Filter /FlateDecode >>\nstream\n" + zlib.compress(drawing)
                     + b"\nendstream\nendobj\n")
    return path


def test_figures_are_compared_by_what_they_draw(tmp_path):
    a = _pdf(tmp_path / "a.pdf", b"50.602109 173.613811 m\n450 173.613811 l\nS")
    assert R.compare_pdf("figures/f.pdf", a, _pdf(tmp_path / "b.pdf", b"50.602109 173.613812 m\n450 173.613811 l\nS")
                         )[0].verdict == "within tolerance"
    assert R.compare_pdf("figures/f.pdf", a, _pdf(tmp_path / "c.pdf", b"50.602109 174.1 m\n450 173.613811 l\nS")
                         )[0].verdict == "differs"
    assert R.compare_pdf("figures/f.pdf", a, _pdf(tmp_path / "d.pdf", b"50.602109 173.613811 m\nS"))[0].verdict == "differs"


def test_meta_json_is_compared_without_its_provenance(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"summary": {"final": 2.06, "broadcasts": [16, 8]}, "inputs": {"x": "1"}, "files": {}}))
    b.write_text(json.dumps({"summary": {"final": 2.06, "broadcasts": [16, 8]}, "inputs": {"x": "2"}, "files": {"y": 1}}))
    assert [r.verdict for r in R.compare_json("data/x/meta.json", a, b)] == ["identical"]
    b.write_text(json.dumps({"summary": {"final": 2.07, "broadcasts": [16, 9]}}))
    assert {r.quantity: r.verdict for r in R.compare_json("data/x/meta.json", a, b)} == {
        "summary.final": "differs", "summary.broadcasts[1]": "differs"}


def test_the_report_lists_each_quantity_and_fails_on_a_difference(tmp_path):
    rows = [R.Row("data/x.csv", "a", "", "", "identical"), R.Row("data/x.csv", "b", "1.5", "1.6", "differs", "x"),
            R.Row("figures/f.png", "image", "", "", "not compared")]
    summary = R.write_report(rows, tmp_path, label="other")
    assert summary["failed"] == ["data/x.csv"] and summary["counts"] == {"identical": 1, "differs": 1, "not compared": 1}
    md = (tmp_path / "report.md").read_text()
    assert "**FAIL**" in md and "| data/x.csv | b | 1.5 | 1.6 | differs | x |" in md
    assert (tmp_path / "report.csv").read_text().splitlines()[0] == "product,quantity,committed,other,verdict,note"


def test_the_jobs_follow_the_makefile_order():
    jobs = {j.name: j for j in R.jobs(ROOT / "build" / "reproduce" / "x")}
    assert {"atlas", "comparison", "certificates", "01_lemma1", "14_certificate"} <= set(jobs)
    assert set(jobs["07_reproduction_report"].after) == {"atlas", "comparison", "certificates"}
    assert jobs["06_explanatory_figures"].after == ("05_paper_example",) and jobs["05_paper_example"].after == ("10_sweeps",)
    assert all(str(ROOT / "build") in " ".join(j.command) for j in jobs.values())  # never into data/ or figures/
    only = {j.name: j for j in R.jobs(ROOT / "build" / "reproduce" / "x", ["05_paper_example", "06_explanatory_figures"])}
    assert set(only) == {"05_paper_example", "06_explanatory_figures"} and only["05_paper_example"].after == ()


@pytest.mark.slow
def test_a_notebook_reproduces_here(tmp_path):
    r = subprocess.run([sys.executable, "-m", "petlab.products.reproduce", "--label", "test-01", "--only", "01_lemma1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    report = (ROOT / "build" / "reproduce" / "test-01" / "report.csv").read_text()
    assert r.returncode == 0, r.stdout + r.stderr
    assert "notebooks/01_lemma1.ipynb" in report and ",differs," not in report
