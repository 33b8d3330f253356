"""The floating-point re-check of a certificate: every inequality re-evaluated in numpy with the certificate's numbers.

A problem kind (:mod:`petlab.certificates.problems`) lists its inequalities; :func:`recheck` evaluates
them all the same way, so every kind of certificate is verified by one routine:

* :class:`SProcedureLMI` — ``L = core + κP_m + Σ_i s_i τ_i Q_i`` (``s_i = +1`` for an agent that fires, −1
  for one that does not; ``core`` the storage's one-step change divided by h): ``λ_max(L) ≤ −VERIFY_RTOL·scale``
  with ``scale = ‖core‖ + κ‖P_m‖ + Σ_i |τ_i| ‖Q_i‖``, and ``c/h ≥ −Σ_i s_i τ_i κ_i`` (the homogenised constant);
* :class:`SplitLMI` — a sum of pieces each bounded by its own largest eigenvalue (the reduced LMIs of
  ``regions="per-agent"`` and ``"local"`` beyond :data:`petlab.certificates.reduced.VERIFY_ALL_MAX_N` agents): ``Σ_k λ_max(piece_k) ≤
  −VERIFY_RTOL·scale``, and ``c/h ≥`` its constant;
* :class:`StorageBound` — ``P_m ≻ 0`` and ``P_m − (C_ij T_m)ᵀ(C_ij T_m) ≻ 0`` for every pair, each with the
  margin ``VERIFY_RTOL·‖P_m‖`` (V bounds every pairwise disagreement);

and every multiplier ``τ ≥ 0`` and finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sdp import VERIFY_RTOL

__all__ = ["Verification", "SProcedureLMI", "SplitLMI", "StorageBound", "recheck", "verify_certificate"]


@dataclass(frozen=True)
class Verification:
    """The floating-point re-check of a certificate (:func:`verify_certificate`).

    Attributes
    ----------
    ok : bool
        Every inequality holds with its margin.
    margins : dict
        ``lmi``: the smallest ``−λ_max/scale`` over the LMIs; ``P``: the smallest ``λ_min(P_m)/‖P_m‖``;
        ``bound``: the smallest ``λ_min(P_m − C_ijᵀC_ij)/‖P_m‖``; ``multipliers``: the smallest τ;
        ``required``: :data:`petlab.certificates.VERIFY_RTOL`.
    failures : tuple of str
        One line per inequality that does not hold.
    """

    ok: bool
    margins: dict
    failures: tuple


def _norm2(X) -> np.ndarray:
    """The spectral norm of a matrix, or of each matrix of a stack (of a symmetric one: its largest |eigenvalue|)."""
    X = np.asarray(X, dtype=float)
    if np.array_equal(X, np.swapaxes(X, -1, -2)):
        return np.max(np.abs(np.linalg.eigvalsh(X)), axis=-1)
    return np.linalg.norm(X, 2, axis=(-2, -1))


def _scalar(v):
    """A 0-d result as a float (one inequality), a stack's as an array."""
    v = np.asarray(v, dtype=float)
    return float(v) if v.ndim == 0 else v


@dataclass(frozen=True)
class SProcedureLMI:
    """One S-procedure LMI of a transition and its constant (module notes), or a stack of them.

    A stack (``core`` and ``storage`` of shape (B, k, k), ``storage_norm``, the signs and the multipliers of shape
    (B,)) is B inequalities evaluated at once: how the decomposed certificate re-checks every transition of the
    network (:mod:`petlab.certificates.product`) with the same inequality and the same margin as one.

    Attributes
    ----------
    label : str or callable
        Which transition (``"firing set {1,2}"``, ``"transition 3 (mode 0 → 1)"``); for a stack, a function of
        the index in the stack.
    core : (k, k) or (B, k, k) ndarray
        The multiplier-free part without κP: ``(ΔᵀPΔ + ΔᵀP + PΔ)/h`` (and with delays, the change of storage).
    storage : (k, k) or (B, k, k) ndarray
        The storage ``P_m`` the rate multiplies.
    storage_norm : float or (B,) ndarray
        ``‖P_m‖``.
    terms : tuple of (float, float, ndarray, float)
        ``(s_i, τ_i, Q_i, κ_i)`` of the S-procedure, in the agents' order (for a stack ``s_i``, ``τ_i`` of shape
        (B,), ``Q_i`` one (k, k) matrix or one per inequality).
    """

    label: object
    core: np.ndarray
    storage: np.ndarray
    storage_norm: object
    terms: tuple

    def evaluate(self, rate: float) -> tuple:
        """``(λ_max(L), scale, need)``: the largest eigenvalue, the scale of the margin and the constant needed.

        ``L = core + κP_m + Σ_i s_i τ_i Q_i``, ``scale = ‖core‖₂ + κ‖P_m‖₂ + Σ_i |τ_i| ‖Q_i‖₂``,
        ``need = −Σ_i s_i τ_i κ_i`` (eq:CondDelay homogenised: c/h must be at least this).

        Parameters
        ----------
        rate : float
            κ (1/s).

        Returns
        -------
        tuple of float (of (B,) arrays for a stack)
        """
        L = self.core + rate * self.storage
        scale = _norm2(self.core) + rate * np.asarray(self.storage_norm, dtype=float)
        need = 0.0
        for sign, tau, Q, kappa in self.terms:
            st = np.asarray(sign, dtype=float) * np.asarray(tau, dtype=float)
            L = L + st[..., None, None] * Q
            scale = scale + np.abs(np.asarray(tau, dtype=float)) * _norm2(Q)
            need = need - st * kappa
        L = (L + np.swapaxes(L, -1, -2)) / 2
        return _scalar(np.linalg.eigvalsh(L)[..., -1]), _scalar(scale), _scalar(need)

    def label_of(self, k: int) -> str:
        """The label of the k-th inequality (of the one: ``label``).

        Parameters
        ----------
        k : int

        Returns
        -------
        str
        """
        return self.label(k) if callable(self.label) else str(self.label)

    def detail(self, k: int = 0) -> str:
        """What a failure line adds (nothing: the label names the transition).

        Parameters
        ----------
        k : int
            Its index in a stack.

        Returns
        -------
        str
        """
        return ""


