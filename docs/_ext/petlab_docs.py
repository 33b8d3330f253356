"""Sphinx extension of petlab's documentation: pages generated from the package at build time.

* ``docs/api/<group>.rst``: one page per group of ``petlab.__all__`` (the groups of
  ``petlab._API_GROUPS``), each object documented with autodoc + numpydoc; a group with a
  namespace of its own (``petlab._NAMESPACES``: ``petlab.bounds``, ``petlab.certificates``)
  also documents every name of that namespace's ``__all__``.  The tracked files hold only a
  title; their body is generated here, so a name added to ``__all__`` appears without editing
  a page, and a group without a page (or a page without a group) fails the build.
* ``docs/paper-to-code.md``: every equation label of the paper that the code cites, with the
  functions whose docstrings cite it, the notebooks that check it and the rows of the
  reproduction report that mention it.
* References to ``petlab.<module>.<name>`` resolve to the flat name ``petlab.<name>`` under
  which the same object is documented (``petlab.simulate.simulate`` is ``petlab.simulate``).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import json
import pkgutil
import re
from collections import defaultdict
from pathlib import Path

from sphinx.util import logging

LOG = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[2]
LABEL = re.compile(r"\beq:[A-Za-z][A-Za-z0-9_]*")
#: ``|E|`` (the number of edges) in a docstring is text, not a reST substitution.
PROLOG = ".. |E| unicode:: U+007C U+0045 U+007C\n\n"


def slug(group: str) -> str:
    """File name of a group's page (``"Simulation and results"`` -> ``simulation-and-results``)."""
    return re.sub(r"[^a-z0-9]+", "-", group.lower()).strip("-")


def _groups() -> dict[str, dict[str, str]]:
    import petlab

    return petlab._API_GROUPS


def _kind(obj) -> str:
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        return "autoexception"
    if inspect.isclass(obj):
        return "autoclass"
    if callable(obj):
        return "autofunction"
    return "autodata"


def _namespace(group: str):
    """``(dotted name, names)`` of a group's own namespace (the names ``petlab`` does not export), or None."""
    import petlab

    if group not in petlab._NAMESPACES:
        return None
    ns, names = petlab._namespace_names(group)
    return f"petlab.{ns}", names


def _objects(module, names: list) -> list:
    """reST of the objects ``names`` of ``module`` (classes with their members)."""
    lines = [f".. currentmodule:: {module.__name__}", "", ".. autosummary::", ""]
    lines += [f"   {n}" for n in names] + [""]
    for n in names:
        kind = _kind(getattr(module, n))
        lines.append(f".. {kind}:: {n}")
        if kind == "autoclass":
            lines.append("   :members:")
        lines.append("")
    return lines


def group_page(group: str) -> str:
    """reST body of one API group page (and of its namespace, if it has one)."""
    import petlab

    names = list(_groups()[group])
    lines = [PROLOG] + (_objects(petlab, names) if names else [])
    ns = _namespace(group)
    if ns is not None:
        dotted, members = ns
        title = f"The namespace ``{dotted}``"
        lines += [title, "-" * len(title), "", f".. automodule:: {dotted}", ""]
        lines += _objects(importlib.import_module(dotted), members)
    return "\n".join(lines)


def _namespace_members() -> set:
    """Every object documented on a group page under a namespace (``petlab.certificates.Loop``): by id."""
    import petlab

    out = set()
    for group in petlab._NAMESPACES:
        dotted, members = _namespace(group)
        module = importlib.import_module(dotted)
        out |= {id(getattr(module, n)) for n in members}
    return out


def _modules() -> list[str]:
    """The package's modules the site describes, below ``petlab.`` (``bounds``, ``products``,
    ``products.report``, …): the public ones, those of its subpackages, and the validation helpers."""
    import petlab

    names = [m.name.removeprefix("petlab.") for m in pkgutil.walk_packages(petlab.__path__, "petlab.")]
    return sorted(n for n in names if n == "_validate" or not any(part.startswith("_") for part in n.split(".")))


