"""A slow, obviously correct reference simulator: one agent, one neighbour, one message at a time.

It is the oracle the library's simulators are checked against (tests/test_simulate.py and
the fast-engine tests).  It shares nothing with petlab's stepping code: G and Γ come from
an augmented ``scipy.linalg.expm``, every model is a separate vector in a dict keyed by
(owner, subject), every quantity of eq:kekz / eq:deltadel is written out term by term.
From petlab it takes only the design's data (A, B, P, F = −BᵀP, c, the adjacency), the delay
model objects (their draws) and, for a user's rule, the Strategy/RuleContext interface.  Every
constant of Theorems 2 and 3 (β, λ_min(L̂), λ̄, G^p, (G − I)G^{p−1}, E, Υ, Υ_h, b_e, V_M, z̄_i,
the constant terms, the coefficients of eq:eta / eq:etadel) is computed here from the paper's
printed definitions, with this file's own linear algebra and quadrature
(:func:`theorem3_reference`, :func:`eta_reference`); tests/test_reference.py checks from the
syntax tree that no other name is imported from petlab.

Rules: the built-in names are written out here term by term, from the paper; any other
:class:`petlab.Strategy` instance is evaluated through its declared terms by a generic path of
this file's own (quadratic forms, norms, constants, and an internal variable per agent); a name
this file does not know raises.
"""

from __future__ import annotations

import numpy as np
import scipy.integrate as sint
import scipy.linalg as sla

from petlab.delays import make_delay_model
from petlab.strategies import RuleContext, Strategy

BUILT_IN = ("theorem2", "theorem3", "theorem3-state", "periodic", "zoh", "zoh-theorem2")


def _expm_pair(A, B, h):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    X = sla.expm(M * h)
    return X[:n, :n], X[:n, n:]


