"""Triggering strategies: when does agent i broadcast? (Theorems 2 and 3, and baselines)

Every strategy evaluates, at each sampling instant t_μ and for every agent, a local
quantity ``δ_i`` and triggers when ``δ_i > σ c₁ z_iᵀPBBᵀPz_i + η`` (eq:DecCond,
eq:CondDelay).  Inputs are arrays of shape (..., N, n), so one call serves every agent
(and every run of a batch).

Names (``get_strategy``):

``theorem2``
    δ_i of eq:kekz (no delays).
``theorem3``
    δ_i of eq:deltadel with δ_di (eq:deltadd) and δ̆_i (eq:deltacur) exactly as printed,
    constant terms in z̄_i, Υ, Υ_h, ‖E‖ included.
``theorem3-state``
    The same δ_i keeping only its state-dependent quadratic terms (in z̆_i and e_ii);
    every term that carries the worst-case bound z̄_i is dropped.  Offered because on the
    paper's example the printed constant terms alone exceed η = 10.85 (see the report).
``periodic``
    Every agent broadcasts at every sampling instant (sampled-data baseline).
``zoh`` / ``zoh-theorem2``
    Neighbours' last received values (and the agent's own last broadcast) are held
    constant instead of propagated by G (the zero-order-hold approach the paper compares
    with); thresholds are those of ``theorem3-state`` / ``theorem2`` with the model
    matrix G replaced by I.
``continuous``
    Lemma 2's continuous protocol (eq:ContInput): no sampling, no events.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import as_choice

__all__ = [
    "Strategy",
    "Theorem2",
    "Theorem3",
    "Theorem3State",
    "Periodic",
    "ZOH",
    "Continuous",
    "STRATEGY_NAMES",
    "get_strategy",
    "quad_form",
]


def quad_form(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``vᵀMv`` over the last axis of ``v``."""
    return np.einsum("...k,kl,...l->...", v, M, v)


def _sqnorm(v):
    return np.einsum("...k,...k->...", v, v)


@dataclass
class TriggerContext:
    """What a strategy may know: the design and the run's parameters (all local or global constants)."""

    PBBP: np.ndarray
    c: float
    c1: float
    N: int
    N_i: np.ndarray  # (N,) neighbour counts
    b: float
    sigma: float
    eta: float
    G: np.ndarray
    lambda_bar: float  # λ_max(𝒜² ⊗ PBBᵀP), Theorem 3
    theorem3: object = None  # bounds.Theorem3Constants, set for theorem3 rules


class Strategy:
    """Base class of a triggering rule.

    Attributes
    ----------
    name : str
    propagate_models : bool
        True: models follow ``y ← G y`` (eq:models); False: values are held (ZOH).
    needs_theorem3 : bool
        True when δ_i uses Theorem 3's constants (then ``delay_bound >= h`` is required).
    """

    name = "base"
    propagate_models = True
    needs_theorem3 = False
    always = False  # broadcast at every sample regardless of δ
    continuous = False

    def delta(self, ctx: TriggerContext, e, zc, ec) -> np.ndarray:
        """δ_i for every agent.

        Parameters
        ----------
        e : (..., N, n)  ``e_ii(t_μ) = y_ii(t_μ) − x_i(t_μ)`` before any reset at t_μ
        zc : (..., N, n)  ``z̆_i(t_μ⁻)``
        ec : (..., N, n)  ``ĕ_i(t_μ⁻) = y̆_ii(t_μ⁻) − x̆_i(t_μ⁻)``
        """
        raise NotImplementedError

    def threshold(self, ctx: TriggerContext, z) -> np.ndarray:
        """``σ c₁ z_iᵀPBBᵀPz_i + η`` (eq:DecCond, eq:CondDelay)."""
        return ctx.sigma * ctx.c1 * quad_form(z, ctx.PBBP) + ctx.eta

    def describe(self) -> dict:
        return {"name": self.name}


class Theorem2(Strategy):
    """eq:kekz:
    ``δ_i = cN_i(b(N−1) + (3N−1)/b) e_iᵀPBBᵀPe_i + c₁(1+2bN_i) z̆_iᵀPBBᵀPz̆_i
    + cN_i((N+1)/b + 3b(N−1)) ĕ_iᵀPBBᵀPĕ_i``."""

    name = "theorem2"

    def delta(self, ctx, e, zc, ec):
        N, Ni, b, c, c1 = ctx.N, ctx.N_i, ctx.b, ctx.c, ctx.c1
        M = ctx.PBBP
        return (
            c * Ni * (b * (N - 1) + (3 * N - 1) / b) * quad_form(e, M)
            + c1 * (1 + 2 * b * Ni) * quad_form(zc, M)
            + c * Ni * ((N + 1) / b + 3 * b * (N - 1)) * quad_form(ec, M)
        )


