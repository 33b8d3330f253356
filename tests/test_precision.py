"""Issue 27: the precision policy (petlab.precision) — its rules, and a lint of every committed output.

The lint reads what the repository commits as results and fails on a number the policy does not allow:
every output of a notebook cell that nbval compares (``# NBVAL_CHECK_OUTPUT``; nbval runs with
``--nbval-lax``), every table and ``meta.json`` under ``data/``, ``figures/meta.json`` and the
reproduction report.  It reads files only: it is deterministic and the same on every machine.
"""

import csv
import json
import re
import subprocess

import pytest

from petlab import precision
from petlab.paths import ROOT

#: Not results: the benchmark's timings and machine facts, and the mutation runs (test outcomes, seconds).
EXEMPT = ("data/bench/", "data/mutation/")
#: Tables whose columns have scales of their own (the atlas scales P down to 1e-20): digits only.
SCALED = ("data/atlas/",)


def _tracked(*patterns):
    out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=True)
    return [p for p in out.stdout.split() if not p.startswith(EXEMPT) and not p.endswith("README.md")]


def _checked_outputs(nb_path):
    """``(cell index among code cells, text)`` of every output nbval compares in a notebook."""
    nb = json.loads((ROOT / nb_path).read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    for k, cell in enumerate(code):
        src = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
        if "NBVAL_CHECK_OUTPUT" not in src:
            continue
        for out in cell.get("outputs", []):
            texts = [out.get("text", "")] if out.get("output_type") == "stream" else \
                [out.get("data", {}).get("text/plain", "")]
            for t in texts:
                yield k, "".join(t) if isinstance(t, list) else t


NOTEBOOKS = _tracked("notebooks/[0-9][0-9]_*.ipynb")
TABLES = _tracked("data/*.csv", "data/*.json", "figures/meta.json")
REPORTS = _tracked("figures/reproduction.md")


@pytest.mark.parametrize("path", NOTEBOOKS)
def test_every_checked_notebook_output_obeys_the_policy(path):
    bad = [f"cell {k}: {v}" for k, text in _checked_outputs(path) for v in precision.violations(text)]
    assert not bad, f"{path}:\n" + "\n".join(bad)


_HASH = re.compile(r"[0-9a-f]{8,64}")


def _table_text(path) -> str:
    """The text of a table, without its columns of hashes (a run's key such as 992196518947e215 reads as a number)."""
    if not path.endswith(".csv"):
        return (ROOT / path).read_text()
    with open(ROOT / path, newline="") as fh:
        rows = list(csv.reader(fh))
    keep = [k for k in range(len(rows[0])) if not all(_HASH.fullmatch(r[k]) for r in rows[1:] if k < len(r) and r[k])
            or not rows[1:]]
    return "\n".join(",".join(r[k] for k in keep if k < len(r)) for r in rows)


@pytest.mark.parametrize("path", TABLES)
def test_every_table_obeys_the_policy(path):
    text = _table_text(path)
    roundoff = None if path.startswith(SCALED) or path.endswith(".csv") and "reproduction" not in path \
        else precision.ROUNDOFF_TEXT
    bad = precision.violations(text, roundoff=roundoff)
    assert not bad, f"{path}:\n" + "\n".join(bad[:20]) + (f"\n… {len(bad)} in all" if len(bad) > 20 else "")


@pytest.mark.parametrize("path", REPORTS)
def test_the_report_obeys_the_policy(path):
    bad = precision.violations((ROOT / path).read_text())
    assert not bad, f"{path}:\n" + "\n".join(bad)


# -- the rules themselves --------------------------------------------------------------------------------------
# Outputs main (54bfd04) committed, which another machine printed differently (issue 27): the lint must catch each.
BEFORE = {
    "notebooks/01_lemma1.ipynb cell 4": "edge form vs Kronecker form      : 5.7e-13",
    "notebooks/02_theorem1_lemma2.ipynb cell 2": "null-space residual        : 1.1e-14",
    "notebooks/07_reproduction_report.ipynb cell 3": "here:  2 zero, largest non-zero -0.09584, null-space residual 1.1e-14",
    "notebooks/07_reproduction_report.ipynb cell 3 (λ_min)": "λ_min(L̂) = 1.2e-16 (L̂ = ℒ ⊗ P is singular",
    "data/sweeps/eta/sweep.csv": "0,df923d675f7aad70,theorem3-state,base,4,3,0.002,1.7071067811865475,5.0,ok,2.3741302324462197",
    "notebooks/01_lemma1.ipynb cell 3": "max |V| on consensus states      : 0.0e+00",
}


@pytest.mark.parametrize("where", BEFORE)
def test_the_lint_catches_what_another_machine_printed_differently(where):
    assert precision.violations(BEFORE[where]), where


@pytest.mark.parametrize("text", [
    "null-space residual < 1e-12", "max ‖e + 2Ez‖/‖Ez‖ = 1.1e-8", "κ_i = [10.85, 10.85]", "rank with relative tolerance 1e-9",
    "sha256 041b1a0b429f23ac802d6 in a hash", '"992196518947e215"', "numpy 2.4.6, cvxpy 1.9.3",
    "arXiv:1301.2182 and https://ar5iv.labs.arxiv.org/html/1301.2182", "broadcasts 20010 of 2840061 cells", "−0.09584",
    "the end of a sentence at 3.5.", "2.783e5 / 1.41e7",
])
def test_the_lint_allows_what_the_policy_allows(text):
    assert not precision.violations(text), precision.violations(text)


@pytest.mark.parametrize("text, what", [
    ("c = 1.7071067811865475", "17 significant digits"), ("2967723.924", "10 significant digits"),
    ("residual 3.6e-15", "round-off-level"), ("gap: 0.0e+00", "round-off-level"), ("x 5.12e-15;", "round-off-level"),
])
def test_the_lint_names_what_is_wrong(text, what):
    (v,) = precision.violations(text)
    assert what in v and text.split()[-1].rstrip(";") in v


def test_a_bound_is_the_same_text_whatever_the_round_off():
    assert precision.fmt_bound(1.1e-14) == precision.fmt_bound(3.6e-15) == precision.fmt_bound(0.0) == "< 1e-12"
    assert precision.fmt_bound(4.5e-13, 1e-10) == "< 1e-10"
    assert precision.fmt_bound(3e-9) == "3e-9 (not below the round-off bound 1e-12)"  # not round-off: it shows


def test_results_round_to_the_policy_digits():
    assert precision.rounded(2.3741302324462197) == 2.37413 and repr(precision.rounded(1 / 3)) == "0.333333"
    tree = precision.rounded_tree({"a": [1.7071067811865475, 3], "b": True, "c": "x"})
    assert tree == {"a": [1.70711, 3], "b": True, "c": "x"}
    assert precision.fmt_g(278286.9) == "2.783e5" and precision.fmt_gl([1 / 3, 2]) == "[0.3333, 2]"


@pytest.mark.parametrize("a, b, digits, same", [
    ("0.0257", "0.0257", 6, True), ("0.02570", "0.02571", 4, True),  # one unit in the last place: two roundings
    ("0.0257", "0.02571", 6, False),  # %.6g dropped the zeros: 0.0257 is 0.0257000
    ("2.06", "2.07", 6, False), ("2.37413", "2.37414", 6, True), ("12", "13", 6, False), ("12", "12", 6, True),
    ("nan", "nan", 6, True), ("inf", "1e308", 6, False), ("< 1e-12", "< 1e-12", 6, True),
    ("certified", "infeasible", 6, False),
])
def test_two_written_values_agree_within_the_tolerance_and_the_last_place(a, b, digits, same):
    assert precision.agree(a, b, digits=digits) is same


def test_a_tolerance_of_its_own_widens_the_comparison():
    assert precision.agree("636", "642", rtol=0.1) and not precision.agree("636", "642")
    assert precision.agree("2.06", "2.07", rtol=0.01)


def test_two_texts_agree_by_their_words_and_numbers():
    assert precision.agree_text("V = 1.234 after 5 events", "V = 1.235 after 5 events") == (True, "")
    assert precision.agree_text("V = 1.234 after 5 events", "V = 1.234 after 6 events") == (False, "5 here 6")
    assert precision.agree_text("match", "differs")[0] is False


def test_the_policy_module_imports_nothing_of_petlab():
    import ast

    tree = ast.parse((ROOT / "petlab" / "precision.py").read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {"." for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level}
    assert not {m for m in imported if m == "." or m.startswith("petlab")}, imported


# -- figure labels ---------------------------------------------------------------------------------------------
def _texts(fig):
    import matplotlib.text

    return [t.get_text() for t in fig.findobj(matplotlib.text.Text) if t.get_text()]


@pytest.mark.slow
def test_the_labels_of_the_paper_figures_obey_the_policy():
    """Every text of figures 1-7 as make figures draws them: titles, axis labels, legends, annotations, ticks."""
    import matplotlib.pyplot as plt

    from petlab import plotting

    figs = plotting.paper_figures()
    try:
        assert {"fig1_sampling_events", "fig5_states", "fig6_broadcasts"} <= set(figs)
        assert all(any(precision.numbers(t) for t in _texts(fig)) for fig in figs.values())  # labels with numbers
        bad = {name: v for name, fig in figs.items() for v in precision.violations("\n".join(_texts(fig)))}
        assert not bad, bad
    finally:
        for fig in figs.values():
            plt.close(fig)