def reference_simulate(system, x0, *, sampling_period, horizon, strategy, eta, sigma=0.5, b=1.0,
                       delay_bound=None, delays=None, seed=0, loss_probability=0.0, blackouts=(), dead_time=0):
    """Return dict with x (steps+1, N, n), triggered (steps+1, N), delta, threshold, messages list."""
    if isinstance(strategy, Strategy) and strategy.name in BUILT_IN and type(strategy).__module__ == "petlab.strategies":
        strategy = strategy.name
    if isinstance(strategy, str):
        if strategy not in BUILT_IN:
            raise ValueError(f"the reference simulator does not know the strategy {strategy!r}")
        name, user = strategy, None
    elif isinstance(strategy, Strategy):
        name, user = None, strategy
    else:
        raise TypeError(f"strategy must be a name or a Strategy; got {type(strategy).__name__}")
    h = float(sampling_period)
    steps = int(np.ceil(horizon / h - 1e-9))
    dmodel = make_delay_model(delays)
    if delay_bound is None:
        delay_bound = dmodel.max_seconds if np.isfinite(dmodel.max_seconds) else 0.0
    A, B, P, F = system.A, system.B, system.P, system.F
    c, c1 = system.c, 2 * system.c
    PBBP = P @ B @ B.T @ P
    N, n = system.N, system.n
    G, Gam = _expm_pair(A, B, h)
    held = name in ("zoh", "zoh-theorem2") or (user is not None and not user.propagate_models)
    Mm = np.eye(n) if held else G
    nbrs = {i: [j - 1 for j in system.graph.neighbors(i + 1)] for i in range(N)}
    Ni = {i: len(nbrs[i]) for i in range(N)}  # |𝒩_i| (the paper's N_i in eq:kekz: a count, not a weight)
    adj = system.graph.adjacency  # a_ij: z_i, z̆_i and u_i are weighted sums over the neighbours
    a = {(i, j): float(adj[i, j]) for i in range(N) for j in nbrs[i]}
    lb = lambda_bar_reference(system)
    p_bound = int(np.ceil(delay_bound / h - 1e-9))
    k3 = None
    if name in ("theorem3", "theorem3-state"):
        k3 = theorem3_reference(system, x0, h, delay_bound, b, eta, strict=name == "theorem3")
    if name == "zoh" and p_bound < 1:
        raise ValueError("zoh needs delay_bound >= sampling_period")
    rule = None
    if user is not None:
        ctx = RuleContext(system=system, x0=np.asarray(x0, dtype=float), h=h, eta=eta, sigma=sigma, b=b,
                          delay_bound=delay_bound, p=p_bound, G=Mm, lambda_bar=lb)
        rule = _DeclaredRule(user, ctx, N)
    always = name == "periodic" or (user is not None and user.always)
    ss = np.random.SeedSequence(seed)
    delay_rng, loss_rng = (np.random.default_rng(s) for s in ss.spawn(2))

    def q(v):
        return float(v @ PBBP @ v)

    x = {i: np.array(x0[i], dtype=float) for i in range(N)}
    y = {}  # y[(owner, subject)]: model of `subject` kept by `owner`; (i, i) is y_ii
    last = {}
    for i in range(N):
        y[(i, i)] = x[i].copy()
        for j in nbrs[i]:
            y[(i, j)] = x[j].copy()
            last[(i, j)] = 0
    inbox = []  # (arrival_step, receiver, sender, send_step, value)
    X = np.zeros((steps + 1, N, n))
    TRIG = np.zeros((steps + 1, N), dtype=bool)
    DEL = np.zeros((steps + 1, N))
    THR = np.zeros((steps + 1, N))
    msgs = []
    xprev = yprev = None
    z_trig = {}
    last_broadcast = {i: 0 for i in range(N)}  # the initial exchange is every agent's first broadcast
    for mu in range(steps + 1):
        for i in range(N):
            X[mu, i] = x[i]
        if mu == 0:
            TRIG[0] = True
            for i in range(N):
                for j in nbrs[i]:
                    msgs.append((i + 1, j + 1, 0, 0, 0))
            for i in range(N):
                z = sum(a[(i, j)] * (x[i] - y[(i, j)]) for j in nbrs[i])
                if rule is None:
                    THR[0, i] = sigma * c1 * q(z) + eta
                else:
                    zero = np.zeros(n)
                    THR[0, i] = rule.threshold(i, {"e": zero, "z": z, "z_breve": zero, "e_breve": zero})
                z_trig[i] = z
        else:
            # arrivals
            keep = []
            for (arr, r, s, sent, val) in inbox:
                if arr == mu:
                    if sent > last[(r, s)]:
                        y[(r, s)] = np.linalg.matrix_power(Mm, mu - sent) @ val
                        last[(r, s)] = sent
                else:
                    keep.append((arr, r, s, sent, val))
            inbox = keep
            fire = []
            for i in range(N):
                z = np.zeros(n)
                zc = np.zeros(n)
                xc = xprev[i] - x[i]
                for j in nbrs[i]:
                    z += a[(i, j)] * (x[i] - y[(i, j)])
                    yc_j = yprev[(i, j)] - Mm @ yprev[(i, j)]
                    zc += a[(i, j)] * (xc - yc_j)
                e = y[(i, i)] - x[i]
                ec = (yprev[(i, i)] - Mm @ yprev[(i, i)]) - xc
                thr = sigma * c1 * q(z) + eta
                z_trig[i] = z
                if rule is not None:
                    vec = {"e": e, "z": z, "z_breve": zc, "e_breve": ec}
                    thr = rule.threshold(i, vec)
                    dl = 0.0 if always else rule.delta(i, vec)
                elif name == "periodic":
                    dl = 0.0
                elif name == "theorem2" or name == "zoh-theorem2":
                    dl = (c * Ni[i] * (b * (N - 1) + (3 * N - 1) / b) * q(e)
                          + c1 * (1 + 2 * b * Ni[i]) * q(zc)
                          + c * Ni[i] * ((N + 1) / b + 3 * b * (N - 1)) * q(ec))
                elif name == "zoh":
                    dl = c1 * (1 + b) ** 2 * q(zc) + c1 * (1 + 1 / b) * lb * float(e @ e)
                else:
                    Gpe = k3.Gp @ e
                    De = k3.GmIGp1 @ e
                    dl = c1 * (1 + b) ** 2 * q(zc)
                    dd = float(Gpe @ Gpe)
                    dc = float(De @ De)
                    if name == "theorem3":
                        uz = k3.Upsilon * k3.zbar[i]
                        kz = k3.K * k3.zbar[i]
                        dd += 2 * np.linalg.norm(Gpe) * uz + uz ** 2
                        dc += 2 * np.linalg.norm(De) * kz + kz ** 2
                    dl += c1 * (1 + 1 / b) * lb * dd + c1 * (1 + b) * (1 + 1 / b) * lb * dc
                DEL[mu, i], THR[mu, i] = dl, thr
                blocked = any(a - 1 == i and t0 <= mu * h + 1e-12 and mu * h < t1 - 1e-12 for a, t0, t1 in blackouts)
                resting = mu - last_broadcast[i] < dead_time  # the rule's dead time (steps)
                if (always or dl > thr) and not blocked and not resting:
                    fire.append(i)
            for i in fire:
                TRIG[mu, i] = True
                last_broadcast[i] = mu
                y[(i, i)] = x[i].copy()
                rec = np.array(nbrs[i])
                p = dmodel.draw_steps(i, rec, mu, delay_rng, h)
                lost = (loss_rng.random(len(rec)) < loss_probability) if loss_probability > 0 else [False] * len(rec)
                for j, pj, lj in zip(rec, p, lost):
                    msgs.append((i + 1, int(j) + 1, mu, int(pj), -1 if lj else mu + int(pj)))
                    if lj:
                        continue
                    if pj == 0:
                        y[(int(j), i)] = x[i].copy()
                        last[(int(j), i)] = mu
                    else:
                        inbox.append((mu + int(pj), int(j), i, mu, x[i].copy()))
        if mu == steps:
            break
        if rule is not None and rule.internal is not None:
            for i in range(N):  # z_i as the trigger used it (before this instant's broadcasts)
                rule.advance(i, {"z": z_trig[i], "e_post": y[(i, i)] - x[i]})
        xprev = {i: x[i].copy() for i in range(N)}
        yprev = {k: v.copy() for k, v in y.items()}
        newx = {}
        for i in range(N):
            z = sum(a[(i, j)] * (x[i] - y[(i, j)]) for j in nbrs[i])
            u = c1 * F @ z
            newx[i] = G @ x[i] + Gam @ u
        x = newx
        y = {k: Mm @ v for k, v in y.items()}
    return {"x": X, "triggered": TRIG, "delta": DEL, "threshold": THR, "messages": msgs}