class Theorem3(Strategy):
    """eq:deltadel ``δ_i = c₁(1+b)² z̆_iᵀPBBᵀPz̆_i + δ_di + δ̆_i`` with δ_di (eq:deltadd)
    and δ̆_i (eq:deltacur) as printed, constant terms included."""

    name = "theorem3"
    needs_theorem3 = True
    include_constants = True

    def delta(self, ctx, e, zc, ec):
        k = ctx.theorem3
        b, c1, lb = ctx.b, ctx.c1, k.lambda_bar
        Gpe = e @ k.Gp.T
        De = e @ k.GmIGp1.T
        quad_z = c1 * (1 + b) ** 2 * quad_form(zc, ctx.PBBP)
        d_d = c1 * (1 + 1 / b) * lb * _sqnorm(Gpe)
        d_c = c1 * (1 + b) * (1 + 1 / b) * lb * _sqnorm(De)
        if self.include_constants:
            uz = k.Upsilon.value * k.zbar  # (N,)
            kz = k.K * k.zbar
            d_d = d_d + c1 * (1 + 1 / b) * lb * (2 * np.sqrt(_sqnorm(Gpe)) * uz + uz**2)
            d_c = d_c + c1 * (1 + b) * (1 + 1 / b) * lb * (2 * np.sqrt(_sqnorm(De)) * kz + kz**2)
        return quad_z + d_d + d_c


class Theorem3State(Theorem3):
    """eq:deltadel keeping only the quadratic terms in z̆_i and e_ii (no term with z̄_i)."""

    name = "theorem3-state"
    include_constants = False


class Periodic(Strategy):
    """Every agent broadcasts at every sampling instant (sampled-data approach)."""

    name = "periodic"
    always = True

    def delta(self, ctx, e, zc, ec):
        return np.zeros(e.shape[:-1])


class ZOH(Strategy):
    """Zero-order hold of received values; thresholds of ``base`` with G replaced by I.

    With held values ``y̆ = 0`` and the error propagated by the hold is ``I^p e = e``,
    so ``theorem3-state`` becomes ``c₁(1+b)² z̆ᵀPBBᵀPz̆ + c₁(1+1/b)λ̄‖e‖²`` (the
    ``(G−I)`` term vanishes).  For single integrators (A = 0) G = I and this coincides
    with the model-based rule, as the paper remarks in Section II.
    """

    propagate_models = False

    def __init__(self, base: str = "theorem3-state"):
        base = as_choice("zoh base strategy", base, ("theorem3-state", "theorem2"))
        self.base = Theorem3State() if base == "theorem3-state" else Theorem2()
        self.name = "zoh" if base == "theorem3-state" else "zoh-theorem2"

    def delta(self, ctx, e, zc, ec):
        if isinstance(self.base, Theorem3):
            b, c1 = ctx.b, ctx.c1
            return c1 * (1 + b) ** 2 * quad_form(zc, ctx.PBBP) + c1 * (1 + 1 / b) * ctx.lambda_bar * _sqnorm(e)
        return self.base.delta(ctx, e, zc, ec)

    def describe(self):
        return {"name": self.name, "base": self.base.name}


class Continuous(Strategy):
    """Lemma 2's continuous protocol eq:ContInput (ideal continuous communication)."""

    name = "continuous"
    continuous = True

    def delta(self, ctx, e, zc, ec):  # pragma: no cover - never evaluated
        raise NotImplementedError


_REGISTRY = {
    "theorem2": Theorem2,
    "theorem3": Theorem3,
    "theorem3-state": Theorem3State,
    "periodic": Periodic,
    "zoh": lambda: ZOH("theorem3-state"),
    "zoh-theorem2": lambda: ZOH("theorem2"),
    "continuous": Continuous,
}

#: Every strategy name the simulator, the CLI and TOML files accept.
STRATEGY_NAMES = tuple(_REGISTRY)


def get_strategy(strategy) -> Strategy:
    """A :class:`Strategy` from its name (see :data:`STRATEGY_NAMES`) or a Strategy instance."""
    if isinstance(strategy, Strategy):
        return strategy
    return _REGISTRY[as_choice("strategy", strategy, STRATEGY_NAMES)]()
