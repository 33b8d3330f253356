"""Triggering rules: when does agent i broadcast?  Each rule is declared once, as data.

At every sampling instant t_μ (μ ≥ 1) agent i evaluates a local quantity ``δ_i`` and a
threshold, and broadcasts when ``δ_i > threshold_i``.  The paper's threshold is
eq:DecCond / eq:CondDelay, ``σ c₁ z_iᵀPBBᵀPz_i + η``; it is written once, in
:meth:`Strategy.threshold_terms`.

A rule declares ``δ_i`` (and, if it differs from the paper's, its threshold) as a list of
:class:`Term` over a fixed set of named local vectors (:data:`VECTORS`):

``quad(v, Q, c)``
    ``c · vᵀQv`` (``sqnorm(v, M, c)`` is ``c‖Mv‖²``, i.e. ``Q = MᵀM``);
``norm(v, M, c)``
    ``c · ‖Mv‖``;
``const(c)``
    ``c``;
``internal(c)``
    ``c · ξ_i``, where ξ_i is the rule's own per-agent internal variable (threshold only;
    see :class:`Internal`).

Coefficients are scalars or one value per agent.  The simulation core (:mod:`petlab.kernel`)
evaluates the declarations; nothing in the core knows a rule by name, so a user's rule is one
subclass of :class:`Strategy` and runs in the same fast path (and in sweeps) as the built-ins.

Built-in rules (:func:`get_strategy` names):

``theorem2``
    δ_i of eq:kekz (no delays).
``theorem3``
    δ_i of eq:deltadel with δ_di (eq:deltadd) and δ̆_i (eq:deltacur) as printed, the terms in
    z̄_i, Υ, Υ_h and ‖E‖ included.
``theorem3-state``
    The same δ_i keeping only its state-dependent quadratic terms (in z̆_i and e_ii); every
    term that carries the worst-case bound z̄_i is dropped.  Offered because on the paper's
    example the printed constant terms alone exceed η = 10.85 (see the report).
``periodic``
    Every agent broadcasts at every sampling instant (sampled-data baseline).
``zoh`` / ``zoh-theorem2``
    Neighbours' last received values (and the agent's own last broadcast) are held instead of
    propagated by G (the zero-order-hold approach the paper compares with).  They are the
    declarations of ``theorem3-state`` / ``theorem2`` evaluated with the model matrix G
    replaced by I (``Strategy.propagate_models`` is False), not separate formulas.
``continuous``
    Lemma 2's continuous protocol (eq:ContInput): no sampling, no events.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_choice

__all__ = [
    "Strategy",
    "with_dead_time",
    "dead_time_of",
    "Term",
    "Internal",
    "RuleContext",
    "VECTORS",
    "quad",
    "sqnorm",
    "norm",
    "const",
    "internal",
    "Theorem2",
    "Theorem3",
    "Theorem3State",
    "Periodic",
    "ZOH",
    "Continuous",
    "STRATEGY_NAMES",  # noqa: F822 (computed on access: the module's __getattr__)
    "get_strategy",
    "register_strategy",
    "quad_form",
]

#: The local vectors a rule may use, in the order the core forms them (index = position).
VECTORS = {
    "e": "e_ii(t_μ) = y_ii(t_μ) − x_i(t_μ), the own model's error before any reset at t_μ (eq:eii)",
    "z": "z_i = Σ_j a_ij (x_i(t_μ) − y_ji(t_μ)) after this instant's arrivals (eq:zi, eq:zidelay)",
    "z_breve": "z̆_i(t_μ⁻) = Σ_j a_ij (x̆_i(t_μ⁻) − y̆_ji(t_μ⁻)) (eq:zicur, eq:curzidelay, eq:DExiyj)",
    "e_breve": "ĕ_i(t_μ⁻) = y̆_ii(t_μ⁻) − x̆_i(t_μ⁻) (eq:DiscErrors, eq:DExiyj)",
    "e_post": "e_ii(t_μ) after this instant's broadcast (0 for an agent that broadcast); internal variables only",
}
VECTOR_INDEX = {name: k for k, name in enumerate(VECTORS)}
#: Term kinds, in the codes the core uses.
KINDS = ("quad", "norm", "const", "internal")


def quad_form(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``vᵀMv`` over the last axis of ``v``."""
    return np.einsum("...k,kl,...l->...", v, M, v)


