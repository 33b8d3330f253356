"""A sparse LMI builder with two interior-point backends (SDPA, Clarabel), for SDPs too large for a cvxpy compile.

The decomposed certificate with delays (:mod:`petlab.certificates.decomposed`) has about a hundred LMIs of
size up to 30 over a thousand variables, whose coefficients are mostly selections (a storage block placed on
some coordinates, a slack) and a few dense congruences.  Written as one sparse matrix, the problem is built in
a second and solved at any rate κ without rebuilding: every coefficient that κ multiplies is kept apart
(``A = A₀ + κA₁``).

Variables are symmetric matrices (:class:`Sym`, their upper triangle, optionally with entries fixed at zero
that then have no variable) and scalars, stacked in one vector x.  An LMI ``Σ terms + const ⪯ −margin`` is
one PSD cone; its terms are

* :class:`Sel` — ``scale · ΠᵀXΠ`` (X placed on the rows and columns ``idx``, optionally with signs: a signed
  selection, how a mirrored agent's storage enters);
* :class:`Cross` — ``scale · (JᵀXD + DᵀXJ + DᵀXD)`` with ``J = I[idx]`` (with a ``Sel`` of the same X this is
  ``(J + D)ᵀX(J + D)`` without forming the O(1) part twice: the LMIs of a certificate are divided by h);
* :class:`Scal` — ``x_k · Q``.

:meth:`Builder.evaluate` forms each LMI's matrix from its terms and the solver's numbers, without its margin:
what the re-check of the decomposed LMIs (:mod:`petlab.certificates.decomposed`) evaluates.

Backends (:data:`LMI_BACKENDS`): SDPA (``sdpa-python``, the optional extra ``sdp`` of petlab: GPL-2, so it
is not a required dependency of this BSD-3 package) when it is importable, else Clarabel (Apache-2, always
installed).  On the paper's example with its delays SDPA solves in 6–10 s of CPU where Clarabel takes about
three minutes (its factorisation of the dense cones), the numbers the docs page gives.
"""

from __future__ import annotations

import contextlib
import io
import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._validate import as_choice

__all__ = ["Sym", "Sel", "Cross", "Scal", "Builder", "LMI_BACKENDS", "lmi_backend", "sdpa_available"]

#: The backends of ``Builder.solve``: ``"auto"`` is SDPA when ``sdpa-python`` is importable, else Clarabel.
LMI_BACKENDS = ("auto", "SDPA", "CLARABEL")
SQRT2 = math.sqrt(2.0)


def sdpa_available() -> bool:
    """Whether SDPA (``sdpa-python``, petlab's optional extra ``sdp``) is importable.

    Returns
    -------
    bool
    """
    try:
        import sdpap  # noqa: F401
    except ImportError:
        return False
    return True


def lmi_backend(backend: str = "auto") -> str:
    """The backend ``Builder.solve`` uses for ``backend`` (``"auto"``: SDPA if importable, else Clarabel).

    Parameters
    ----------
    backend : {"auto", "SDPA", "CLARABEL"}

    Returns
    -------
    str
        ``"SDPA"`` or ``"CLARABEL"``.

    Raises
    ------
    PetlabValueError
        For another name, or ``"SDPA"`` when ``sdpa-python`` is not installed (``pip install petlab[sdp]``).
    """
    from .._validate import PetlabValueError

    backend = as_choice("backend", str(backend).upper() if isinstance(backend, str) else backend,
                        tuple(b.upper() for b in LMI_BACKENDS))
    if backend == "AUTO":
        return "SDPA" if sdpa_available() else "CLARABEL"
    if backend == "SDPA" and not sdpa_available():
        raise PetlabValueError("backend 'SDPA' needs sdpa-python (GPL-2; pip install 'petlab[sdp]'); "
                               "backend 'CLARABEL' needs nothing more")
    return backend


