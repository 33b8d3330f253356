"""The event-triggering rules of the literature, each one :class:`~petlab.strategies.Strategy` subclass.

The paper (Section I) positions its model-based periodic event-triggered rule against
periodic event-triggered control (PETC, ``Heemels13periodic``), against event-triggered
consensus with a zero-order hold of the neighbours' values (``LiuHill12``, ``Zhu14``) and
against the single-integrator rule of ``Dimarogonas12``.  This module writes those rules, and
Girard's dynamic triggering mechanism (one internal variable per agent), over the one
simulation core, so that they run in the same kernel, against the same delays and losses, as
the paper's ``theorem2`` / ``theorem3-state`` / ``zoh`` / ``periodic``.

Where each rule comes from, and how sure that is
------------------------------------------------
The publications' texts were not reachable where this module was written (abstracts and
public reproductions were); :data:`SOURCES` says, per rule, what was read (with its address)
and what is recalled.  Every published form below is marked **as recalled, not checked against
the text** unless it says where it was read; no equation number of a publication is quoted,
because none could be checked.  The reproduction report lists :data:`SOURCES` among its
assumptions.

Common notation, and where it deviates from every published form
-----------------------------------------------------------------
All rules are evaluated at the sampling instants ``t_μ = μh`` only (the sampled, "periodic
event-triggered" form), with the vectors of :data:`petlab.strategies.VECTORS`:

``e = e_ii(t_μ) = y_ii(t_μ) − x_i(t_μ)``
    the agent's own error: with held values (``propagate_models = False``) ``y_ii`` is the
    last broadcast value ``x_i(t_k^i)``, so ``e = x_i(t_k^i) − x_i(t_μ)``, the published
    measurement error up to its sign;
``z = z_i(t_μ) = Σ_j a_ij (x_i(t_μ) − y_ji(t_μ))``
    with the agent's *current* state and the neighbours' held (or modelled) values.  The
    published consensus rules write ``ẑ_i = Σ_j a_ij (x̂_i − x̂_j)`` with the agent's own
    *broadcast* value as well; here the controller is the paper's eq:newinputs,
    ``u_i = c₁F Σ_j (x_i − y_ji)`` (the agent knows its own state), so ``z_i`` is the
    quantity the controller actually uses.  This is the one deviation shared by every rule.
    It cannot be removed by declaring other terms: ``ẑ_i = z_i + N_i e_ii`` needs the cross
    term ``z_iᵀe_ii`` in ``‖ẑ_i‖²``, and a declared term is a form in one vector; and the input
    is the kernel's, not the rule's.  So the variant "ẑ_i from broadcast values with the
    published input ``u_i = −ẑ_i``" is not offered (it would need a change of the kernel).

The input is always the paper's eq:newinputs with its design (``F = −BᵀP``, eq:LMI, and
``c₁ = 2c``), not each publication's own gain; delays enter through the core's message
links (eq:yij_prop) exactly as for the paper's rules, although none of these rules was
designed for delays.

Names registered with :func:`petlab.strategies.register_strategy` (knobs as options,
``"name:key=value,…"``):

``relative``
    :class:`RelativeThreshold`: the consensus analogue of the relative rule of periodic
    event-triggered control (Heemels, Donkers & Teel 2013 [HDT13]_, whose rule is for one loop
    and the plant state), knob σ, option ``eta`` (a constant added to the threshold, 0 by
    default).
``dfj``
    :class:`DimarogonasSingleIntegrator` (Dimarogonas, Frazzoli & Johansson 2012 [DFJ12]_), knob σ,
    option ``a`` (one for all agents); single integrators only.
``zoh-exp``
    :class:`ExponentialThresholdZOH` (Zhu, Jiang & Feng 2014 [ZJF14]_), knob ``c₀ = η`` (the run's
    ``eta``), options ``alpha``, ``rel``; ``models=1`` is the form [ZJF14] use as recalled
    (neighbours' states propagated by ``e^{A(t − t_k)}``), ``models=0`` holds them.  The mixed
    threshold of option ``rel`` is the form attributed to Liu, Hill & Liu [LH12]_, which could not
    be established.
``dynamic``
    :class:`DynamicThreshold`: Girard's dynamic triggering mechanism (Girard 2015 [G15]_) over
    the static part of ``relative``, per agent; knobs σ, ``theta``, ``lam``, ``xi0``.  It is
    not the multi-agent rule of Yi, Liu, Dimarogonas & Johansson 2019 [YLDJ19]_, whose static
    part is a sum over edges (see the class).

Every rule takes ``models=1`` to propagate the held values with ``G = e^{Ah}`` as the paper
does (eq:models), so that the effect of the trigger and the effect of the models can be
told apart; the name then gains ``-model``.

References
----------
.. [HDT13] W. P. M. H. Heemels, M. C. F. Donkers, A. R. Teel, "Periodic event-triggered control
   for linear systems", IEEE Trans. Automatic Control 58(4), 847-861, 2013.
.. [DFJ12] D. V. Dimarogonas, E. Frazzoli, K. H. Johansson, "Distributed event-triggered control
   for multi-agent systems", IEEE Trans. Automatic Control 57(5), 1291-1297, 2012.
.. [ZJF14] W. Zhu, Z.-P. Jiang, G. Feng, "Event-based consensus of multi-agent systems with
   general linear models", Automatica 50(2), 552-558, 2014.
.. [LH12] T. Liu, D. J. Hill, B. Liu, "Synchronization of dynamical networks with distributed
   event-based communication", Proc. 51st IEEE CDC, 2012 (the paper's ``LiuHill12``).
.. [G15] A. Girard, "Dynamic triggering mechanisms for event-triggered control", IEEE Trans.
   Automatic Control 60(7), 1992-1997, 2015 (full version: arXiv:1301.2182).
.. [YLDJ19] X. Yi, K. Liu, D. V. Dimarogonas, K. H. Johansson, "Dynamic event-triggered and
   self-triggered control for multi-agent systems", IEEE Trans. Automatic Control 64(8),
   3300-3307, 2019.
"""

