"""The registry of the reproduction report's claims (a low module: no petlab import but validation).

A claim of the report is one small function, declared where its topic lives (the paper's design and
bounds in :mod:`petlab.products.report`, the certificate atlas in :mod:`petlab.products.atlas`, the rule comparison in
:mod:`petlab.products.compare`, …) with the decorator :func:`claim` (one row) or :func:`claim_group` (a tight
group of rows computed together).  The declaration says what the report needs to know without
running it: the row's key, what the paper claims and where, and the statuses its logic can give.
The function receives the report's context (the example, its design, the runs, computed once and
shared; see :class:`petlab.products.report.ReportContext`) and returns the computed part of the row, or None
when the claim does not apply to this report (an option switched it off, its table is missing).

:func:`petlab.products.report.build_report` evaluates the claims of the modules of
:func:`petlab.products.report.claim_modules` in that order, each module's in the order they are defined.
Adding a claim is adding one decorated function to the module of its topic (and, for a new
module, importing it in :func:`petlab.products.report.claim_modules`, so that the report, and the
pipeline's dependency scan, see it).

A status is never written by hand as a result: a claim declares the statuses its comparison can
give (``statuses=``) and returns the one the comparison gave; a status outside its declaration is an
error, so a declaration is also a test of the logic.  :data:`STATUS_LEGEND` defines every status.

Examples
--------
>>> from petlab.products.claims import claim, Outcome
>>> @claim("example", claim="1 + 1 = 2", where="(nowhere)", statuses=("match", "differs"), module="doc")
... def _one_plus_one(ctx):
...     return Outcome("2", str(1 + 1), "match" if 1 + 1 == 2 else "differs", "integer arithmetic")
>>> _one_plus_one.spec.evaluate(None)[0].row()
('1 + 1 = 2', '(nowhere)', '2', '2', 'match', 'integer arithmetic')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from .._validate import PetlabValueError

__all__ = [
    "STATUSES",
    "STATUS_LEGEND",
    "Claim",
    "Outcome",
    "ClaimSpec",
    "claim",
    "claim_group",
    "registered",
]

#: What each status means (the report's legend is written from this, for the statuses in use).
STATUS_LEGEND = {
    "match": "agrees with the paper",
    "differs": "does not; explained",
    "not certified": "the theorem does not cover what was simulated",
    "holds empirically": "observed in simulation, no certificate",
    "depends on the system": "holds on some of the systems or rules compared and not on others; explained",
    "certified": "a certificate computed here (S-procedure LMIs re-checked in floating point) covers it, and "
                 "simulations that tried to break its bound did not",
}
STATUSES = tuple(STATUS_LEGEND)


@dataclass(frozen=True)
class Claim:
    """One row of ``claims.csv``.

    Attributes
    ----------
    key : str
        Short internal name (not written).
    claim, where : str
        What the paper claims, and where (a label such as ``eq:etadel`` or a section).
    paper_value, reproduced_value : str
        The paper's value and the computed one.
    status : str
        One of :data:`STATUSES`.
    explanation : str
        How the value was computed, or why it differs.
    """

    key: str
    claim: str
    where: str
    paper_value: str
    reproduced_value: str
    status: str
    explanation: str

    def __post_init__(self):
        if self.status not in STATUSES:
            raise PetlabValueError(f"status {self.status!r} is not one of {STATUSES}")

    def row(self) -> tuple[str, ...]:
        """The CSV row (claim, where, paper_value, reproduced_value, status, explanation).

        Returns
        -------
        tuple of str
        """
        return (self.claim, self.where, self.paper_value, self.reproduced_value, self.status, self.explanation)


@dataclass(frozen=True)
class Outcome:
    """What a claim function computes: the paper's value (it may name a computed number), the
    reproduced value, the status its comparison gave, and the explanation.

    Attributes
    ----------
    paper_value, reproduced_value, status, explanation : str
    """

    paper_value: str
    reproduced_value: str
    status: str
    explanation: str


@dataclass(frozen=True)
class ClaimSpec:
    """A registered claim (or group of claims) and its declaration.

    Attributes
    ----------
    key : str
        The row's key (a group: the group's name; its rows carry their own keys).
    claim : str or callable or None
        What the paper claims (a callable of the context when it names computed numbers); None
        for a group.
    where : str or None
        Where in the paper; None for a group.
    statuses : tuple of str
        The statuses the claim's logic can give.
    func : callable
        ``func(ctx)`` → :class:`Outcome` (a claim) or a sequence of rows (a group), or None.
    module : str
        The module that declared it.
    group : bool
        A group of rows.
    """

    key: str
    claim: Any
    where: str | None
    statuses: tuple
    func: Callable
    module: str
    group: bool = False

    def evaluate(self, ctx) -> list[Claim]:
        """The rows of this claim on the report's context (none when it does not apply).

        Parameters
        ----------
        ctx : ReportContext
            The report's shared computations.

        Returns
        -------
        list of Claim

        Raises
        ------
        PetlabValueError
            When the logic gives a status outside the declared ones.
        """
        out = self.func(ctx)
        if out is None:
            return []
        if self.group:
            rows = [c if isinstance(c, Claim) else Claim(*c) for c in out]
        else:
            text = self.claim(ctx) if callable(self.claim) else self.claim
            rows = [Claim(self.key, text, self.where, out.paper_value, out.reproduced_value, out.status,
                          out.explanation)]
        for c in rows:
            if c.status not in self.statuses:
                raise PetlabValueError(
                    f"claim {c.key!r} ({self.module}) gave status {c.status!r}, which its declaration does not "
                    f"allow: {self.statuses}"
                )
        return rows


_REGISTRY: list[ClaimSpec] = []


def _declare(spec: ClaimSpec) -> None:
    bad = [s for s in spec.statuses if s not in STATUSES]
    if not spec.statuses or bad:
        raise PetlabValueError(f"claim {spec.key!r}: statuses must be some of {STATUSES}; got {spec.statuses!r}")
    # a module re-imported (importlib.reload) replaces its declarations instead of adding twice
    _REGISTRY[:] = [s for s in _REGISTRY if not (s.module == spec.module and s.key == spec.key)]
    _REGISTRY.append(spec)


def claim(key: str, *, claim, where: str, statuses=("match", "differs"), module: str | None = None):
    """Declare a function as one claim of the report.

    Parameters
    ----------
    key : str
        The row's key (unique in the report).
    claim : str or callable
        What the paper claims (``claim(ctx)`` when the text names computed numbers).
    where : str
        Where in the paper (an equation label or a section).
    statuses : tuple of str
        The statuses the function's comparison can give (some of :data:`STATUSES`).
    module : str, optional
        The declaring module (default: the function's ``__module__``).

    Returns
    -------
    callable
        The decorator; the function gains a ``spec`` attribute (its :class:`ClaimSpec`).
    """

    def deco(func):
        spec = ClaimSpec(key, claim, where, tuple(statuses), func, module or func.__module__)
        _declare(spec)
        func.spec = spec
        return func

    return deco


def claim_group(key: str, *, statuses=("match", "differs"), module: str | None = None):
    """Declare a function that computes a tight group of rows together.

    The function returns a sequence of :class:`Claim` (or of 7-tuples ``(key, claim, where,
    paper_value, reproduced_value, status, explanation)``), or None.

    Parameters
    ----------
    key : str
        The group's name.
    statuses : tuple of str
        The statuses its rows can have.
    module : str, optional
        The declaring module (default: the function's ``__module__``).

    Returns
    -------
    callable
        The decorator.
    """

    def deco(func):
        spec = ClaimSpec(key, None, None, tuple(statuses), func, module or func.__module__, group=True)
        _declare(spec)
        func.spec = spec
        return func

    return deco


def registered(modules) -> list[ClaimSpec]:
    """The declared claims of ``modules``, in the report's order.

    Parameters
    ----------
    modules : sequence of str
        Names of imported modules (their claims are declared when they are imported).

    Returns
    -------
    list of ClaimSpec
        By module (in the given order), then in the order of definition.
    """
    return [s for m in modules for s in _REGISTRY if s.module == m]