@dataclass(frozen=True, eq=False)
class Sym:
    """A symmetric matrix variable of size k at ``offset`` in x: its upper-triangle entries in column-major order,
    all or those ``free`` marks (the others are fixed at zero and have no variable).

    Attributes
    ----------
    offset, k : int
    free : (k(k+1)/2,) bool ndarray or None
    """

    offset: int
    k: int
    free: np.ndarray | None = None

    @property
    def count(self) -> int:
        """Its number of variables."""
        return self.k * (self.k + 1) // 2 if self.free is None else int(np.count_nonzero(self.free))

    def pairs(self) -> tuple:
        """``(rows, columns, indices in x)`` of its variables."""
        a, b = _tri(self.k)
        if self.free is not None:
            a, b = a[self.free], b[self.free]
        return a, b, self.offset + np.arange(self.count)

    def value(self, x) -> np.ndarray:
        """The matrix at the solution vector ``x``.

        Parameters
        ----------
        x : (n,) ndarray

        Returns
        -------
        (k, k) ndarray
        """
        a, b, idx = self.pairs()
        M = np.zeros((self.k, self.k))
        M[a, b] = x[idx]
        M[b, a] = x[idx]
        return M


class Sel(NamedTuple):
    """``scale · ΠᵀXΠ``: X on the rows and columns ``idx`` (``signs``: ``s_a s_b X_ab``); ``kappa``: times κ."""

    X: Sym
    idx: np.ndarray
    scale: float
    signs: np.ndarray | None = None
    kappa: bool = False


class Cross(NamedTuple):
    """``scale · (JᵀXD + DᵀXJ + DᵀXD)`` with ``J`` the rows ``idx`` of the identity."""

    X: Sym
    idx: np.ndarray
    D: np.ndarray
    scale: float


class Scal(NamedTuple):
    """``x_k · Q`` (``kappa``: times κ)."""

    k: int
    Q: np.ndarray
    kappa: bool = False


_TRI: dict = {}


def _tri(k: int) -> tuple:
    """Upper-triangle pairs (a ≤ b) of a k × k matrix in column-major order (the svec order)."""
    if k not in _TRI:
        cols = np.concatenate([np.full(c + 1, c) for c in range(k)]) if k else np.zeros(0, dtype=int)
        rows = np.concatenate([np.arange(c + 1) for c in range(k)]) if k else np.zeros(0, dtype=int)
        _TRI[k] = (rows, cols)
    return _TRI[k]


def _svec(M: np.ndarray) -> np.ndarray:
    """The scaled svec of a symmetric matrix (off-diagonals × √2), Clarabel's ``PSDTriangleConeT`` order."""
    r, s = _tri(M.shape[0])
    return M[r, s] * np.where(r == s, 1.0, SQRT2)


class LMI(NamedTuple):
    """One LMI as built: its size, terms, constant, margin ``(scalar index, coefficient)`` and tag."""

    size: int
    terms: tuple
    const: np.ndarray | None
    margin: tuple | None
    tag: object


