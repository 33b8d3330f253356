"""A slow, obviously correct reference simulator: one agent, one neighbour, one message at a time.

It is the oracle the library's simulators are checked against (tests/test_simulate.py and
the fast-engine tests).  It shares nothing with petlab's stepping code: G and Γ come from
an augmented ``scipy.linalg.expm``, every model is a separate vector in a dict keyed by
(owner, subject), every quantity of eq:kekz / eq:deltadel is written out term by term.
Only the delay model objects, Theorem 3's constants (tested on their own) and the
design (P, F, c) are taken from petlab.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from petlab.bounds import lambda_bar, theorem3_constants
from petlab.delays import make_delay_model, seconds_to_steps
from petlab.strategies import get_strategy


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
    strat = get_strategy(strategy)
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
    Mm = G if strat.propagate_models else np.eye(n)
    nbrs = {i: [j - 1 for j in system.graph.neighbors(i + 1)] for i in range(N)}
    Ni = {i: len(nbrs[i]) for i in range(N)}
    lb = lambda_bar(system)
    k3 = None
    if strat.needs_theorem3:
        k3 = theorem3_constants(system, x0, h, delay_bound, b, eta, strict=strat.include_constants)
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
    for mu in range(steps + 1):
        for i in range(N):
            X[mu, i] = x[i]
        if mu == 0:
            TRIG[0] = True
            for i in range(N):
                for j in nbrs[i]:
                    msgs.append((i + 1, j + 1, 0, 0, 0))
            for i in range(N):
                z = sum(x[i] - y[(i, j)] for j in nbrs[i])
                THR[0, i] = sigma * c1 * q(z) + eta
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
                    z += x[i] - y[(i, j)]
                    yc_j = yprev[(i, j)] - Mm @ yprev[(i, j)]
                    zc += xc - yc_j
                e = y[(i, i)] - x[i]
                ec = (yprev[(i, i)] - Mm @ yprev[(i, i)]) - xc
                thr = sigma * c1 * q(z) + eta
                name = strat.name
                if name == "periodic":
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
                if (name == "periodic" or dl > thr) and not blocked:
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
        xprev = {i: x[i].copy() for i in range(N)}
        yprev = {k: v.copy() for k, v in y.items()}
        newx = {}
        for i in range(N):
            z = sum(x[i] - y[(i, j)] for j in nbrs[i])
            u = c1 * F @ z
            newx[i] = G @ x[i] + Gam @ u
        x = newx
        y = {k: Mm @ v for k, v in y.items()}
    return {"x": X, "triggered": TRIG, "delta": DEL, "threshold": THR, "messages": msgs}