from __future__ import annotations

import numpy as np

from ._validate import PetlabValueError, as_scalar
from .strategies import Internal, Strategy, const, internal, norm, quad, register_strategy

__all__ = [
    "RelativeThreshold",
    "DimarogonasSingleIntegrator",
    "ExponentialThresholdZOH",
    "DynamicThreshold",
    "LITERATURE_RULES",
    "SOURCES",
]


class _Literature(Strategy):
    """Held neighbour values as published (``models=0``), or the paper's models (``models=1``)."""

    base_name = "literature"
    propagate_models = False

    def __init__(self, models=0):
        if models not in (0, 1, False, True):
            raise PetlabValueError(
                f"option models of the {self.base_name} rule must be 0 (held values, as published) or 1 "
                f"(the paper's models y ← e^(Ah) y); got {models!r}"
            )
        self.propagate_models = bool(models)
        self.name = self.base_name + ("-model" if self.propagate_models else "")

    def options(self) -> dict:
        """The rule's options (what ``"name:key=value,…"`` sets)."""
        return {"models": int(self.propagate_models)}

    def describe(self) -> dict:
        return {"name": self.name, **self.options()}


class RelativeThreshold(_Literature):
    """The consensus analogue of the relative rule of periodic event-triggered control [HDT13].

    Published form [HDT13] (as recalled, not checked against the text): one control loop; at
    every sampling instant ``t_k = kh`` the controller transmits when a quadratic triggering
    function of ``ξ = (x, x̂)`` is positive, ``ξ(t_k)ᵀQξ(t_k) > 0``; the relative choice of
    the form is ``‖x̂(t_k) − x(t_k)‖ > σ_HDT ‖x(t_k)‖``, with ``x̂`` the last transmitted value
    held between transmissions.  It is a rule for one plant state, not for consensus.

    Implemented (our consensus analogue, in our notation)::

        δ_i = ‖e_ii‖²,   threshold_i = σ ‖z_i‖² + η_rel      (broadcast when δ_i > threshold_i)

    Deviations: the plant state ``x`` is replaced by the local disagreement ``z_i`` (see the
    module notes for ``z_i``); the inequality is squared, so ``σ = σ_HDT²``.  σ is the option
    ``sigma`` when given (any σ > 0: no σ is bounded a priori, stability is checked
    afterwards), else the run's ``sigma`` (any σ > 0 too).  ``η_rel`` is the option ``eta``
    (≥ 0, 0 by default: the purely relative rule); the run's ``eta`` is not used.
    """

    base_name = "relative"

    def __init__(self, sigma=None, eta=0.0, models=0):
        super().__init__(models)
        self.sigma = None if sigma is None else as_scalar("option sigma of the relative rule", sigma, low=0,
                                                          low_open=True)
        self.eta = as_scalar("option eta of the relative rule", eta, low=0)

    def options(self):
        return {**super().options(), **({} if self.sigma is None else {"sigma": self.sigma}),
                **({"eta": self.eta} if self.eta > 0 else {})}

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        terms = [quad("z", np.eye(ctx.n), ctx.sigma if self.sigma is None else self.sigma)]
        return terms + [const(self.eta)] if self.eta > 0 else terms