@dataclass(frozen=True)
class SplitLMI:
    """A matrix inequality proved piece by piece: ``Σ_k λ_max(piece_k) ≤ −VERIFY_RTOL·scale``.

    Attributes
    ----------
    label : str
        What it covers.
    pieces : tuple of (str, tuple of ndarray)
        A name and the matrices of each piece; a piece is bounded by the largest ``λ_max`` of its matrices.
    scale : float
        The sum of the norms of every term.
    need : float
        The constant c/h must be at least this.
    """

    label: str
    pieces: tuple
    scale: float
    need: float  # the constant c/h must be at least this

    def evaluate(self, rate: float) -> tuple:
        """``(Σ_k max λ_max, scale, need)``: the bound on the largest eigenvalue, its scale, the constant needed.

        Parameters
        ----------
        rate : float
            Not used (the rate is already in the pieces).

        Returns
        -------
        (float, float, float)
        """
        return sum(self.tops()), self.scale, self.need

    def tops(self) -> list:
        """The bound ``max λ_max`` of each piece.

        Returns
        -------
        list of float
        """
        return [max(t) for t in self._piece_tops()]

    def _piece_tops(self) -> list:
        """The largest eigenvalue of each matrix of each piece (symmetrised), one list per piece."""
        return [[float(np.linalg.eigvalsh((X + X.T) / 2)[-1]) for X in mats] for _, mats in self.pieces]

    def label_of(self, k: int = 0) -> str:
        """Its label.

        Parameters
        ----------
        k : int
            Not used (one inequality).

        Returns
        -------
        str
        """
        return self.label

    def detail(self, k: int = 0) -> str:
        """The piece with the largest bound and its matrices' largest eigenvalues, for a failure line.

        Parameters
        ----------
        k : int
            Not used (one inequality).

        Returns
        -------
        str
        """
        tops = self._piece_tops()
        k = int(np.argmax([max(t) for t in tops]))
        return f" (the largest: {self.pieces[k][0]} ({', '.join(f'{t:.3g}' for t in tops[k])}))"


@dataclass(frozen=True)
class StorageBound:
    """``P_m ≻ 0`` and ``P_m − (C_ij T_m)ᵀ(C_ij T_m) ≻ 0`` for every pair, each with margin ``VERIFY_RTOL·‖P_m‖``.

    Attributes
    ----------
    storage : (k, k) or (B, k, k) ndarray
        ``P_m``, or a stack of storages with the same selection.
    selection : (dim, k) ndarray or None
        ``T_m`` (None: the whole ξ).
    """

    storage: np.ndarray
    selection: np.ndarray | None = None

    def evaluate(self, pairs) -> tuple:
        """``(λ_min(P)/‖P‖, min_ij λ_min(P − CᵀC)/‖P‖)`` (floats; (B,) arrays for a stack).

        Parameters
        ----------
        pairs : list of (int, int, ndarray)
            The loop's :attr:`~petlab.certificates.Loop.pair_matrices`.

        Returns
        -------
        tuple of float
        """
        P = self.storage
        w = np.linalg.eigvalsh(P)
        nP = np.max(np.abs(w), axis=-1)
        pmin = w[..., 0] / nP
        bmin = np.full(np.shape(pmin), np.inf)
        for _, _, C in pairs:
            CT = C if self.selection is None else C @ self.selection
            bmin = np.minimum(bmin, np.linalg.eigvalsh(P - CT.T @ CT)[..., 0] / nP)
        return _scalar(pmin), _scalar(bmin)


#: Failure lines written per inequality kind before the rest are counted.
FAILURE_LINES = 20