class _DeclaredRule:
    """A user's rule evaluated from its declared terms, with this file's own arithmetic."""

    def __init__(self, strategy, ctx, N):
        self.delta_terms = [] if strategy.always else list(strategy.delta_terms(ctx))
        self.threshold_terms = list(strategy.threshold_terms(ctx))
        self.internal = strategy.internal(ctx)
        self.xi = None
        if self.internal is not None:
            self.xi = [float(v) for v in np.broadcast_to(np.asarray(self.internal.initial, dtype=float), (N,))]

    @staticmethod
    def _coef(term, i):
        c = np.asarray(term.coefficient, dtype=float)
        return float(c) if c.ndim == 0 else float(c[i])

    def _sum(self, terms, i, vec):
        total = 0.0
        for t in terms:
            c = self._coef(t, i)
            if t.kind == "const":
                total += c
            elif t.kind == "internal":
                total += c * self.xi[i]
            elif t.kind == "quad":
                v = vec[t.vector]
                total += c * float(v @ t.matrix @ v)
            elif t.kind == "norm":
                total += c * float(np.linalg.norm(t.matrix @ vec[t.vector]))
            else:
                raise ValueError(f"unknown term kind {t.kind!r}")
        return total

    def delta(self, i, vec):
        return self._sum(self.delta_terms, i, vec)

    def threshold(self, i, vec):
        return self._sum(self.threshold_terms, i, vec)

    def advance(self, i, vec):
        self.xi[i] = self.internal.decay * self.xi[i] + self._sum(self.internal.forcing, i, vec)