@dataclass(frozen=True)
class Term:
    """One additive term of δ_i, of a threshold, or of an internal variable's update.

    Attributes
    ----------
    kind : {"quad", "norm", "const", "internal"}
        ``coefficient·vᵀ matrix v``, ``coefficient·‖matrix v‖``, ``coefficient``, or
        ``coefficient·ξ_i``.
    vector : str or None
        A key of :data:`VECTORS` for ``quad`` and ``norm``.
    matrix : (n, n) ndarray or None
        Q of the quadratic form (``quad``) or the map M (``norm``).
    coefficient : float or (N,) ndarray
        One value, or one per agent.
    """

    kind: str
    vector: str | None = None
    matrix: Any = None
    coefficient: Any = 1.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise PetlabValueError(f"Term.kind must be one of {', '.join(KINDS)}; got {self.kind!r}")
        if self.kind in ("quad", "norm"):
            if self.vector not in VECTORS:
                raise PetlabValueError(
                    f"Term.vector must be one of {', '.join(VECTORS)}; got {self.vector!r}"
                )
            m = np.asarray(self.matrix, dtype=float)
            if m.ndim != 2 or m.shape[0] != m.shape[1] or not np.all(np.isfinite(m)):
                raise PetlabValueError(f"Term.matrix must be a finite square matrix; got shape {m.shape}")
            object.__setattr__(self, "matrix", m)
        c = np.asarray(self.coefficient, dtype=float)
        if c.ndim > 1:
            raise PetlabValueError(f"Term.coefficient must be a number or one value per agent; got shape {c.shape}")
        object.__setattr__(self, "coefficient", c)


def quad(vector: str, Q, coefficient=1.0) -> Term:
    """``coefficient · vᵀ Q v``."""
    return Term("quad", vector, Q, coefficient)


def sqnorm(vector: str, M, coefficient=1.0) -> Term:
    """``coefficient · ‖M v‖²`` (a :func:`quad` term with ``Q = MᵀM``)."""
    M = np.asarray(M, dtype=float)
    return Term("quad", vector, M.T @ M, coefficient)


def norm(vector: str, M, coefficient=1.0) -> Term:
    """``coefficient · ‖M v‖``."""
    return Term("norm", vector, M, coefficient)


def const(coefficient) -> Term:
    """A state-independent term (a number, or one per agent)."""
    return Term("const", None, None, coefficient)


def internal(coefficient=1.0) -> Term:
    """``coefficient · ξ_i``: the rule's internal variable (thresholds only)."""
    return Term("internal", None, None, coefficient)


@dataclass(frozen=True)
class Internal:
    """A per-agent internal variable ξ_i carried by the simulator (dynamic triggering rules).

    ``ξ_i(t_0) = initial`` and, after the broadcasts of every instant t_μ (μ ≥ 0),
    ``ξ_i(t_{μ+1}) = decay · ξ_i(t_μ) + Σ_k forcing_k``, the forcing terms evaluated at t_μ
    (``e_post`` is the error after this instant's reset).  A threshold uses ξ_i through an
    :func:`internal` term.
    """

    initial: Any
    decay: float
    forcing: tuple


@dataclass
class RuleContext:
    """What a rule may use to declare its terms: the design, the run's parameters, the graph.

    ``G`` is the model matrix: ``e^{Ah}`` for model-based rules, ``I`` when
    ``Strategy.propagate_models`` is False (zero-order hold).  ``p`` is the delay bound in
    sampling periods, ``⌈d/h⌉``.  :meth:`theorem3_constants` evaluates Theorem 3's constants
    (``Υ``, ``z̄_i``, …) on request.
    """

    system: Any
    x0: np.ndarray
    h: float
    eta: float
    sigma: float
    b: float
    delay_bound: float
    p: int
    G: np.ndarray
    lambda_bar: float
    _k3: Any = field(default=None, repr=False)
    _k3_strict: bool | None = field(default=None, repr=False)

    @property
    def PBBP(self) -> np.ndarray:
        return self.system.PBBP

    @property
    def c(self) -> float:
        return self.system.c

    @property
    def c1(self) -> float:
        return self.system.c1

    @property
    def N(self) -> int:
        return self.system.N

    @property
    def n(self) -> int:
        return self.system.n

    @property
    def N_i(self) -> np.ndarray:
        return self.system.graph.neighbor_counts.astype(float)

    def require_delay_bound(self, rule: str) -> None:
        """Theorem 3's rules need ``p = ⌈d/h⌉ ≥ 1``."""
        if self.p < 1:
            raise PetlabValueError(
                f"the {rule} rule (Theorem 3) needs delay_bound >= sampling_period (p = d/h >= 1); got "
                f"d = {self.delay_bound:g}, h = {self.h:g} (use the theorem2 strategy for negligible delays)"
            )

    def theorem3_constants(self, strict: bool = True):
        """:func:`petlab.bounds.theorem3_constants` for this run (cached)."""
        if self._k3 is None or self._k3_strict != strict:
            from .bounds import theorem3_constants

            self._k3 = theorem3_constants(self.system, self.x0, self.h, self.delay_bound, self.b, self.eta,
                                          strict=strict)
            self._k3_strict = strict
        return self._k3