def recheck(lmis, storages, pairs, *, rate: float, c_per_h: float, multipliers, failures=()) -> Verification:
    """Re-check a certificate's inequalities (module notes) and collect the margins.

    Parameters
    ----------
    lmis : iterable of SProcedureLMI or SplitLMI
        Every matrix inequality (with its constant).
    storages : iterable of StorageBound
        Every storage.
    pairs : list of (int, int, ndarray)
        ``C_ij`` of the loop at τ = 0.
    rate : float
        κ.
    c_per_h : float
        The certificate's constant divided by h.
    multipliers : ndarray
        Every multiplier (their sign is checked).
    failures : sequence of str
        Failures found before (the structure of the certificate).

    Returns
    -------
    Verification
    """
    tau = np.asarray(multipliers, dtype=float)
    failures = list(failures)
    if not np.all(np.isfinite(tau)):  # no LMI can be evaluated with it (eigvalsh would raise)
        failures.insert(0, f"a multiplier is negative or not finite (smallest {np.nanmin(tau):.3g})")
        return Verification(False, {"multipliers": float(np.nanmin(tau)), "required": VERIFY_RTOL}, tuple(failures))
    if np.any(tau < 0):
        failures.insert(0, f"a multiplier is negative or not finite (smallest {tau.min():.3g})")
    lmi_margin = np.inf
    lines = []
    for q in lmis:
        top, scale, need = q.evaluate(rate)
        m = np.atleast_1d(-np.asarray(top) / np.asarray(scale))
        top, scale, need = np.atleast_1d(top), np.atleast_1d(scale), np.atleast_1d(need)
        lmi_margin = min(lmi_margin, float(m.min()))
        for k in np.flatnonzero(~(m >= VERIFY_RTOL)):
            lines.append(f"{q.label_of(k)}: largest eigenvalue {top[k]:.3g} > −{VERIFY_RTOL:g}·{scale[k]:.3g}"
                         f"{q.detail(k)}")
        for k in np.flatnonzero(~(c_per_h >= need)):
            lines.append(f"{q.label_of(k)}: c/h = {c_per_h:.6g} < {need[k]:.6g} (the homogenised constant)")
    failures += lines[:FAILURE_LINES]
    if len(lines) > FAILURE_LINES:
        failures.append(f"… and {len(lines) - FAILURE_LINES} more inequalities that do not hold")
    pmin = bmin = np.inf
    for s in storages:
        p, bnd = s.evaluate(pairs)
        pmin, bmin = min(pmin, float(np.min(p))), min(bmin, float(np.min(bnd)))
    if pmin < VERIFY_RTOL:
        failures.append(f"P is not positive definite with margin (λ_min/‖P‖ = {pmin:.3g})")
    if bmin < VERIFY_RTOL:
        failures.append(f"P − C_ijᵀC_ij is not positive definite with margin ({bmin:.3g}): V does not bound "
                        "the pairwise disagreement")
    margins = {"lmi": float(lmi_margin), "P": float(pmin), "bound": float(bmin), "multipliers": float(tau.min()),
               "required": VERIFY_RTOL}
    return Verification(not failures, margins, tuple(failures))


def verify_certificate(cert) -> Verification:
    """Re-check every inequality of a certificate in floating point with its own numbers.

    The certificate's problem kind lists the inequalities (one S-procedure LMI per firing set, per
    transition with delays, or the reduced LMIs beyond :data:`petlab.certificates.reduced.VERIFY_ALL_MAX_N` agents) and the storages;
    :func:`recheck` evaluates them (module notes).

    Parameters
    ----------
    cert : Certificate
        A certificate with storages, multipliers, a rate and c (any status).

    Returns
    -------
    Verification

    Examples
    --------
    >>> import petlab
    >>> from petlab.certificates import verify_certificate
    >>> system = petlab.load_paper_example().system()
    >>> cert = petlab.certify(system, "theorem2", sampling_period=0.002, sigma=0.05, eta=1.0, rate=0.1)
    >>> ver = verify_certificate(cert)
    >>> ver.ok, ver.margins["lmi"] >= ver.margins["required"]
    (True, True)
    """
    from .._validate import PetlabTypeError

    # by its fields, not isinstance: certificate.py imports this module (Certificate.at_eta re-checks), and an
    # import back would be a circle
    if not all(hasattr(cert, a) for a in ("problem", "storages", "rate", "multipliers", "loop", "sampling_period")):
        raise PetlabTypeError(f"cert must be a petlab.certificates.Certificate; got {type(cert).__name__}")
    prob = cert.problem
    if cert.storages is None or prob is None or cert.rate is None or cert.multipliers is None:
        return Verification(False, {}, ("the certificate has no storage function to check",))
    bad = prob.shape_error(cert)
    if bad is not None:
        return Verification(False, {}, (bad,))
    return recheck(prob.inequalities(cert), prob.storage_bounds(cert), cert.loop.pair_matrices, rate=cert.rate,
                   c_per_h=cert.c / cert.sampling_period, multipliers=prob.multiplier_values(cert),
                   failures=prob.structure_failures(cert))