class Builder:
    """Variables, LMIs, linear inequalities and a linear objective; solved by SDPA or Clarabel at any rate κ.

    Attributes
    ----------
    n : int
        Number of scalar variables.
    lmis : list of LMI
        Every LMI, in order (one PSD cone each).
    """

    def __init__(self):
        self.n = 0
        self.lmis = []
        self._rows, self._kappa_rows, self._b, self._cones = [], [], [], []
        self._m = 0
        self._q = {}
        self._nonneg = []
        self._frozen = None

    # -- variables --------------------------------------------------------------------------------------------
    def sym(self, k: int, zero=None) -> Sym:
        """A k × k symmetric variable; ``zero(a, b)`` true for the entries (a ≤ b) fixed at 0.

        Parameters
        ----------
        k : int
        zero : callable, optional

        Returns
        -------
        Sym
        """
        free = None
        if zero is not None:
            a, b = _tri(k)
            free = np.array([not zero(int(x), int(y)) for x, y in zip(a, b)], dtype=bool)
        X = Sym(self.n, k, free)
        self.n += X.count
        return X

    def scalar(self, nonneg: bool = False) -> int:
        """A scalar variable (its index in x), ``≥ 0`` if ``nonneg``.

        Parameters
        ----------
        nonneg : bool

        Returns
        -------
        int
        """
        k = self.n
        self.n += 1
        if nonneg:
            self._nonneg.append(k)
        return k

    def minimize(self, k: int, weight: float = 1.0) -> None:
        """Add ``weight · x_k`` to the objective.

        Parameters
        ----------
        k : int
        weight : float
        """
        self._q[k] = self._q.get(k, 0.0) + weight

    # -- constraints ------------------------------------------------------------------------------------------
    def _emit(self, rows, cols, vals, kappa: bool = False) -> None:
        (self._kappa_rows if kappa else self._rows).append(
            (np.asarray(rows, dtype=np.int64) + self._m, np.asarray(cols, dtype=np.int64), np.asarray(vals, float)))

    def lmi(self, size: int, terms, const=None, *, margin=None, tag=None) -> None:
        """``Σ terms + const + margin_coefficient · x_t · I ⪯ 0`` as one PSD cone.

        Parameters
        ----------
        size : int
        terms : sequence of Sel, Cross or Scal
        const : (size, size) ndarray, optional
        margin : (int, float), optional
            ``(t, ε)``: the solver's margin ``ε·x_t·I`` (left out by :meth:`evaluate`).
        tag : object, optional
            Kept with the LMI (``Builder.lmis``).
        """
        terms = tuple(terms)
        self.lmis.append(LMI(size, terms, None if const is None else np.asarray(const, float), margin, tag))
        for term in terms + (() if margin is None else (Scal(margin[0], margin[1] * np.eye(size)),)):
            if isinstance(term, Sel):
                self._sel(term)
            elif isinstance(term, Cross):
                self._cross(term, size)
            else:
                v = _svec(np.asarray(term.Q, dtype=float))
                nz = np.flatnonzero(v)
                self._emit(nz, np.full(nz.size, term.k), v[nz], term.kappa)
        T = size * (size + 1) // 2
        self._b.append(np.zeros(T) if const is None else -_svec(np.asarray(const, dtype=float)))
        self._cones.append(("psd", size))
        self._m += T

    def _sel(self, term: Sel) -> None:
        a, b, var = term.X.pairs()
        idx = np.asarray(term.idx)
        ia, ib = idx[a], idx[b]
        r, s = np.minimum(ia, ib), np.maximum(ia, ib)
        v = np.where(r == s, 1.0, SQRT2) * term.scale
        if term.signs is not None:
            sg = np.asarray(term.signs, dtype=float)
            v = v * sg[a] * sg[b]
        self._emit(s * (s + 1) // 2 + r, var, v, term.kappa)  # an off-diagonal X_ab lands on one svec entry

    def _cross(self, term: Cross, size: int) -> None:
        a, b, var = term.X.pairs()
        J = np.eye(size)[np.asarray(term.idx)]
        D = np.asarray(term.D, dtype=float)
        T = np.einsum("ar,bs->abrs", J, D) + np.einsum("ar,bs->abrs", D, J) + np.einsum("ar,bs->abrs", D, D)
        G = (T + T.transpose(1, 0, 2, 3))[a, b]  # coefficient of x_ab in every entry (r, s)
        G[a == b] *= 0.5
        r, s = _tri(size)
        coef = G[:, r, s] * np.where(r == s, 1.0, SQRT2)[None, :] * term.scale
        vi, ri = np.nonzero(coef)
        self._emit(ri, var[vi], coef[vi, ri])

    def linear(self, coeffs: dict, const: float = 0.0) -> None:
        """``Σ_k a_k x_k + const ≥ 0``.

        Parameters
        ----------
        coeffs : dict of int to float
        const : float
        """
        ks = np.array(list(coeffs), dtype=np.int64)
        self._emit(np.zeros(ks.size, dtype=np.int64), ks, -np.array(list(coeffs.values()), dtype=float))
        self._b.append(np.array([const], dtype=float))
        self._cones.append(("nn", 1))
        self._m += 1

    # -- the matrices -----------------------------------------------------------------------------------------
    def _freeze(self) -> tuple:
        """``(A₀, A₁, b, q, cones)`` of ``A(κ) x + s = b``, s in the cones (sign constraints added once)."""
        if self._frozen is None:
            import scipy.sparse as sp

            for k in self._nonneg:
                self.linear({k: 1.0})

            def mat(parts):
                if not parts:
                    return sp.csc_matrix((self._m, self.n))
                r, c, v = (np.concatenate(z) for z in zip(*parts))
                A = sp.csc_matrix((v, (r, c)), shape=(self._m, self.n))
                A.sum_duplicates()
                return A

            q = np.zeros(self.n)
            for k, w in self._q.items():
                q[k] += w
            self._frozen = (mat(self._rows), mat(self._kappa_rows), np.concatenate(self._b), q, list(self._cones))
            self._rows = self._kappa_rows = None
        return self._frozen

    def matrices(self, kappa: float) -> tuple:
        """``(A, b, q, cones)`` at rate κ (Clarabel's form ``min qᵀx, Ax + s = b, s ∈ K``).

        Parameters
        ----------
        kappa : float

        Returns
        -------
        tuple
        """
        A0, A1, b, q, cones = self._freeze()
        A = (A0 + kappa * A1).tocsc()
        A.eliminate_zeros()
        return A, b, q, cones

    def sizes(self) -> dict:
        """Variables, rows, non-zeros, PSD cones and the largest one.

        Returns
        -------
        dict
        """
        A, _, _, cones = self.matrices(1.0)
        psd = [s for k, s in cones if k == "psd"]
        return {"variables": self.n, "rows": int(A.shape[0]), "nonzeros": int(A.nnz), "psd_cones": len(psd),
                "largest_cone": max(psd, default=0)}

    # -- solving and evaluating ---------------------------------------------------------------------------------
    def solve(self, kappa: float, backend: str = "auto") -> tuple:
        """Solve at rate κ.

        Parameters
        ----------
        kappa : float
        backend : {"auto", "SDPA", "CLARABEL"}
            :func:`lmi_backend`.

        Returns
        -------
        status : str
            ``"optimal"`` (optimal or feasible with reduced accuracy: the re-check decides), ``"infeasible"``
            (the solver's certificate of infeasibility) or ``"failed: …"``.
        x : (n,) ndarray or None
        info : dict
            The backend, its own status, iterations, solve time (s).
        """
        backend = lmi_backend(backend)
        t0 = time.perf_counter()
        status, x, raw, it = (_solve_sdpa if backend == "SDPA" else _solve_clarabel)(self, kappa)
        if status == "optimal" and (x is None or not np.all(np.isfinite(x))):
            status = "failed: no finite solution"
        return status, x, {"backend": backend, "status": raw, "iterations": it, "solve_s": time.perf_counter() - t0}

    def evaluate(self, lmi: LMI, x, kappa: float) -> np.ndarray:
        """The matrix ``Σ terms + const`` of one LMI at the numbers ``x`` (without the solver's margin).

        Parameters
        ----------
        lmi : LMI
            One of ``Builder.lmis``.
        x : (n,) ndarray
        kappa : float

        Returns
        -------
        (size, size) ndarray
        """
        k = lmi.size
        M = np.zeros((k, k)) if lmi.const is None else lmi.const.copy()
        for term in lmi.terms:
            if isinstance(term, Sel):
                X = term.X.value(x)
                if term.signs is not None:
                    X = term.signs[:, None] * X * term.signs[None, :]
                M[np.ix_(term.idx, term.idx)] += term.scale * (kappa if term.kappa else 1.0) * X
            elif isinstance(term, Cross):
                X, D = term.X.value(x), term.D
                XD = np.zeros((k, k))
                XD[term.idx] = X @ D
                M += term.scale * (XD + XD.T + D.T @ X @ D)
            else:
                M += x[term.k] * (kappa if term.kappa else 1.0) * term.Q
        return (M + M.T) / 2


def _solve_clarabel(builder: Builder, kappa: float) -> tuple:
    """Clarabel's native API (no cvxpy compile) on the dual problem: ``(status, x, raw status, iterations)``.

    The problem ``min qᵀx, Ax + s = b, s ∈ K`` is given to Clarabel as its dual ``min bᵀz, Aᵀz = −q, z ∈ K``
    (x is the multiplier of the equalities, with the opposite sign): on the decomposed certificate of the paper's
    example this takes 12–17 s of CPU where the primal form takes 130–175 s (Clarabel factorises a KKT matrix whose
    dense blocks are the cones; in the dual form the many selections become the identity).  One thread (the
    machine's cores are shared, and more threads were not faster).  The primal is infeasible exactly when the
    dual form is unbounded: Clarabel's ``DualInfeasible`` of the dual form.
    """
    import clarabel
    import scipy.sparse as sp

    A, b, q, cones = builder.matrices(kappa)
    m, n = A.shape
    merged = [("zero", n)]
    for kind, size in cones:
        if kind == "nn" and merged[-1][0] == "nn":
            merged[-1] = ("nn", merged[-1][1] + size)
        else:
            merged.append((kind, size))
    cl = [clarabel.ZeroConeT(s) if k == "zero" else clarabel.PSDTriangleConeT(s) if k == "psd"
          else clarabel.NonnegativeConeT(s) for k, s in merged]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_threads = 1
    Ad = sp.vstack([A.T, -sp.eye(m)]).tocsc()
    sol = clarabel.DefaultSolver(sp.csc_matrix((m, m)), b, Ad, np.concatenate([-q, np.zeros(m)]), cl, settings).solve()
    raw = str(sol.status)
    status = ("optimal" if raw in ("Solved", "AlmostSolved") else "infeasible" if raw == "DualInfeasible"
              else f"failed: Clarabel status {raw}")
    return status, -np.asarray(sol.z, dtype=float)[:n], raw, int(sol.iterations)


def _sdpa_form(builder: Builder, kappa: float) -> tuple:
    """SDPAP's ``A x − b ∈ J`` (x free): the nonnegative rows, then every PSD block as its full column-major
    vec, each block scaled to unit largest coefficient (an LMI times a positive number is the same LMI; unscaled
    blocks cost SDPA its accuracy)."""
    import scipy.sparse as sp

    A, b, q, cones = builder.matrices(kappa)
    A = A.tocsr()
    nn, blocks, sizes, r0 = [], [], [], 0
    for kind, size in cones:
        T = size * (size + 1) // 2 if kind == "psd" else size
        if kind == "psd":
            blocks.append((r0, size))
            sizes.append(size)
        else:
            nn.extend(range(r0, r0 + size))
        r0 += T
    parts_A, parts_b = [], []
    Al, bl = -A[nn], -b[nn]
    w = 1.0 / np.maximum(abs(Al).max(axis=1).toarray().ravel(), 1e-300)
    parts_A.append(sp.diags(w) @ Al)
    parts_b.append(w * bl)
    for r0, s in blocks:
        T = s * (s + 1) // 2
        ii, jj = _tri(s)
        off = ii != jj
        src = np.concatenate([np.arange(T), np.flatnonzero(off)])
        dst = np.concatenate([jj * s + ii, (ii * s + jj)[off]])
        scale = np.where(off, 1.0 / SQRT2, 1.0)
        unpack = sp.csr_matrix((np.concatenate([scale, scale[off]]), (dst, src)), shape=(s * s, T))
        Ab, bb = -(unpack @ A[r0:r0 + T]), -(unpack @ b[r0:r0 + T])
        w = 1.0 / max(abs(Ab).max(), 1e-300)
        parts_A.append(w * Ab)
        parts_b.append(w * bb)
    return sp.vstack(parts_A).tocsc(), np.concatenate(parts_b), q, len(nn), tuple(sizes)


#: SDPA's final phases read as a solution (the re-check decides) and as a proof of infeasibility.
_SDPA_SOLVED = ("pdOPT", "pdFEAS", "pFEAS")
_SDPA_INFEASIBLE = ("pINF_dFEAS", "dUNBD", "pdINF")


@contextlib.contextmanager
def _quiet_fd(fd: int):
    """Send the file descriptor ``fd`` to the null device while the block runs (SDPA's C++ code writes its
    step-length notes straight to the process's stdout, past ``print: no``; they are the solver's path, not
    results, and would land in whatever captures the process's output)."""
    import os
    import sys

    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _solve_sdpa(builder: Builder, kappa: float) -> tuple:
    """SDPA through sdpa-python (``sdpap``): ``(status, x, raw status, iterations)``."""
    import warnings

    import scipy.sparse as sp
    import sdpap
    from sdpap import SymCone

    AA, bb, q, nl, sizes = _sdpa_form(builder, kappa)
    # its C++ notes go to the process's own stdout (fd 1); its Python layer prints an ARPACK failure of its own
    # recomputation of the feasibility errors (sys.stdout): the solver's path, not results (the re-check decides)
    with warnings.catch_warnings(), _quiet_fd(1), _quiet_fd(2), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore", RuntimeWarning)  # its own recomputation of the feasibility errors
        x, _, _, _, info = sdpap.solve(AA, sp.csc_matrix(bb).T, sp.csc_matrix(q).T, SymCone(f=AA.shape[1]),
                                       SymCone(l=nl, s=sizes), {"print": "no", "numThreads": 1})
    raw = str(info.get("phasevalue", "noINFO"))
    x = np.asarray(x.todense() if sp.issparse(x) else x, dtype=float).ravel()
    status = ("optimal" if raw in _SDPA_SOLVED else "infeasible" if raw in _SDPA_INFEASIBLE
              else f"failed: SDPA phase {raw}")
    return status, x, raw, int(info.get("iteration", 0))