class Strategy:
    """Base class of a triggering rule.  Subclass it and implement :meth:`delta_terms`.

    Attributes
    ----------
    name : str
        The rule's name (results, files, tables).
    propagate_models : bool
        True: models follow ``y ← G y`` (eq:models, eq:yii, eq:yij); False: held values (ZOH).
    always : bool
        Broadcast at every sampling instant whatever δ_i (the periodic baseline).
    continuous : bool
        Not a sampled rule: Lemma 2's continuous protocol.
    depends_on_x0 : bool
        The declared terms depend on the initial state (through ``V(0)``), so runs with
        different initial states need their own coefficients.
    dead_time : int
        Sampling periods after a broadcast during which the agent does not broadcast again
        (0: none, the paper's rules).  With a dead time of at least the longest delay in steps
        (p = ⌈d/h⌉) an agent never fires while its previous message is in flight, which the
        certificate with delays (:mod:`petlab.certificates`) needs; set it with
        ``"name:dead_time=7"`` or :func:`with_dead_time`.  A deviation from the paper.
    sigma_limit : float or None
        The rule is defined for ``0 < σ < sigma_limit`` only (None: every σ > 0, as the paper's rules, whose
        thresholds eq:DecCond and eq:CondDelay are defined for any σ; Theorems 2 and 3 state their guarantee for
        σ < 1, which is a property of the theorems, not of the rules).  :func:`petlab.simulate` refuses a σ beyond
        it with the rule's name.

    Examples
    --------
    The static relative-threshold rule of periodic event-triggered control
    (broadcast when ``‖e_ii‖² > σ‖z_i‖²``):

    >>> import numpy as np
    >>> from petlab.strategies import Strategy, quad
    >>> class Relative(Strategy):
    ...     name = "relative"
    ...     def delta_terms(self, ctx):
    ...         return [quad("e", np.eye(ctx.n))]
    ...     def threshold_terms(self, ctx):
    ...         return [quad("z", np.eye(ctx.n), ctx.sigma)]
    """

    name = "base"
    propagate_models = True
    always = False
    continuous = False
    depends_on_x0 = False
    dead_time = 0
    sigma_limit = None

    def delta_terms(self, ctx: RuleContext) -> list:
        """The terms of δ_i.

        Parameters
        ----------
        ctx : RuleContext
            The design, the run's parameters and the graph.

        Returns
        -------
        list of Term
            Their sum is δ_i.
        """
        raise NotImplementedError(f"strategy {self.name!r} declares no delta_terms")

    def threshold_terms(self, ctx: RuleContext) -> list:
        """``σ c₁ z_iᵀPBBᵀPz_i + η`` (eq:DecCond, eq:CondDelay).

        Parameters
        ----------
        ctx : RuleContext
            The design, the run's parameters and the graph.

        Returns
        -------
        list of Term
            Their sum is the threshold; agent i broadcasts when δ_i exceeds it.
        """
        return [quad("z", ctx.PBBP, ctx.sigma * ctx.c1), const(ctx.eta)]

    def internal(self, ctx: RuleContext) -> Internal | None:
        """The rule's internal variable, or None (static rules).

        Parameters
        ----------
        ctx : RuleContext
            The design, the run's parameters and the graph.

        Returns
        -------
        Internal or None
            None for a static rule (the default).
        """
        return None

    def describe(self) -> dict:
        """The rule's name and options, as plain data (results and files record it).

        Returns
        -------
        dict
            ``{"name": ...}`` and any options.
        """
        return {"name": self.name}

    def __repr__(self) -> str:
        dead = dead_time_of(self)
        return f"<strategy {self.name}" + (f", dead time {dead} steps>" if dead else ">")


