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


@dataclass(frozen=True)
class SProcedureLMI:
    """One S-procedure LMI of a transition and its constant (module notes).

    Attributes
    ----------
    label : str
        Which transition (``"firing set {1,2}"``, ``"transition 3 (mode 0 → 1)"``).
    core : (k, k) ndarray
        The multiplier-free part without κP: ``(ΔᵀPΔ + ΔᵀP + PΔ)/h`` (and with delays, the change of storage).
    storage : (k, k) ndarray
        The storage ``P_m`` the rate multiplies.
    storage_norm : float
        ``‖P_m‖``.
    terms : tuple of (float, float, ndarray, float)
        ``(s_i, τ_i, Q_i, κ_i)`` of the S-procedure, in the agents' order.
    """

    label: str
    core: np.ndarray
    storage: np.ndarray
    storage_norm: float
    terms: tuple

    def evaluate(self, rate: float) -> tuple:
        """``(λ_max(L), scale, need)``: the largest eigenvalue, the scale of the margin and the constant needed.

        Parameters
        ----------
        rate : float
            κ (1/s).

        Returns
        -------
        tuple of float
        """
        L = self.core + rate * self.storage
        scale = float(np.linalg.norm(self.core, 2) + rate * self.storage_norm)
        need = 0.0
        for sign, tau, Q, kappa in self.terms:
            L = L + sign * tau * Q
            scale += abs(tau) * float(np.linalg.norm(Q, 2))
            need -= sign * tau * kappa
        L = (L + L.T) / 2
        return float(np.linalg.eigvalsh(L)[-1]), scale, need

    def detail(self) -> str:
        """What a failure line adds (nothing: the label names the transition).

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
        return [max(float(np.linalg.eigvalsh((X + X.T) / 2)[-1]) for X in mats) for _, mats in self.pieces]

    def detail(self) -> str:
        """The piece with the largest bound and its matrices' largest eigenvalues, for a failure line.

        Returns
        -------
        str
        """
        tops = [[float(np.linalg.eigvalsh((X + X.T) / 2)[-1]) for X in mats] for _, mats in self.pieces]
        k = int(np.argmax([max(t) for t in tops]))
        return f" (the largest: {self.pieces[k][0]} ({', '.join(f'{t:.3g}' for t in tops[k])}))"


@dataclass(frozen=True)
class StorageBound:
    """``P_m ≻ 0`` and ``P_m − (C_ij T_m)ᵀ(C_ij T_m) ≻ 0`` for every pair, each with margin ``VERIFY_RTOL·‖P_m‖``.

    Attributes
    ----------
    storage : (k, k) ndarray
        ``P_m``.
    selection : (dim, k) ndarray or None
        ``T_m`` (None: the whole ξ).
    """

    storage: np.ndarray
    selection: np.ndarray | None = None

    def evaluate(self, pairs) -> tuple:
        """``(λ_min(P)/‖P‖, min_ij λ_min(P − CᵀC)/‖P‖)``.

        Parameters
        ----------
        pairs : list of (int, int, ndarray)
            The loop's :attr:`~petlab.certificates.Loop.pair_matrices`.

        Returns
        -------
        tuple of float
        """
        P = self.storage
        nP = float(np.linalg.norm(P, 2))
        pmin = float(np.linalg.eigvalsh(P)[0]) / nP
        bmin = np.inf
        for _, _, C in pairs:
            CT = C if self.selection is None else C @ self.selection
            bmin = min(bmin, float(np.linalg.eigvalsh(P - CT.T @ CT)[0]) / nP)
        return pmin, float(bmin)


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
    for q in lmis:
        top, scale, need = q.evaluate(rate)
        m = -top / scale
        lmi_margin = min(lmi_margin, m)
        if m < VERIFY_RTOL:
            failures.append(f"{q.label}: largest eigenvalue {top:.3g} > −{VERIFY_RTOL:g}·{scale:.3g}{q.detail()}")
        if c_per_h < need:
            failures.append(f"{q.label}: c/h = {c_per_h:.6g} < {need:.6g} (the homogenised constant)")
    pmin = bmin = np.inf
    for s in storages:
        p, bnd = s.evaluate(pairs)
        pmin, bmin = min(pmin, p), min(bmin, bnd)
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
    from .certificate import Certificate

    if not isinstance(cert, Certificate):
        raise PetlabTypeError(f"cert must be a petlab.certificates.Certificate; got {type(cert).__name__}")
    prob = cert.problem
    if cert.storages is None or prob is None or cert.rate is None or cert.multipliers is None:
        return Verification(False, {}, ("the certificate has no storage function to check",))
    bad = prob.shape_error(cert)
    if bad is not None:
        return Verification(False, {}, (bad,))
    return recheck(prob.inequalities(cert), prob.storage_bounds(cert), cert.loop.pair_matrices, rate=cert.rate,
                   c_per_h=cert.c / cert.sampling_period, multipliers=cert.multipliers,
                   failures=prob.structure_failures(cert))
