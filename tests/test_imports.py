"""The package has no import circles, and every module imports on its own in a fresh process.

The import graph is read from the source (every ``import`` statement of every module, those inside
functions included, since a deferred import is still a dependency); a module that needs a helper of
a higher one is a defect (the helper moves down: number formatting in ``petlab.precision``, the
kernel's status codes in ``petlab._kernel_codes``, the report's claim registry in ``petlab.products.claims``).
The rule modules named in ``petlab.strategies.RULE_MODULES`` are loaded by name, upwards (they
register themselves), and are not import statements.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "petlab"
#: dotted module name -> its source file, the subpackages' modules included (``petlab.products.report``)
FILES = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
         for p in PACKAGE.rglob("*.py")}
MODULES = sorted(FILES)


def _resolve(module: str, node: ast.ImportFrom) -> list[str]:
    package = module if FILES[module].name == "__init__.py" else module.rpartition(".")[0]
    base = package if node.level <= 1 else package.rsplit(".", node.level - 1)[0]
    target = f"{base}.{node.module}" if node.module else base
    if node.module:
        return [target]
    # ``from . import x``: x is a submodule, or a name of the package's __init__
    return [f"{target}.{a.name}" if f"{target}.{a.name}" in MODULES else target for a in node.names]


def import_graph() -> dict[str, set[str]]:
    """module → the petlab modules it imports (anywhere in its source)."""
    graph = {}
    for m in MODULES:
        deps = set()
        for node in ast.walk(ast.parse(FILES[m].read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level > 0:
                deps.update(_resolve(m, node))
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("petlab"):
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("petlab"))
        graph[m] = {d for d in deps if d in MODULES and d != m}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (a list of modules, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (c := visit(d)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := visit(m)):
            return c
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_the_graph_sees_deferred_and_package_imports():
    g = import_graph()
    assert "petlab.bounds" in g["petlab.products.report"]  # `from .. import bounds`
    assert "petlab.io" in g["petlab.products.report"]  # inside a function
    assert "petlab.precision" in g["petlab.products.atlas"] and "petlab.products.claims" in g["petlab.products.compare"]
    assert "petlab.products.certificate_tables" in g["petlab.products.certificate_claims"]  # `from .x import`


def test_the_core_imports_no_product():
    """The products are built on the library, never the other way round (``petlab/__init__.py``'s lazy
    names are no import statements)."""
    g = import_graph()
    core = [m for m in MODULES if not m.startswith("petlab.products")]
    assert "petlab.products.report" in MODULES and "petlab.bounds" in core
    assert {m: sorted(d for d in g[m] if d.startswith("petlab.products")) for m in core
            if any(d.startswith("petlab.products") for d in g[m])} == {}


def test_no_import_circles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


@pytest.mark.parametrize("module", [m for m in MODULES if m != "petlab.__main__"])  # __main__ runs the CLI
def test_every_module_imports_in_a_fresh_process(module):
    proc = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