def sigma_limits(strategy) -> dict:
    """The limits of σ a rule is defined for, as keyword arguments of the one validator (``as_scalar``).

    Parameters
    ----------
    strategy : Strategy
        A rule (its ``Strategy.sigma_limit``).

    Returns
    -------
    dict
        ``low=0, low_open=True`` and, for a rule with a limit, ``high`` and ``high_open=True``.
    """
    limit = strategy.sigma_limit
    if limit is None:
        return {"low": 0, "low_open": True}
    return {"low": 0, "low_open": True, "high": float(limit), "high_open": True}


def dead_time_of(strategy) -> int:
    """The rule's dead time in sampling periods (its ``dead_time``), checked: an integer ≥ 0.

    Parameters
    ----------
    strategy : Strategy
        A rule.

    Returns
    -------
    int
    """
    from ._validate import as_int

    return as_int(f"strategy {strategy.name!r} dead_time", getattr(strategy, "dead_time", 0), low=0)


def with_dead_time(strategy, steps: int) -> "Strategy":
    """A copy of ``strategy`` that does not broadcast within ``steps`` sampling periods of its last broadcast.

    At instant μ agent i fires iff its trigger holds (eq:DecCond / eq:CondDelay) **and**
    ``μ − μ_last ≥ steps`` (μ_last its last broadcast, the initial exchange at μ = 0 included).
    A deviation from the paper, which has none: with ``steps ≥ p = ⌈d/h⌉`` no message of an
    agent is in flight when it broadcasts again (:mod:`petlab.certificates`).

    Parameters
    ----------
    strategy : str or Strategy
        A rule (a name, ``"name:options"``, or an instance).
    steps : int
        The dead time, ≥ 0 (0: the rule itself).

    Returns
    -------
    Strategy

    Examples
    --------
    >>> from petlab.strategies import with_dead_time
    >>> with_dead_time("theorem2", 7)
    <strategy theorem2, dead time 7 steps>
    """
    import copy

    from ._validate import as_int

    out = copy.copy(get_strategy(strategy))
    out.dead_time = as_int("steps", steps, low=0)
    return out


class Theorem2(Strategy):
    """δ_i of eq:kekz (Theorem 2, no delays).

    Agent i broadcasts when δ_i exceeds the threshold of eq:DecCond, where::

        δ_i = cN_i(b(N−1) + (3N−1)/b) e_iᵀPBBᵀPe_i + c₁(1+2bN_i) z̆_iᵀPBBᵀPz̆_i
              + cN_i((N+1)/b + 3b(N−1)) ĕ_iᵀPBBᵀPĕ_i

    Examples
    --------
    The paper's example without delays, for 0.2 s:

    >>> import petlab
    >>> cfg = petlab.load_paper_example()
    >>> res = petlab.simulate(cfg.system(), cfg.x0, sampling_period=0.002, horizon=0.2, eta=10.85,
    ...                       strategy=petlab.Theorem2())
    >>> res.broadcast_counts.tolist()
    [1, 2, 3, 2]
    """

    name = "theorem2"

    def delta_terms(self, ctx):
        N, Ni, b, c, c1, M = ctx.N, ctx.N_i, ctx.b, ctx.c, ctx.c1, ctx.PBBP
        return [
            quad("e", M, c * Ni * (b * (N - 1) + (3 * N - 1) / b)),
            quad("z_breve", M, c1 * (1 + 2 * b * Ni)),
            quad("e_breve", M, c * Ni * ((N + 1) / b + 3 * b * (N - 1))),
        ]


