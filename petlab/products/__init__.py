"""The products that ``make`` builds from the library: the reproduction report, its tables and the pipeline.

The core library (``petlab`` and its flat modules) simulates, designs, bounds and certifies;
this subpackage turns it into the repository's committed results.  Nothing in the core imports
from here.

``make figures``
    :mod:`~petlab.products.pipeline` runs each notebook headless and records the hashes of what it
    was made from; notebook 07 writes the reproduction report with :mod:`~petlab.products.report`.
``make certify``
    ``python -m petlab.products.certificate_tables`` writes ``data/certificates/``.
``make atlas``
    ``python -m petlab.products.atlas`` writes ``data/atlas/``.
``make compare``
    ``python -m petlab.products.compare`` writes ``data/comparison/``.
``make reproduce``
    ``python -m petlab.products.reproduce`` re-makes every product into ``build/reproduce/`` and
    compares it with the committed one at the tolerances of :mod:`petlab.precision`.

The modules, one line each:

:mod:`~petlab.products.report`
    the reproduction report: every checkable claim of the paper, computed, with its status.
:mod:`~petlab.products.claims`
    the registry of the report's claims (the decorators :func:`~petlab.products.claims.claim` and
    :func:`~petlab.products.claims.claim_group`, the statuses and their legend).
:mod:`~petlab.products.certificate_claims`
    the report's rows on certificates, read from ``data/certificates/certificates.csv``.
:mod:`~petlab.products.certificate_tables`
    the certificates of the paper's example and the certified trade-off (``make certify``).
:mod:`~petlab.products.atlas`
    the certificate atlas: where Theorems 2 and 3 admit a finite η, over systems and graphs.
:mod:`~petlab.products.compare`
    every triggering rule's trade-off between broadcasts and disagreement (Pareto fronts).
:mod:`~petlab.products.pipeline`
    the steps behind ``make figures`` (run a notebook or a table when its input hashes changed, the
    products' import closures as make prerequisites).
:mod:`~petlab.products.reproduce`
    ``make reproduce``: every product re-made on this machine, compared quantity by quantity.

Importing this package imports none of them: each loads on first access
(``petlab.products.report``), as the names of ``petlab`` do (:pep:`562`).
"""

import importlib

__all__ = ["report", "claims", "certificate_claims", "certificate_tables", "atlas", "compare", "pipeline", "reproduce"]


def __getattr__(name: str):
    """Import a product module on first access (:pep:`562`)."""
    if name in __all__:
        return importlib.import_module(f".{name}", __name__)  # the import sets it as an attribute here
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
