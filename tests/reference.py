"""A slow, obviously correct reference simulator: one agent, one neighbour, one message at a time.

It is the oracle the library's simulators are checked against (tests/test_simulate.py and
the fast-engine tests).  It shares nothing with petlab's stepping code: G and Γ come from
an augmented ``scipy.linalg.expm``, every model is a separate vector in a dict keyed by
(owner, subject), every quantity of eq:kekz / eq:deltadel is written out term by term.
Only the delay model objects, Theorem 3's constants (tested on their own) and the
design (P, F, c) are taken from petlab.

Rules: the built-in names are written out here term by term, from the paper; any other
:class:`petlab.Strategy` instance is evaluated through its declared terms by a generic path of
this file's own (quadratic forms, norms, constants, and an internal variable per agent); a name
this file does not know raises.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from petlab.bounds import lambda_bar, theorem3_constants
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
                       delay_bound=None, delays=None, seed=0, loss_probability=0.0, blackouts=()):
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
    lb = lambda_bar(system)
    p_bound = int(np.ceil(delay_bound / h - 1e-9))
    k3 = None
    if name in ("theorem3", "theorem3-state"):
        k3 = theorem3_constants(system, x0, h, delay_bound, b, eta, strict=name == "theorem3")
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
                        uz = k3.Upsilon.value * k3.zbar[i]
                        kz = k3.K * k3.zbar[i]
                        dd += 2 * np.linalg.norm(Gpe) * uz + uz ** 2
                        dc += 2 * np.linalg.norm(De) * kz + kz ** 2
                    dl += c1 * (1 + 1 / b) * lb * dd + c1 * (1 + b) * (1 + 1 / b) * lb * dc
                DEL[mu, i], THR[mu, i] = dl, thr
                blocked = any(a - 1 == i and t0 <= mu * h + 1e-12 and mu * h < t1 - 1e-12 for a, t0, t1 in blackouts)
                if (always or dl > thr) and not blocked:
                    fire.append(i)
            for i in fire:
                TRIG[mu, i] = True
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