class DimarogonasSingleIntegrator(_Literature):
    """The distributed event-triggered rule of Dimarogonas, Frazzoli & Johansson [DFJ12].

    Published form (single integrators ``ẋ_i = u_i``, ``u_i = −ẑ_i``,
    ``ẑ_i = Σ_j (x̂_i − x̂_j)``, ``e_i = x̂_i − x_i``), as recalled, not checked against the
    text (the abstract of the conference version, Dimarogonas & Johansson, CDC 2009, was read:
    the update depends "on the ratio of a certain measurement error with respect to the norm
    of a function of the state"): agent i broadcasts when
    ``f_i = ‖e_i‖² − σ_i a(1 − a|N_i|)/|N_i| · ‖ẑ_i‖² > 0``, with ``0 < σ_i < 1`` and **one**
    ``a`` for all agents, ``0 < a < 1/max_i |N_i|``: the proof bounds the terms ``e_j²`` with
    the weights ``|N_j|/(2a)``, which adds up only with a common ``a``.

    Implemented (evaluated at the sampling instants)::

        δ_i = ‖e_ii‖²,   threshold_i = σ a (1 − a N_i) / N_i · ‖z_i‖²

    with σ the run's ``sigma`` and ``a`` the option (one number), by default
    ``a = 1/(2 max_i N_i)``, the largest ``a(1 − a max_i N_i)`` over the admissible ``a``.

    Deviations: ``z_i`` with the agent's current state instead of ``ẑ_i`` with its broadcast
    one, and the input eq:newinputs, ``u_i = −c₁BᵀP Σ_j (x_i − y_ji)`` (a positive gain times
    ``−z_i`` for ``B = I``) instead of ``u_i = −ẑ_i``; the module notes say why the published
    ``ẑ_i`` cannot be declared.  For single integrators ``G = I``, so held values and the
    paper's models coincide (Section II of the paper).

    Raises
    ------
    PetlabValueError
        When the system is not a single integrator (``A = 0``, ``B`` square and invertible), or
        when ``a`` is not in ``(0, 1/max N_i)``.
    """

    base_name = "dfj"

    def __init__(self, a=None, models=0):
        super().__init__(models)
        self.a = None if a is None else as_scalar("option a of the dfj rule", a, low=0, low_open=True)

    def options(self):
        return {**super().options(), **({} if self.a is None else {"a": self.a})}

    def _check(self, ctx) -> float:
        A, B = ctx.system.A, ctx.system.B
        if np.any(A != 0) or B.shape[0] != B.shape[1] or np.linalg.matrix_rank(B) < B.shape[0]:
            raise PetlabValueError(
                "the dfj rule (Dimarogonas, Frazzoli & Johansson 2012) is for single integrators "
                f"ẋ_i = B u_i with A = 0 and B square and invertible; got A with largest |entry| "
                f"{np.abs(A).max():.3g} and B of shape {B.shape} (use 'relative' or 'zoh-exp' for general linear agents)"
            )
        Ni = ctx.N_i
        if self.a is None:
            return 1.0 / (2.0 * Ni.max())  # one a for all agents (the proof needs a common a)
        if self.a * Ni.max() >= 1.0:
            raise PetlabValueError(
                f"option a of the dfj rule must satisfy 0 < a < 1/max_i |N_i| = {1 / Ni.max():.6g} (one a for all "
                f"agents); got a = {self.a:g}"
            )
        return self.a

    def delta_terms(self, ctx):
        self._check(ctx)
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        a, Ni = self._check(ctx), ctx.N_i
        return [quad("z", np.eye(ctx.n), ctx.sigma * a * (1.0 - a * Ni) / Ni)]


