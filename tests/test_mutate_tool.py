"""The mutation tester's own mechanics (tests/mutate.py; the run itself is ``make mutation``, not part of this).

A certificate module that lands later (issue 29's) is one command away; a mutant runs only the tests that ran its
statement; a hung mutant is killed by its timeout and reported as such; a run stopped from outside is no verdict.
"""

import ast
import csv
import signal

import mutate
import pytest


@pytest.fixture
def fake_root(tmp_path, monkeypatch):
    """A repository with one certificate module that SCOPE does not know (as issue 29's ``edge.py`` will be)."""
    cert = tmp_path / "petlab" / "certificates"
    cert.mkdir(parents=True)
    (cert / "__init__.py").write_text("")
    (cert / "verify.py").write_text("")
    (cert / "edge.py").write_text("def f(x):\n    return x + 1 if x > 0 else -x\n")
    monkeypatch.setattr(mutate, "ROOT", tmp_path)
    monkeypatch.chdir(tmp_path)  # main() changes to ROOT: the working directory is restored after the test
    return tmp_path


def test_a_new_certificate_module_is_known_by_its_name(fake_root):
    assert "certificates.edge" not in mutate.SCOPE
    assert "certificates.edge" in mutate.default_modules()
    assert mutate.default_modules()[-1] == "kernel"
    tests, names = mutate.scope_of("certificates.edge")
    assert tests == mutate._CERT and names is None
    tree = ast.parse((fake_root / "petlab/certificates/edge.py").read_text())
    ops = sorted(d for _, _, d, _ in mutate.mutations(tree, names))
    assert ops == sorted(["Add -> Sub", "1 -> 2", "Gt -> GtE", "0 -> 1", "drop unary USub"])
    with pytest.raises(KeyError):
        mutate.scope_of("certificates.nothing")
    with pytest.raises(SystemExit, match="unknown module certificates.nothing"):
        mutate.main(["certificates.nothing", "--list"])


SOURCE = '''
def f(a, b=1):
    x = (a +
         2)
    if a > 0:
        y = 3
    else:
        y = 4
    return [z * 2 for z in range(y)]


class C:
    k = 5

    def m(self):
        return self.k + 1
'''


def test_a_mutant_runs_the_tests_that_ran_its_statement():
    tree = ast.parse(SOURCE)
    muts = mutate.mutations(tree, None)
    # t1 ran the then-branch, t2 the else-branch; b.py's fixture, set up for t3, called C.m and serves t4 too
    traced = {"order": ["a.py::t1", "a.py::t2", "b.py::t3", "b.py::t4"],
              "calls": {"a.py::t1\tcall": [2], "a.py::t2\tcall": [2], "b.py::t3\tsetup": [15]},
              "lines": {"a.py::t1\tcall": [3, 5, 6, 9], "a.py::t2\tcall": [3, 5, 8, 9], "b.py::t3\tsetup": [16]}}
    selected = mutate._selection(tree, muts, traced, [])
    chosen = {(line, desc): tests for (_, line, desc, _), tests in zip(muts, selected)}
    assert chosen[(6, "3 -> 4")] == ["a.py::t1"]
    assert chosen[(8, "4 -> 5")] == ["a.py::t2"]
    assert chosen[(5, "Gt -> GtE")] == ["a.py::t1", "a.py::t2"]  # the header of the if
    assert chosen[(4, "2 -> 3")] == ["a.py::t1", "a.py::t2"]  # the second line of a statement
    assert chosen[(2, "1 -> 2")] == ["a.py::t1", "a.py::t2"]  # a default: the callers of f
    assert chosen[(16, "1 -> 2")] == ["b.py::t3", "b.py::t4"]
    assert chosen[(13, "5 -> 6")] == traced["order"]  # class level: every test


def test_a_hung_mutant_is_killed_by_its_timeout_and_an_outside_stop_is_no_verdict(tmp_path):
    assert mutate._verdict({"code": None, "failed": "", "seconds": 31.0}) == ("timeout", "timeout (31 s)", 31.0)
    stopped = {"code": None, "failed": f"interrupted (signal {int(signal.SIGTERM)})", "seconds": 3.0}
    assert mutate._verdict(stopped)[0] == "interrupted"
    assert mutate._verdict({"code": 0, "failed": "", "seconds": 1.0})[0] == "survived"
    assert mutate._verdict({"code": 1, "failed": "t::x", "seconds": 1.0}) == ("killed", "t::x", 1.0)
    assert mutate._verdict({"code": 5, "failed": "", "seconds": 1.0})[0] == "error"
    rows = [dict(line=1, operator="a", outcome="killed", killed_by="t", first_outcome="killed"),
            dict(line=2, operator="b", outcome="timeout", killed_by="timeout (40 s)", first_outcome="timeout"),
            dict(line=3, operator="c", outcome="survived", killed_by="", first_outcome="survived"),
            dict(line=4, operator="d", outcome="interrupted", killed_by="interrupted (signal 15)",
                 first_outcome="interrupted")]
    with open(tmp_path / "consensus.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=mutate.FIELDS, extrasaction="ignore")
        wr.writeheader()
        wr.writerows(rows)
    mutate.write_summary(tmp_path, [])
    row = next(r for r in (tmp_path / "summary.md").read_text().splitlines() if r.startswith("| consensus.py"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # mutants (the interrupted one is no verdict), first run, killed (with the timeout), survived, explained,
    # score, timed out
    assert cells[2:9] == ["3", "66.7 %", "2", "1", "0", "66.7 %", "1"]


def test_the_summary_keeps_its_own_text_above_the_scores(tmp_path):
    (tmp_path / "summary.md").write_text("# Mutation score\n\nThe tool, measured.\n\n## Scores\n\nold table\n")
    mutate.write_summary(tmp_path, [])
    text = (tmp_path / "summary.md").read_text()
    assert text.startswith("# Mutation score\n\nThe tool, measured.\n\n## Scores\n") and "old table" not in text