class Theorem3(Strategy):
    """δ_i of eq:deltadel, ``c₁(1+b)² z̆_iᵀPBBᵀPz̆_i + δ_di + δ̆_i``, as printed.

    Agent i broadcasts when δ_i exceeds the threshold of eq:CondDelay, where::

        δ_di = c₁(1+1/b)λ̄ [‖G^p e_ii‖² + 2‖G^p e_ii‖Υz̄_i + (Υz̄_i)²]                     (eq:deltadd)
        δ̆_i  = c₁(1+b)(1+1/b)λ̄ [‖(G−I)G^{p−1}e_ii‖² + 2‖(G−I)G^{p−1}e_ii‖Kz̄_i + (Kz̄_i)²]  (eq:deltacur)

    with ``K = ‖G−I‖Υ_h + ‖E‖``; the constant parts are
    :meth:`petlab.bounds.Theorem3Constants.constant_terms`.

    Examples
    --------
    The paper's example with its delays, for 0.2 s (100 sampling periods): the constant terms
    alone exceed η = 10.85, so every agent broadcasts at every instant (and at t = 0):

    >>> import petlab
    >>> cfg = petlab.load_paper_example()
    >>> res = petlab.simulate(cfg.system(), cfg.x0, sampling_period=0.002, horizon=0.2, eta=10.85,
    ...                       strategy=petlab.Theorem3(), delays=[0.010, 0.012, 0.014], delay_bound=0.014)
    >>> res.broadcast_counts.tolist()
    [101, 101, 101, 101]
    """

    name = "theorem3"
    include_constants = True
    depends_on_x0 = True

    def delta_terms(self, ctx):
        ctx.require_delay_bound(self.name)
        b, c1, lb, G, p = ctx.b, ctx.c1, ctx.lambda_bar, ctx.G, ctx.p
        from .bounds import delay_matrices

        Gp, GmIGp1 = delay_matrices(G, p, ctx.delay_bound)
        kd, kc = c1 * (1 + 1 / b) * lb, c1 * (1 + b) * (1 + 1 / b) * lb
        terms = [quad("z_breve", ctx.PBBP, c1 * (1 + b) ** 2), sqnorm("e", Gp, kd), sqnorm("e", GmIGp1, kc)]
        if self.include_constants:
            k = ctx.theorem3_constants(strict=True)
            terms += [norm("e", Gp, kd * 2 * k.Upsilon.value * k.zbar), norm("e", GmIGp1, kc * 2 * k.K * k.zbar),
                      const(k.constant_terms(c1))]
        return terms


class Theorem3State(Theorem3):
    """eq:deltadel keeping only the quadratic terms in z̆_i and e_ii (no term with z̄_i).

    Examples
    --------
    The paper's example with its delays, for 0.2 s:

    >>> import petlab
    >>> cfg = petlab.load_paper_example()
    >>> res = petlab.simulate(cfg.system(), cfg.x0, sampling_period=0.002, horizon=0.2, eta=10.85,
    ...                       strategy=petlab.Theorem3State(), delays=[0.010, 0.012, 0.014],
    ...                       delay_bound=0.014)
    >>> res.broadcast_counts.tolist()
    [1, 1, 2, 2]
    """

    name = "theorem3-state"
    include_constants = False
    depends_on_x0 = False


class Periodic(Strategy):
    """Every agent broadcasts at every sampling instant (sampled-data approach)."""

    name = "periodic"
    always = True

    def delta_terms(self, ctx):
        return []


class ZOH(Strategy):
    """Zero-order hold of received values: the ``base`` rule with the model matrix G = I.

    With held values ``y̆ = 0`` and ``G^p e = e``, so ``theorem3-state`` becomes
    ``c₁(1+b)² z̆ᵀPBBᵀPz̆ + c₁(1+1/b)λ̄‖e‖²`` (the ``(G−I)`` term vanishes).  For single
    integrators (A = 0) G = I and this coincides with the model-based rule, as the paper
    remarks in Section II.

    Parameters
    ----------
    base : {"theorem3-state", "theorem2"}
        The rule whose declaration is evaluated with G = I.

    Attributes
    ----------
    base : Strategy
        The base rule (:class:`Theorem3State` or :class:`Theorem2`).
    name : str
        ``"zoh"`` or ``"zoh-theorem2"``.
    """

    propagate_models = False

    def __init__(self, base: str = "theorem3-state"):
        base = as_choice("zoh base strategy", base, ("theorem3-state", "theorem2"))
        self.base = Theorem3State() if base == "theorem3-state" else Theorem2()
        self.name = "zoh" if base == "theorem3-state" else "zoh-theorem2"

    def delta_terms(self, ctx):
        return self.base.delta_terms(ctx)  # ctx.G is I: the core builds it from propagate_models

    def describe(self):
        """The rule's name and its base rule's name.

        Returns
        -------
        dict
            ``{"name": ..., "base": ...}``.
        """
        return {"name": self.name, "base": self.base.name}


class Continuous(Strategy):
    """Lemma 2's continuous protocol eq:ContInput (ideal continuous communication)."""

    name = "continuous"
    continuous = True


_REGISTRY = {
    "theorem2": Theorem2,
    "theorem3": Theorem3,
    "theorem3-state": Theorem3State,
    "periodic": Periodic,
    "zoh": lambda: ZOH("theorem3-state"),
    "zoh-theorem2": lambda: ZOH("theorem2"),
    "continuous": Continuous,
}