class ExponentialThresholdZOH(_Literature):
    """Event-triggered consensus of general linear agents with a state-independent threshold [ZJF14].

    Published form [ZJF14] (as recalled, not checked against the text): agent i keeps an
    estimate of its own and its neighbours' states from their last broadcasts *propagated by
    the agents' model*, ``x̂_j(t) = e^{A(t − t_k^j)} x_j(t_k^j)``, and broadcasts when its
    measurement error exceeds a state-independent, exponentially decaying threshold,
    ``‖e_i(t)‖ > c₀ e^{−αt}`` (``c₀ > 0``, α below the closed loop's convergence rate).  If
    that is so, the faithful setting is ``zoh-exp:models=1`` (the comparison runs both it and
    the held values ``models=0``, which the paper's Section I attributes to ``Zhu14`` and
    ``LiuHill12``).  A relative part, ``‖e_i‖ > σ_z‖z_i‖ + c₀e^{−αt}`` (option ``rel = σ_z``,
    0 by default), is offered as the mixed threshold attributed to [LH12]; that form could not
    be established at all and is not claimed as theirs.

    Implemented (evaluated at the sampling instants)::

        δ_i = ‖e_ii‖,   threshold_i = rel · ‖z_i‖ + ξ_i,   ξ_i(t_μ) = c₀ e^{−α t_μ}

    with ``c₀`` the run's η (so a batch of η is a batch of c₀), and the time-varying part
    carried as an internal variable with decay ``e^{−αh}`` and a zero forcing.

    Deviations: evaluated every h, not continuously; ``z_i`` uses the current state (module
    notes); the published papers' own gains and their bound on α are not imposed (α is a
    knob here); with ``models=1`` the models are the paper's (eq:models, ``y ← e^{Ah} y`` at
    the samples), which equal ``e^{A(t − t_k)}x_j(t_k)`` at every sample.
    """

    base_name = "zoh-exp"

    def __init__(self, alpha=0.5, rel=0.0, models=0):
        super().__init__(models)
        self.alpha = as_scalar("option alpha of the zoh-exp rule", alpha, low=0)
        self.rel = as_scalar("option rel of the zoh-exp rule", rel, low=0)

    def options(self):
        return {**super().options(), "alpha": self.alpha, "rel": self.rel}

    def delta_terms(self, ctx):
        return [norm("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        terms = [internal(1.0)]
        return terms + [norm("z", np.eye(ctx.n), self.rel)] if self.rel > 0 else terms

    def internal(self, ctx):
        # a zero forcing term: the kernel advances ξ only for an Internal that declares forcing terms
        return Internal(initial=ctx.eta, decay=float(np.exp(-self.alpha * ctx.h)), forcing=(const(0.0),))


class DynamicThreshold(_Literature):
    """Girard's dynamic triggering mechanism [G15], per agent, over the static part of ``relative``.

    Published form [G15] (the abstract of arXiv:1301.2182 was read: "an internal dynamic
    variable" added to the triggering mechanism; the equations as recalled, not checked against
    the text): to a static rule ``σα(‖x‖) − γ(‖e‖) ≥ 0`` add an internal variable ``η`` with
    ``η̇ = −β(η) + σα(‖x‖) − γ(‖e‖)``, ``η(0) ≥ 0``, and transmit when
    ``η + θ(σα(‖x‖) − γ(‖e‖)) < 0``.

    Implemented (per agent, at the sampling instants, with the static part of
    :class:`RelativeThreshold`, ``α(s) = γ(s) = s²`` and ``β(ξ) = λξ``)::

        δ_i = ‖e_ii‖²,   threshold_i = σ‖z_i‖² + ξ_i / θ
        ξ_i(t_{μ+1}) = e^{−λh} ξ_i(t_μ) + φ (σ‖z_i(t_μ)‖² − ‖e_ii(t_μ⁺)‖²),   ξ_i(0) = xi0 ≥ 0

    with ``φ = (1 − e^{−λh})/λ`` (``h`` when λ = 0): the internal ODE integrated exactly
    over one period with its forcing held at the sample (``e_ii(t_μ⁺)`` is the error after
    this instant's broadcast, 0 for an agent that broadcast).  σ is the run's ``sigma``.
    ``xi0 = 0`` is admissible for Girard (``η(0) ≥ 0``).

    Not Yi et al. [YLDJ19]: their multi-agent rule (as recalled, and as a public reproduction
    writes it) has the static part ``σ_i/(4|N_i|) Σ_j a_ij ‖x̂_i − x̂_j‖²``, a sum over edges of
    broadcast values, and needs ``χ_i(0) > 0``; a sum of squares over edges is not a form in one
    of the kernel's vectors, so it cannot be declared without changing the kernel.

    Deviations: sampled form; the static part is the relative rule for general linear agents
    (Euclidean norms) rather than a single-integrator weighting; ``z_i`` as in the module
    notes.  A larger θ gives the static rule back (θ → ∞); ``ξ_i ≥ 0`` at every sample needs
    ``θ ≥ (e^{λh} − 1)/λ`` (since then ``e^{−λh} − φ/θ ≥ 0``), which is checked.
    """

    base_name = "dynamic"

    def __init__(self, theta=1.0, lam=1.0, xi0=0.0, models=0):
        super().__init__(models)
        self.theta = as_scalar("option theta of the dynamic rule", theta, low=0, low_open=True)
        self.lam = as_scalar("option lam of the dynamic rule", lam, low=0)
        self.xi0 = as_scalar("option xi0 of the dynamic rule", xi0, low=0)

    def options(self):
        return {**super().options(), "theta": self.theta, "lam": self.lam, "xi0": self.xi0}

    def _phi(self, h: float) -> float:
        return h if self.lam == 0 else float(-np.expm1(-self.lam * h) / self.lam)

    def delta_terms(self, ctx):
        need = ctx.h if self.lam == 0 else float(np.expm1(self.lam * ctx.h) / self.lam)
        if self.theta < need * (1 - 1e-12):
            raise PetlabValueError(
                f"option theta of the dynamic rule must be >= (e^(lam h) - 1)/lam = {need:.6g} for this h and lam, "
                f"so that the internal variable stays >= 0 (Girard 2015); got theta = {self.theta:g}"
            )
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        return [quad("z", np.eye(ctx.n), ctx.sigma), internal(1.0 / self.theta)]

    def internal(self, ctx):
        I, phi = np.eye(ctx.n), self._phi(ctx.h)
        return Internal(initial=self.xi0, decay=float(np.exp(-self.lam * ctx.h)),
                        forcing=(quad("z", I, phi * ctx.sigma), quad("e_post", I, -phi)))


#: Per rule: the publication, what of it was read (with its address) and what is recalled; the reproduction
#: report lists these among its assumptions.
SOURCES = {
    "relative": {
        "source": "Heemels, Donkers & Teel 2013, IEEE TAC 58(4) (Heemels13periodic)",
        "read": "not reachable here; the rule is as recalled, not checked against the text",
        "used": "consensus analogue ‖e_ii‖² > σ‖z_i‖² + η_rel of their single-loop relative rule "
                "‖x̂ − x‖ > σ_HDT‖x‖ (σ = σ_HDT²); not their rule",
    },
    "dfj": {
        "source": "Dimarogonas, Frazzoli & Johansson 2012, IEEE TAC 57(5) (Dimarogonas12)",
        "read": "abstract of the CDC 2009 version, https://studylib.net/doc/12103886/ ; the trigger "
                "‖e_i‖² > σ a(1 − a|N_i|)/|N_i| ‖ẑ_i‖² with one a is as recalled, not checked against the text",
        "used": "one a for all agents (default 1/(2 max_i |N_i|)); z_i with the current state and the input "
                "eq:newinputs instead of ẑ_i from broadcast values and u_i = −ẑ_i (not declarable)",
    },
    "zoh-exp": {
        "source": "Zhu, Jiang & Feng 2014, Automatica 50(2) (Zhu14)",
        "read": "not reachable here; models e^{A(t − t_k)}x_j(t_k) and the threshold c₀e^{−αt} as recalled, "
                "not checked against the text; the mixed form attributed to Liu, Hill & Liu 2012 not established",
        "used": "both held (zoh-exp) and modelled (zoh-exp-model, the form recalled for the source) run in "
                "the comparison",
    },
    "dynamic": {
        "source": "Girard 2015, IEEE TAC 60(7); arXiv:1301.2182",
        "read": "abstract, https://ar5iv.labs.arxiv.org/html/1301.2182 ; the mechanism's equations as recalled, "
                "not checked against the text",
        "used": "Girard's mechanism per agent over the static part of relative, xi0 ≥ 0 (0 by default); not Yi, "
                "Liu, Dimarogonas & Johansson 2019 (their edge-sum static part is not declarable)",
    },
}

#: name → class of the rules this module registers.
LITERATURE_RULES = {
    "relative": RelativeThreshold,
    "dfj": DimarogonasSingleIntegrator,
    "zoh-exp": ExponentialThresholdZOH,
    "dynamic": DynamicThreshold,
}

for _name, _cls in LITERATURE_RULES.items():
    register_strategy(_name, _cls)