# -- the constants of Theorems 2 and 3, from the paper's printed definitions -----------------------------------
# Nothing below calls petlab: the inputs are the design's matrices (A, B, P, F, c) and the graph's adjacency.
class Reference:
    """A plain record of named values (what :func:`theorem3_reference` and :func:`eta_reference` return)."""

    def __init__(self, **values):
        self.__dict__.update(values)

    def __repr__(self):
        return "Reference(" + ", ".join(sorted(self.__dict__)) + ")"


def _laplacian(adj):
    """ℒ = D − 𝒜 (in-degree on the diagonal) from the adjacency 𝒜."""
    adj = np.asarray(adj, dtype=float)
    return np.diag(adj.sum(axis=1)) - adj


def _spectral_norm(M):
    return float(np.sqrt(np.max(np.linalg.eigvalsh(M.T @ M))))


def lambda_bar_reference(system):
    """λ̄ = λ_max(𝒜² ⊗ PBBᵀP) (under eq:deltacur): the Kronecker product itself up to 400 rows, above that
    ρ(𝒜)² λ_max(PBBᵀP) (both factors are positive semidefinite; tests/test_reference.py checks the two agree)."""
    adj = np.asarray(system.graph.adjacency, dtype=float)
    P, B = np.asarray(system.P, dtype=float), np.asarray(system.B, dtype=float)
    PBBP = P @ B @ B.T @ P
    PBBP = (PBBP + PBBP.T) / 2
    if adj.shape[0] * P.shape[0] <= 400:
        return float(np.linalg.eigvalsh(np.kron(adj @ adj, PBBP))[-1])
    rho = float(np.max(np.abs(np.linalg.eigvalsh(adj))))
    return rho**2 * float(np.linalg.eigvalsh(PBBP)[-1])


def theorem1_reference(system, x0=None):
    """ℒ, L̂ = ℒ ⊗ P, λ_max(ℒ), the smallest non-zero eigenvalue of L̂, β = λ_min≠0(−L̄)/λ_max(L̂) with
    L̄ = L̂A_c + A_cᵀL̂, A_c = I ⊗ A + cℒ ⊗ BF (Theorems 1-2), and V(0) = x(0)ᵀL̂x(0) (eq:LyapV) when x0 is given."""
    A, B, P, F = (np.asarray(M, dtype=float) for M in (system.A, system.B, system.P, system.F))
    c = float(system.c)
    L = _laplacian(system.graph.adjacency)
    N = L.shape[0]
    Lhat = np.kron(L, P)
    w_hat = np.linalg.eigvalsh(Lhat)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(w_hat))))
    lmin_hat = float(w_hat[w_hat > tol].min())
    Ac = np.kron(np.eye(N), A) + c * np.kron(L, B @ F)
    Lbar = Lhat @ Ac + Ac.T @ Lhat
    w_bar = np.linalg.eigvalsh(-(Lbar + Lbar.T) / 2)
    tol_bar = 1e-9 * max(1.0, float(np.max(np.abs(w_bar))))
    beta = float(w_bar[w_bar > tol_bar].min()) / float(w_hat[-1])
    out = Reference(L=L, Lhat=Lhat, N=N, n=A.shape[0], lambda_max_L=float(np.linalg.eigvalsh(L)[-1]),
                    lambda_min_Lhat=lmin_hat, beta=beta, Ni=np.count_nonzero(np.asarray(system.graph.adjacency), axis=1))
    if x0 is not None:
        chi = np.asarray(x0, dtype=float).reshape(-1)
        out.V0 = float(chi @ Lhat @ chi)
    return out