#: Modules that register rules of their own (:func:`register_strategy`) when imported; they build on this
#: module, so it imports them by name on the first look-up of a rule (:func:`get_strategy`,
#: ``STRATEGY_NAMES``), never at its own import (no import circle).
RULE_MODULES = ("petlab.literature",)
_rule_modules_loaded: list = []
_names: list = [()]


def _registry() -> dict:
    """The registry, with the rules of :data:`RULE_MODULES` registered."""
    if not _rule_modules_loaded:
        import importlib

        _rule_modules_loaded.append(True)  # first: a rule module's import calls register_strategy
        for module in RULE_MODULES:
            importlib.import_module(module)
    return _REGISTRY


def __getattr__(name: str):
    # STRATEGY_NAMES, every strategy name the simulator, the CLI and TOML files accept, is computed on access
    # (so that it includes the rules of RULE_MODULES and any registered since)
    if name == "STRATEGY_NAMES":
        names = tuple(_registry())
        if names != _names[0]:  # the same tuple object while no rule is registered (``a is b`` holds)
            _names[0] = names
        return _names[0]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def register_strategy(name: str, factory) -> None:
    """Make ``factory(**options)`` available as ``name`` to :func:`get_strategy`.

    And so to TOML files, sweeps and the CLI.  Names with options are written
    ``"name:key=value,key=value"``; an existing name is replaced.

    Parameters
    ----------
    name : str
        Non-empty, without ``:`` or ``,``.
    factory : callable
        Called with the options as keyword arguments (numbers); returns a :class:`Strategy`
        (a Strategy subclass is such a factory).

    Raises
    ------
    PetlabValueError
        When ``name`` is not a non-empty string without ``:`` or ``,``.
    """
    if not isinstance(name, str) or not name or ":" in name or "," in name:
        raise PetlabValueError(f"a strategy name must be a non-empty string without ':' or ','; got {name!r}")
    _registry()  # the rule modules first, so that a user's rule of the same name replaces theirs, not the reverse
    _REGISTRY[name] = factory


def _parse_spec(spec: str) -> tuple[str, dict]:
    """``"name:key=value,…"`` → (name, {key: float(value)})."""
    name, _, rest = spec.partition(":")
    options = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = item.partition("=")
        try:
            if not eq:
                raise ValueError
            options[key.strip()] = float(value)
        except ValueError:
            raise PetlabValueError(
                f"strategy options must be written key=number, as in 'name:theta=2,lam=0.5'; got {item!r} in {spec!r}"
            ) from None
    return name.strip(), options


def get_strategy(strategy, label: str = "strategy") -> Strategy:
    """A :class:`Strategy` from its name, a Strategy subclass, or a Strategy instance.

    Parameters
    ----------
    strategy : str, Strategy subclass or Strategy
        A name of :data:`STRATEGY_NAMES` (or registered by :func:`register_strategy`),
        optionally with options, ``"name:key=value,…"``; a subclass is instantiated without
        arguments; an instance is returned as it is.
    label : str
        The parameter's name in error messages.

    Returns
    -------
    Strategy

    Raises
    ------
    PetlabTypeError
        When ``strategy`` is none of these.
    PetlabValueError
        An unknown name, malformed options, or options the rule does not take.

    Examples
    --------
    >>> from petlab.strategies import get_strategy
    >>> get_strategy("zoh").describe()
    {'name': 'zoh', 'base': 'theorem3-state'}
    """
    if isinstance(strategy, Strategy):
        return strategy
    if isinstance(strategy, type) and issubclass(strategy, Strategy):
        return strategy()
    if not isinstance(strategy, str):
        raise PetlabTypeError(
            f"strategy must be a name ({', '.join(_registry())}) or a petlab.Strategy; got {type(strategy).__name__}"
        )
    name, options = _parse_spec(strategy)
    registry = _registry()
    factory = registry[as_choice(label, name, tuple(registry))]
    dead = options.pop("dead_time", None)  # every rule takes it (Strategy.dead_time)
    try:
        out = factory(**options)
    except TypeError as exc:
        raise PetlabValueError(f"strategy {name!r} does not take the options {sorted(options)}: {exc}") from None
    if dead is not None:
        if dead != int(dead) or dead < 0:
            raise PetlabValueError(f"{label} option dead_time must be a whole number of sampling periods >= 0; "
                                   f"got {dead:g} in {strategy!r}")
        out = with_dead_time(out, int(dead))
    return out