def modules_page() -> str:
    """reST body of the "Modules" page: each module's docstring and the members of its ``__all__``
    that ``petlab`` does not export (those are on the group pages)."""
    import petlab

    lines = [PROLOG]
    spaced = _namespace_members()  # documented on their group's page
    for mod in _modules():
        full = f"petlab.{mod}"
        module = importlib.import_module(full)
        rest = [n for n in getattr(module, "__all__", ())
                if n not in petlab._MODULE_OF and not inspect.ismodule(getattr(module, n))  # a package's modules
                and id(getattr(module, n)) not in spaced]
        if mod in (m for m, _ in petlab._NAMESPACES.values()):  # the group's page shows the module's docstring
            lines += [f".. _module-{full}:", "", full, "-" * len(full), "",
                      f"The namespace of the group page {{doc}}`{slug(_group_of(mod))}`; its other members:", "",
                      f".. currentmodule:: {full}", ""]
            lines += [f".. {_kind(getattr(module, name))}:: {name}" + ("\n   :members:" if inspect.isclass(
                getattr(module, name)) else "") + "\n" for name in rest]
            continue
        lines += [f".. _module-{full}:", "", full, "-" * len(full), "", f".. automodule:: {full}"]
        if mod in petlab._MODULE_OF:
            # petlab.simulate is also the function's name: the module is not indexed, its members are
            lines += ["   :no-index:", "", f".. currentmodule:: {full}", ""]
            for name in rest:
                lines += [f".. {_kind(getattr(module, name))}:: {name}", ""]
            continue
        code = [n for n in rest if inspect.isclass(getattr(module, n)) or callable(getattr(module, n))]
        if code:
            lines += ["   :members: " + ", ".join(code)]
        lines.append("")
        # data one by one: autodoc's :members: leaves out data without a #: comment
        for name in rest:
            if name not in code:
                lines += [f".. autodata:: {full}.{name}", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# From the paper to the code
# ------------------------------------------------------------------------------------------------
def paper_labels() -> list[str]:
    """The paper's equation labels in order of appearance (the list the docstring test uses)."""
    path = ROOT / "tests" / "data" / "paper_labels.txt"
    return [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip() and ln[0] != "#"]


def _documented_members(cls) -> dict[str, object]:
    """Public members autodoc ``:members:`` documents: defined in the class, with their own docstring."""
    out = {}
    for name, value in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(value, property):
            target = value.fget
        elif isinstance(value, functools.cached_property):
            target = value.func
        elif isinstance(value, (staticmethod, classmethod)):
            target = value.__func__
        else:
            target = value
        if callable(target):
            if getattr(target, "__doc__", None):
                out[name] = target
    return out


def citations() -> dict[str, list[tuple[str, str]]]:
    """``label -> [(python name, kind)]`` from every docstring of the package.

    ``kind`` is ``"module"``, ``"object"`` (documented: linked) or ``"text"`` (not documented).
    """

    flat = {}  # id(object) -> the name a group page documents it under (the first: petlab.<name>)
    for prefix, name, value in reversed(_documented()):
        flat[id(value)] = f"{prefix}.{name}"
    found: dict[str, list[tuple[str, str]]] = defaultdict(list)

    def note(doc, name, kind):
        for label in sorted(set(LABEL.findall(doc or ""))):
            if (name, kind) not in found[label]:
                found[label].append((name, kind))

    for modname in _modules():
        module = importlib.import_module(f"petlab.{modname}")
        note(module.__doc__, module.__name__, "module")
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            exported = flat.get(id(obj))
            shown = exported or f"{module.__name__}.{name}"
            in_all = name in getattr(module, "__all__", ())
            kind = "object" if exported is not None or in_all else "text"
            note(obj.__doc__, shown, kind)
            if inspect.isclass(obj):
                members = _documented_members(obj)
                for mname, member in members.items():
                    note(member.__doc__, f"{shown}.{mname}", kind)
    return found


def notebook_checks() -> dict[str, list[str]]:
    """``label -> [notebook docname]`` from the cells (markdown and code) of every notebook."""
    found: dict[str, list[str]] = defaultdict(list)
    for path in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")):
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        text = "\n".join("".join(c["source"]) for c in cells)
        for label in sorted(set(LABEL.findall(text))):
            found[label].append(f"notebooks/{path.stem}")
    return found


def report_rows() -> dict[str, int]:
    """``label -> number of rows of the reproduction report's tables that cite it``."""
    path = ROOT / "figures" / "reproduction.md"
    counts: dict[str, int] = defaultdict(int)
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.startswith("|"):
                for label in set(LABEL.findall(line)):
                    counts[label] += 1
    return counts


def _cite(name: str, kind: str) -> str:
    if kind == "module":
        return f"{{ref}}`module {name} <module-{name}>`"
    if kind == "object":
        return f"{{py:obj}}`~{name}`"
    return f"`{name}`"


def paper_to_code_page() -> str:
    """MyST body of "From the paper to the code"."""
    labels = paper_labels()
    cited, checked, rows = citations(), notebook_checks(), report_rows()
    unknown = sorted((set(cited) | set(checked)) - set(labels))
    if unknown:  # the docstring test fails on these too; the page would lie about them
        LOG.warning("labels cited but not in the paper: %s", ", ".join(unknown), type="petlab", subtype="label")
    used = [lab for lab in labels if lab in cited or lab in checked or lab in rows]
    out = [
        f"{len(used)} of the paper's {len(labels)} equation labels are cited by the code, checked by a notebook "
        "or named in the reproduction report; in the paper's order:",
        "",
        "| label | cited by | checked in | report rows |",
        "| --- | --- | --- | --- |",
    ]
    for lab in used:
        code = ", ".join(_cite(name, kind) for name, kind in cited.get(lab, []))
        nbs = ", ".join(f"{{doc}}`{nb.split('/')[-1][:2]} </{nb}>`" for nb in checked.get(lab, []))
        rep = f"[{rows[lab]}](/figures/reproduction.md)" if lab in rows else ""
        out.append(f"| `{lab}` | {code} | {nbs} | {rep} |")
    rest = [lab for lab in labels if lab not in used]
    out += ["", f"Not cited anywhere ({len(rest)}): " + ", ".join(f"`{lab}`" for lab in rest) + "."]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------------
# Sphinx hooks
# ------------------------------------------------------------------------------------------------
def _fill(app, docname, source):
    if docname == "docs/paper-to-code":
        source[0] += "\n" + paper_to_code_page() + "\n"
    elif docname == "docs/api/modules":
        source[0] += "\n" + modules_page() + "\n"
    elif docname.startswith("docs/api/") and docname != "docs/api/index":
        by_slug = {slug(g): g for g in _groups()}
        group = by_slug.get(docname.rsplit("/", 1)[1])
        if group is None:
            LOG.warning("%s has no group in petlab._API_GROUPS", docname, type="petlab", subtype="api")
            return
        source[0] += "\n" + group_page(group) + "\n"


def _check_pages(app, env, docnames):
    pages = {p.stem for p in (ROOT / "docs" / "api").glob("*.rst")} - {"modules"}
    missing = sorted(slug(g) for g in _groups() if slug(g) not in pages)
    if missing:
        LOG.warning("API groups without a page docs/api/<group>.rst: %s", missing, type="petlab", subtype="api")


def _lookup(path: str):
    """The object a dotted ``petlab...`` path names (modules, then attributes), or None."""
    parts = path.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        try:
            for attr in parts[k:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def _group_of(ns: str) -> str:
    import petlab

    return next(g for g, (m, _) in petlab._NAMESPACES.items() if m == ns)


@functools.lru_cache(maxsize=1)
def _documented() -> tuple:
    """``(prefix, name, object)`` of every object a group page documents: ``petlab.<name>`` and the namespaces'."""
    import petlab

    out = [("petlab", name, getattr(petlab, name)) for name in petlab._MODULE_OF]
    for group in petlab._NAMESPACES:
        dotted, members = _namespace(group)
        module = importlib.import_module(dotted)
        out += [(dotted, n, getattr(module, n)) for n in members]
    return tuple(out)


def documented_name(obj) -> str | None:
    """The name under which the site documents ``obj``: ``petlab.<name>``, ``petlab.<Class>.<member>``, or the same
    under a namespace (``petlab.certificates.Loop.trace``)."""
    obj = getattr(obj, "__func__", obj)  # a classmethod looked up on its class is a new bound method
    for prefix, name, value in _documented():
        if value is obj:
            return f"{prefix}.{name}"
        if inspect.isclass(value):
            for mname, member in _documented_members(value).items():
                if member is obj or vars(value)[mname] is obj:
                    return f"{prefix}.{name}.{mname}"
    return None


def _alias(app, env, node, contnode):
    """Resolve a reference to an exported object under another path to its documented name.

    ``petlab.simulate.simulate`` is ``petlab.simulate``; ``riccati_design`` written in the
    docstring of :mod:`petlab.design` is ``petlab.riccati_design``.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    scopes = [node.get("py:module") or "petlab"]
    if node.get("py:class"):
        scopes.insert(0, f"{scopes[0]}.{node['py:class']}")
    # the object whose docstring holds the reference (autodoc writes "docstring of petlab.x.y")
    holder = node
    while holder is not None and not holder.source:
        holder = holder.parent
    source = holder.source if holder is not None else ""
    if m := re.search(r"docstring of (petlab[\w.]*)", source):
        parts = m.group(1).split(".")
        scopes = [".".join(parts[:k]) for k in range(len(parts), 0, -1)] + scopes
    candidates = [target] + [f"{scope}.{target}" for scope in scopes]
    domain = env.get_domain("py")
    for path in dict.fromkeys(p for p in candidates if p.startswith("petlab")):
        obj = _lookup(path)
        if obj is None:
            obj, reftype, path = _dataclass_field(path)
        else:
            reftype = node["reftype"]
        if obj is None:
            continue
        for name in dict.fromkeys(n for n in (documented_name(obj), path) if n and n != target):
            new = node.deepcopy()
            new["reftarget"] = name
            found = domain.resolve_xref(env, node["refdoc"], app.builder, reftype, name, new, contnode)
            if found is not None:
                return found
    return None


def _dataclass_field(path: str):
    """``(class, "class", class path)`` when ``path`` names a field of a dataclass (documented in its
    Attributes section, so the reference goes to the class), else ``(None, None, path)``."""
    owner, _, field = path.rpartition(".")
    cls = _lookup(owner) if owner else None
    if inspect.isclass(cls) and field in getattr(cls, "__dataclass_fields__", {}):
        return cls, "class", owner
    return None, None, path


def setup(app):
    app.connect("source-read", _fill)
    app.connect("env-before-read-docs", _check_pages)
    app.connect("missing-reference", _alias)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


__all__ = ["setup", "paper_to_code_page", "citations", "notebook_checks", "paper_labels"]