def upsilon_reference(system, tau):
    """Υ(τ) = ∫_0^τ ‖e^{A(τ−s)} cBF‖ ds (under eq:deltacur), by scipy's quad on the integrand as printed."""
    if tau <= 0:
        return 0.0
    A = np.asarray(system.A, dtype=float)
    cBF = float(system.c) * np.asarray(system.B, dtype=float) @ np.asarray(system.F, dtype=float)
    val, err = sint.quad(lambda s: _spectral_norm(sla.expm(A * (tau - s)) @ cBF), 0.0, tau, epsabs=0.0,
                         epsrel=1e-12, limit=200)
    assert err <= 1e-9 * max(val, 1e-300), (val, err)
    return float(val)


def theorem3_reference(system, x0, h, d, b, eta, *, strict=True):
    """Every constant eq:deltadd, eq:deltacur and eq:etadel use, from their definitions under eq:deltacur.

    ``p = ⌈d/h⌉`` (d acts as ``p h``); G^p and (G − I)G^{p−1} by repeated multiplication; E = cΓ(h)F from the
    augmented exponential; Υ = Υ(ph), Υ_h = Υ((p−1)h) by :func:`upsilon_reference`; b_e, V_M, z̄_i,
    K = ‖G − I‖Υ_h + ‖E‖ and the constant terms ``c₁(1+1/b)λ̄(Υz̄_i)² + c₁(1+b)(1+1/b)λ̄(Kz̄_i)²``.
    With ``strict`` a failed ``Υ < 1/b_e`` (any agent) raises ValueError; otherwise every z̄_i is NaN.
    """
    t1 = theorem1_reference(system, x0)
    A, B, F = (np.asarray(M, dtype=float) for M in (system.A, system.B, system.F))
    c = float(system.c)
    c1 = 2 * c
    n, N = t1.n, t1.N
    p = int(np.ceil(d / h - 1e-9))
    if p < 1:
        raise ValueError(f"Theorem 3 needs d >= h; got d = {d}, h = {h}")
    G, Gam = _expm_pair(A, B, h)
    Gp = np.eye(n)
    for _ in range(p):
        Gp = Gp @ G
    Gp1 = np.eye(n)
    for _ in range(p - 1):
        Gp1 = Gp1 @ G
    GmIGp1 = (G - np.eye(n)) @ Gp1
    E = c * Gam @ F
    Ups = upsilon_reference(system, p * h)
    Ups_h = upsilon_reference(system, (p - 1) * h)
    be = np.sqrt(t1.Ni * N * (N - 1) * (b / 2 + 1 / (2 * b)))
    VM = max(t1.V0, N * eta / t1.beta)
    lb = lambda_bar_reference(system)
    ok = be * Ups < 1
    if strict and not np.all(ok):
        raise ValueError(f"Theorem 3 needs Upsilon < 1/b_e; b_e Upsilon = {be * Ups}")
    # Theorem 3 assumes Υ < 1/b_e for every agent: if one agent fails it, no z̄_i is defined
    zbar = (t1.lambda_max_L / (1 - be * Ups) * np.sqrt(VM / t1.lambda_min_Lhat) if np.all(ok)
            else np.full(N, np.nan))
    nE, nGmI = _spectral_norm(E), _spectral_norm(G - np.eye(n))
    K = nGmI * Ups_h + nE
    const = c1 * (1 + 1 / b) * lb * (Ups * zbar) ** 2 + c1 * (1 + b) * (1 + 1 / b) * lb * (K * zbar) ** 2
    return Reference(p=p, d=p * h, G=G, Gp=Gp, GmIGp1=GmIGp1, E=E, Upsilon=Ups, Upsilon_h=Ups_h, b_e=be, V0=t1.V0,
                     V_M=VM, beta=t1.beta, lambda_bar=lb, zbar=zbar, K=K, norm_E=nE, norm_GmI=nGmI,
                     constant_terms=const, lambda_min_Lhat=t1.lambda_min_Lhat, lambda_max_L=t1.lambda_max_L)


def eta_reference(system, x0, h, b, d=None, *, include_lambda_bar=False):
    """The coefficients K_i of ``η > K_i V_M`` of eq:eta (``d is None``) or eq:etadel, per agent, and the slope
    ``max_i K_i N/β``, from the printed right-hand sides (z̄_i² = K·V_M: each term divided by V_M)."""
    t1 = theorem1_reference(system, x0)
    A, B, P = (np.asarray(M, dtype=float) for M in (system.A, system.B, system.P))
    c1 = 2 * float(system.c)
    N, Ni = t1.N, t1.Ni.astype(float)
    nPBBP = _spectral_norm(P @ B @ B.T @ P)
    be = np.sqrt(Ni * N * (N - 1) * (b / 2 + 1 / (2 * b)))
    L2 = t1.lambda_max_L**2 / t1.lambda_min_Lhat  # z̄_i²/V_M of eq:zibar
    if d is None:
        nE = _spectral_norm(float(system.c) * _expm_pair(A, B, h)[1] @ np.asarray(system.F, dtype=float)) if h > 0 else 0.0
        terms = [2 * c1 * Ni * (b * (N - 1) + N / b) * nE**2 * nPBBP * L2,
                 c1 * (1 + 2 * b * Ni) * (2 + be * nE) ** 2 * nPBBP * L2]
    else:
        k = theorem3_reference(system, x0, h, d, b, 1.0, strict=False)
        lb = k.lambda_bar if include_lambda_bar else 1.0
        with np.errstate(divide="ignore"):  # Theorem 3's z̄_i²/V_M; undefined (inf) where b_eΥ ≥ 1
            z2 = np.where(be * k.Upsilon < 1, L2 / (1 - be * k.Upsilon) ** 2, np.inf)
        terms = [c1 * (1 + b) ** 2 * nPBBP * L2 * (1 / (1 - be * k.Upsilon) + 1 / (1 - be * k.Upsilon_h)) ** 2,
                 lb * c1 * (1 + 1 / b) * (_spectral_norm(k.Gp) + 1) ** 2 * k.Upsilon**2 * z2,
                 lb * c1 * (1 + b) * (1 + 1 / b) * (_spectral_norm(k.GmIGp1) * k.Upsilon + k.norm_GmI * k.Upsilon_h
                                                    + k.norm_E) ** 2 * z2]
        if not (np.all(be * k.Upsilon < 1) and np.all(be * k.Upsilon_h < 1)):
            terms = [np.full(N, np.inf)] + terms[1:]
    coef = np.sum(terms, axis=0)
    return Reference(terms=terms, coefficients=coef, slope=float(np.max(coef)) * N / t1.beta, V0=t1.V0,
                     beta=t1.beta, eta_min=float(np.max(coef)) * t1.V0)


# -- comparing a run with the oracle's (the tests that check the library against it share these) -------------------
def rel_error(a, b):
    """``max|a − b| / max|b|`` (absolute where b is all zero)."""
    scale = np.abs(b).max()
    return np.abs(a - b).max() / (scale if scale > 0 else 1.0)


def message_rows(m):
    """Messages (a result's array or the oracle's dict) as rows (sender, receiver, event step, delay, arrival step),
    sorted."""
    if isinstance(m, dict):
        m = np.column_stack([m[k] for k in ("sender", "receiver", "event_step", "delay_steps", "arrival_step")])
    m = np.asarray(m).reshape(-1, 5)
    return m[np.lexsort(m.T[::-1])]
