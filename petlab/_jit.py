"""The numba-compiled functions of :mod:`petlab.kernel` (imported on first use; cached on disk by numba).

Kept at module level so that numba's on-disk cache (``__pycache__`` beside this file) serves every
later process; see :mod:`petlab.kernel` for what the kernel does.
"""

import math

import numba as nb
import numpy as np

from ._kernel_codes import (
    DONE,
    EXACT_DISAGREEMENT_N,
    NEED_DRAWS,
    NEED_SPACE,
    NONFINITE_STATE,
    NONFINITE_TRIGGER,
    PAUSED,
    REFRESH_EVERY,
)

njit = nb.njit(cache=True, nogil=True, error_model="numpy")

@njit
def eval_terms(kind, vec, mat, coef, i, V, xi_i):
    """Σ_t coef[t, i] · term_t (the terms of one rule at agent i); coef is the run's (T, N) slice."""
    total = 0.0
    n = V.shape[1]
    for t in range(kind.shape[0]):
        k = kind[t]
        if k == 2:
            total += coef[t, i]
            continue
        if k == 3:
            total += coef[t, i] * xi_i
            continue
        v = vec[t]
        if n == 2:  # the common planar case, unrolled (same order of operations as the loop below)
            v0 = V[v, 0]
            v1 = V[v, 1]
            s = v0 * (mat[t, 0, 0] * v0 + mat[t, 0, 1] * v1) + v1 * (mat[t, 1, 0] * v0 + mat[t, 1, 1] * v1)
        else:
            s = 0.0
            for a in range(n):
                acc = 0.0
                for c in range(n):
                    acc += mat[t, a, c] * V[v, c]
                s += V[v, a] * acc
        if k == 0:
            total += coef[t, i] * s
        else:
            total += coef[t, i] * math.sqrt(max(s, 0.0))
    return total

@njit
def pair_max(x):
    N, n = x.shape
    best = 0.0
    for i in range(N):
        for j in range(i + 1, N):
            s = 0.0
            for a in range(n):
                d = x[i, a] - x[j, a]
                s += d * d
            if s > best:
                best = s
    return math.sqrt(best)

@njit
def diameter(x):
    """Exact max_{i,j}‖x_i − x_j‖: farthest-point lower bound, then pairs among candidates."""
    N, n = x.shape
    if N <= EXACT_DISAGREEMENT_N:  # all pairs (allocation-free); above, the farthest-point bound prunes most
        return pair_max(x)
    cen = np.zeros(n)
    for i in range(N):
        for a in range(n):
            cen[a] += x[i, a]
    for a in range(n):
        cen[a] /= N
    r = np.empty(N)
    amax = 0
    for i in range(N):
        s = 0.0
        for a in range(n):
            d = x[i, a] - cen[a]
            s += d * d
        r[i] = math.sqrt(s)
        if r[i] > r[amax]:
            amax = i
    best = 0.0
    bidx = 0
    for i in range(N):
        s = 0.0
        for a in range(n):
            d = x[i, a] - x[amax, a]
            s += d * d
        if s > best:
            best, bidx = s, i
    for i in range(N):
        s = 0.0
        for a in range(n):
            d = x[i, a] - x[bidx, a]
            s += d * d
        if s > best:
            best = s
    rmax = r[amax]
    lower = math.sqrt(best) - rmax - 1e-12 * max(1.0, rmax)
    cand = np.flatnonzero(r >= lower)
    for p in range(cand.shape[0]):
        i = cand[p]
        for q in range(p + 1, cand.shape[0]):
            j = cand[q]
            s = 0.0
            for a in range(n):
                d = x[i, a] - x[j, a]
                s += d * d
            if s > best:
                best = s
    return math.sqrt(best)

@njit
def powers(Mm, count):
    """``T[k] = M^k`` for k < count (the table of model propagators, eq:yij_prop)."""
    n = Mm.shape[0]
    T = np.empty((count, n, n))
    for a in range(n):
        for c in range(n):
            T[0, a, c] = 1.0 if a == c else 0.0
    for k in range(1, count):
        for a in range(n):
            for c in range(n):
                acc = 0.0
                for b in range(n):
                    acc += T[k - 1, a, b] * Mm[b, c]
                T[k, a, c] = acc
    return T


@njit
def power_times(T, k, src, out, scratch):
    """``out = M^k src`` from the table ``T[j] = M^j`` (k beyond the table: in table-sized strides)."""
    n = src.shape[0]
    for a in range(n):
        scratch[a] = src[a]
    last = T.shape[0] - 1
    while k > last:
        for a in range(n):
            acc = 0.0
            for c in range(n):
                acc += T[last, a, c] * scratch[c]
            out[a] = acc
        for a in range(n):
            scratch[a] = out[a]
        k -= last
    for a in range(n):
        acc = 0.0
        for c in range(n):
            acc += T[k, a, c] * scratch[c]
        out[a] = acc


@njit
def form_sums(r, mu, unit_w, model_identity, Mpow, in_ptr, in_lnk, w, yn, last_send, aggbuf, agg, new, scr):
    """Every agent's ``Σ_j a_ij y_ji`` at instant μ, formed afresh from the models as sent:
    ``y_ji = M^{μ−s} x_j(t_s)`` (eq:yij_prop; ``y_ji`` itself when M = I)."""
    N, n = aggbuf.shape[1], aggbuf.shape[2]
    for i in range(N):
        for a in range(n):
            agg[a] = 0.0
        for k in range(in_ptr[i], in_ptr[i + 1]):
            l = in_lnk[k]
            wl = 1.0 if unit_w else w[l]
            if model_identity:
                for a in range(n):
                    agg[a] += wl * yn[r, l, a]
            else:
                power_times(Mpow, mu - last_send[r, l], yn[r, l], new, scr)
                for a in range(n):
                    agg[a] += wl * new[a]
        for a in range(n):
            aggbuf[r, i, a] = agg[a]


@njit
def run_one(r, mu_stop, lim, model, topo, rule, chan, draws, st, rec):
    """Advance run r from where it stopped (``st.mus[r]``, ``st.phases[r]``) to its end, ``mu_stop`` or a stop.

    Every sampling instant t_μ, in the order of :mod:`petlab.simulate`'s docstring (the oracle's order):

    0. *record* the sampled state: x, V of eq:LyapV (Q = P), the disagreement ``max_ij ‖x_i − x_j‖`` (every
       ``dis_every``-th instant above :data:`~petlab._kernel_codes.EXACT_DISAGREEMENT_N` agents);
    1. *arrivals* (μ ≥ 1): each message whose arrival step is μ restarts its link's model,
       ``y_ji ← M^{μ−s} x_j(t_s)`` (eq:yij_prop; a message older than the one last applied on its link is
       dropped), and the receiver's sum Σ_j a_ij y_ji follows;
    2. *trigger*: per agent the vectors e_i, z_i, z̆_i, ĕ_i (eq:eii, eq:zidelay, eq:curzidelay, eq:DExiyj), δ_i and
       the threshold from the rule's declared terms, and the decision ``δ_i > threshold_i`` (eq:DecCond,
       eq:CondDelay; at μ = 0 every agent: the initial exchange) unless within the dead time or blacked out;
    3. *broadcasts*: an agent that fires resets its own model, ``y_ii ← x_i``, and sends x_i on each out-link with
       one delay per broadcast (or per receiver) and one loss draw per message from the run's buffers; a zero delay
       is applied at once, the others are queued in a ring of buckets by arrival step (one slot per link and bucket:
       of two messages arriving at the same step the newer is kept); the models are recorded;
    4. *inputs* ``u_i = c₁F Σ_j a_ij (x_i − y_ji)`` (eq:newinputs) with the models after phase 3, and the rule's
       internal variable is advanced;
    5. *exact step* ``x ← G x + Γ u`` (eq:agents, G = e^{Ah}), ``y_ii ← M y_ii`` (eq:models), and the receivers'
       sums move by M (every REFRESH_EVERY-th instant, and at every instant when M = I, they are formed afresh from
       the models, so that rounding cannot accumulate in them).

    The phases stay in this one compiled body: as numba functions of their own (called or inlined) they cost 1.4–3.6
    times the kernel's time on the paper's example (the argument groups' arrays are bound and reference-counted at
    every call), against a 3 % budget.

    Parameters
    ----------
    r : int
        The run: the index into the leading axis of every array.
    mu_stop : int
        Pause at the start of this instant (status PAUSED; the driver's progress bar), unless 0 or already there.
    lim : RunLimits
        ``steps`` (the last instant), the tail window's first instant, the disagreement's stride.
    model : Model
        G, Γ, c₁F, M (G, or I for ZOH), the table M^k, whether M = I.
    topo : Topology
        The graph's links: in-links, weights, degrees, out-links, each link's sender and receiver.
    rule : Rule
        The declared terms of δ_i, of the threshold and of the internal forcing; the decay, always, the dead time.
    chan : Channels
        One delay per broadcast or per receiver, the loss probability, the delay bound, the blackouts.
    draws : Draws
        The run's buffered delay and loss draws (positions advance as they are used).
    st : State
        The state arrays; on return ``st.status[r]`` says why (DONE; PAUSED; NEED_DRAWS or NEED_SPACE: the driver
        refills or grows the buffers and calls again; NONFINITE_STATE or NONFINITE_TRIGGER with ``st.info[r]`` the
        instant and agent), ``st.mus[r]`` and ``st.phases[r]`` where the run resumes.
    rec : Record
        The recording arrays (empty ones record nothing).

    Notes
    -----
    For n = 2 (the paper's agents) the per-agent arithmetic is unrolled with the matrices in registers, in the
    same order of operations as the general loops, so both paths give the same bits.  The call never allocates
    per instant and never calls Python.
    """
    # -- the argument groups, unpacked once per call (kernel.py and _kernel_codes.py document each array) -------
    steps, tail_start, dis_every = lim
    G, Gam, K, Mm, Mpow, model_identity = model
    in_ptr, in_lnk, w, deg, out_ptr, out_lnk, snd, rcv = topo
    d_kind, d_vec, d_mat, d_coef = rule.delta
    t_kind, t_vec, t_mat, t_coef = rule.threshold
    f_kind, f_vec, f_mat, f_coef = rule.forcing
    xi_decay, always, dead = rule.xi_decay, rule.always, rule.dead
    same_delay, loss_q, p_bound, bo_agent, bo_mu0, bo_mu1 = chan
    dbuf, dpos, dlen, lbuf, lpos, llen = draws
    (x, xprev, ys, ysprev, yn, aggprev, aggbuf, zbuf, last_send, bk_len, bk_link, bk_slot, bk_sent, bk_val, inflight, xi,
     fire, mus, phases, status, info, count, last_ev, min_gap, n_lost, n_above, n_supp, dfinal, dmax, dtail) = st
    rec_every, X, VV, DIS, Pq, U, DEL, THR, Z, TRIG, SUPP, YS, YN, ev, ev_len, msg, msg_len = rec
    N, n = x.shape[1], x.shape[2]
    m = Gam.shape[1]
    E2 = yn.shape[1]
    QB = bk_len.shape[1]
    full = DEL.shape[1] > 0
    models = YS.shape[1] > 0
    log_msgs = msg.shape[1] > 0
    has_internal = f_kind.shape[0] > 0
    unit_w = True  # an unweighted graph (the common case): skip the weight lookups
    for k in range(w.shape[0]):
        if w[k] != 1.0:
            unit_w = False
    need_zc = False  # skip the discretisation errors a rule does not use
    need_ec = False
    for t in range(d_kind.shape[0]):
        if d_kind[t] < 2:
            need_zc = need_zc or d_vec[t] == 2
            need_ec = need_ec or d_vec[t] == 3
    for t in range(t_kind.shape[0]):
        if t_kind[t] < 2:
            need_zc = need_zc or t_vec[t] == 2
            need_ec = need_ec or t_vec[t] == 3
    refresh_every = REFRESH_EVERY
    two = n == 2  # the planar case: matrices in registers, loops unrolled (same order of operations)
    g00 = g01 = g10 = g11 = m00 = m01 = m10 = m11 = 0.0
    if two:
        g00, g01, g10, g11 = G[0, 0], G[0, 1], G[1, 0], G[1, 1]
        m00, m01, m10, m11 = Mm[0, 0], Mm[0, 1], Mm[1, 0], Mm[1, 1]
    V = np.zeros((5, n))  # e, z, z_breve, e_breve, e_post
    agg = np.empty(n)
    tmp = np.empty(n)
    ubuf = np.empty(m)
    old = np.empty(n)
    new = np.empty(n)
    scr = np.empty(n)
    mu = mus[r]
    phase = phases[r]
    if mu == 0 and phase == 0:
        form_sums(r, 0, unit_w, model_identity, Mpow, in_ptr, in_lnk, w, yn, last_send, aggbuf, agg, new, scr)
    while True:
        if phase == 0:
            if mu >= mu_stop and mu > 0:
                mus[r] = mu
                phases[r] = 0
                status[r] = PAUSED
                return
            # -- 0. record the sampled state ------------------------------------------
            recorded = rec_every > 0 and (mu % rec_every == 0 or mu == steps)
            idx = 0
            if recorded:
                idx = X.shape[1] - 1 if mu == steps else mu // rec_every
                for i in range(N):
                    for a in range(n):
                        X[r, idx, i, a] = x[r, i, a]
                vsum = 0.0  # eq:LyapV with Q = P: Σ over undirected edges a_ij (x_i − x_j)ᵀP(x_i − x_j)
                for i in range(N):
                    for k in range(in_ptr[i], in_ptr[i + 1]):
                        l = in_lnk[k]
                        j = snd[l]
                        if j < i:
                            for a in range(n):
                                acc = 0.0
                                for c in range(n):
                                    acc += Pq[a, c] * (x[r, i, c] - x[r, j, c])
                                vsum += w[l] * (x[r, i, a] - x[r, j, a]) * acc
                VV[r, idx] = vsum
            if recorded or mu == steps or (dis_every > 0 and mu % dis_every == 0):
                dnow = diameter(x[r])
                if recorded:
                    DIS[r, idx] = dnow
                if dnow > dmax[r]:
                    dmax[r] = dnow
                if mu >= tail_start and dnow > dtail[r]:
                    dtail[r] = dnow
                if mu == steps:
                    dfinal[r] = dnow
            # -- 1. arrivals --------------------------------------------------------------
            if mu > 0 and inflight[r] > 0:
                bq = mu % QB
                for k in range(bk_len[r, bq]):
                    l = bk_link[r, bq, k]
                    s = bk_sent[r, bq, k]
                    bk_slot[r, bq, l] = -1
                    if s > last_send[r, l]:
                        rc = rcv[l]
                        wl = 1.0 if unit_w else w[l]
                        if model_identity:
                            for a in range(n):
                                aggbuf[r, rc, a] += wl * (bk_val[r, bq, k, a] - yn[r, l, a])
                                yn[r, l, a] = bk_val[r, bq, k, a]
                        else:
                            # y_ji is kept as sent, x_j(t_s), and propagated on use: M^{μ−s} x_j(t_s)
                            power_times(Mpow, mu - last_send[r, l], yn[r, l], old, scr)
                            power_times(Mpow, mu - s, bk_val[r, bq, k], new, scr)
                            for a in range(n):
                                aggbuf[r, rc, a] += wl * (new[a] - old[a])  # the receiver's Σ_j a_ij y_ji
                                yn[r, l, a] = bk_val[r, bq, k, a]
                        last_send[r, l] = s
                inflight[r] -= bk_len[r, bq]
                bk_len[r, bq] = 0
            # -- 2. vectors and trigger ---------------------------------------------------
            for i in range(N):
                # Σ_j a_ij y_ji: carried from step 5 of the previous instant and kept current
                # through the arrivals (formed from the initial models before μ = 0)
                if two:
                    x0 = x[r, i, 0]
                    x1 = x[r, i, 1]
                    di = deg[i]
                    V[1, 0] = di * x0 - aggbuf[r, i, 0]
                    V[1, 1] = di * x1 - aggbuf[r, i, 1]
                    if has_internal:
                        zbuf[r, i, 0] = V[1, 0]
                        zbuf[r, i, 1] = V[1, 1]
                    if mu == 0:
                        V[0, 0] = V[0, 1] = V[2, 0] = V[2, 1] = V[3, 0] = V[3, 1] = 0.0
                    else:
                        V[0, 0] = ys[r, i, 0] - x0
                        V[0, 1] = ys[r, i, 1] - x1
                        xc0 = xprev[r, i, 0] - x0
                        xc1 = xprev[r, i, 1] - x1
                        yc0 = yc1 = ysc0 = ysc1 = 0.0
                        if not model_identity:
                            if need_zc:
                                p0 = aggprev[r, i, 0]
                                p1 = aggprev[r, i, 1]
                                yc0 = p0 - m00 * p0 - m01 * p1
                                yc1 = p1 - m10 * p0 - m11 * p1
                            if need_ec:
                                p0 = ysprev[r, i, 0]
                                p1 = ysprev[r, i, 1]
                                ysc0 = p0 - m00 * p0 - m01 * p1
                                ysc1 = p1 - m10 * p0 - m11 * p1
                        V[2, 0] = di * xc0 - yc0
                        V[2, 1] = di * xc1 - yc1
                        V[3, 0] = ysc0 - xc0
                        V[3, 1] = ysc1 - xc1
                else:
                    for a in range(n):
                        V[1, a] = deg[i] * x[r, i, a] - aggbuf[r, i, a]  # z_i
                        zbuf[r, i, a] = V[1, a]
                    if mu == 0:
                        for a in range(n):
                            V[0, a] = 0.0
                            V[2, a] = 0.0
                            V[3, a] = 0.0
                    else:
                        for a in range(n):
                            V[0, a] = ys[r, i, a] - x[r, i, a]  # e_ii before reset
                            xc = xprev[r, i, a] - x[r, i, a]  # x̆_i(t_μ⁻)
                            yc = 0.0
                            ysc = 0.0
                            if not model_identity:
                                if need_zc:
                                    yc = aggprev[r, i, a]
                                    for c in range(n):
                                        yc -= Mm[a, c] * aggprev[r, i, c]
                                if need_ec:
                                    ysc = ysprev[r, i, a]
                                    for c in range(n):
                                        ysc -= Mm[a, c] * ysprev[r, i, c]
                            V[2, a] = deg[i] * xc - yc  # z̆_i(t_μ⁻)
                            V[3, a] = ysc - xc  # ĕ_i(t_μ⁻)
                thr = eval_terms(t_kind, t_vec, t_mat, t_coef[r], i, V, xi[r, i])
                if mu == 0:
                    dl = 0.0
                    f = True
                else:
                    dl = 0.0 if always else eval_terms(d_kind, d_vec, d_mat, d_coef[r], i, V, xi[r, i])
                    if not (math.isfinite(dl) and math.isfinite(thr)):
                        status[r] = NONFINITE_TRIGGER
                        info[r, 0] = mu
                        info[r, 1] = i
                        mus[r] = mu
                        return
                    f = always or dl > thr
                    if f and mu - last_ev[r, i] < dead:
                        f = False  # the rule's dead time: no broadcast within `dead` steps of the last one
                    if f:
                        blocked = False
                        for q in range(bo_agent.shape[0]):
                            if bo_agent[q] == i and bo_mu0[q] <= mu and mu < bo_mu1[q]:
                                blocked = True
                        if blocked:
                            f = False
                            n_supp[r] += 1
                            if full:
                                SUPP[r, mu, i] = 1
                fire[r, i] = 1 if f else 0
                if full:
                    DEL[r, mu, i] = dl
                    THR[r, mu, i] = thr
                    TRIG[r, mu, i] = fire[r, i]
                    for a in range(n):
                        Z[r, mu, i, a] = V[1, a]
            phase = 1
        # -- 3. broadcasts ----------------------------------------------------------------
        nf = 0
        nd = 0
        nl = 0
        for i in range(N):
            if fire[r, i]:
                nf += 1
                od = out_ptr[i + 1] - out_ptr[i]
                nl += od
                nd += 1 if same_delay else od
        if mu > 0:
            if dlen[r] - dpos[r] < nd or (loss_q[r] > 0.0 and llen[r] - lpos[r] < nl):
                mus[r] = mu
                phases[r] = 1
                status[r] = NEED_DRAWS
                info[r, 0] = nd
                info[r, 1] = nl
                return
        if ev_len[r] + nf > ev.shape[1] or (log_msgs and mu > 0 and msg_len[r] + nl > msg.shape[1]):
            mus[r] = mu
            phases[r] = 1
            status[r] = NEED_SPACE
            info[r, 0] = nf
            info[r, 1] = nl
            return
        for i in range(N):
            if not fire[r, i]:
                continue
            e_ = ev_len[r]
            ev[r, e_, 0] = mu
            ev[r, e_, 1] = i
            ev_len[r] = e_ + 1
            if count[r, i] > 0 and mu - last_ev[r, i] < min_gap[r, i]:
                min_gap[r, i] = mu - last_ev[r, i]
            count[r, i] += 1
            last_ev[r, i] = mu
            for a in range(n):
                ys[r, i, a] = x[r, i, a]
            if mu == 0:
                continue  # the initial exchange: every model already holds x(0)
            p = 0
            if same_delay:
                p = dbuf[r, dpos[r]]
                dpos[r] += 1
            for k in range(out_ptr[i], out_ptr[i + 1]):
                l = out_lnk[k]
                if not same_delay:
                    p = dbuf[r, dpos[r]]
                    dpos[r] += 1
                lost = False
                if loss_q[r] > 0.0:
                    lost = lbuf[r, lpos[r]] < loss_q[r]
                    lpos[r] += 1
                if p > p_bound:
                    n_above[r] += 1
                if log_msgs:
                    g = msg_len[r]
                    msg[r, g, 0] = mu
                    msg[r, g, 1] = l
                    msg[r, g, 2] = p
                    msg[r, g, 3] = -1 if lost else mu + p
                    msg_len[r] = g + 1
                if lost:
                    n_lost[r] += 1
                    continue
                if p == 0:
                    rc = rcv[l]
                    if model_identity:
                        for a in range(n):
                            old[a] = yn[r, l, a]
                    else:
                        power_times(Mpow, mu - last_send[r, l], yn[r, l], old, scr)
                    for a in range(n):
                        aggbuf[r, rc, a] += w[l] * (x[r, i, a] - old[a])
                        yn[r, l, a] = x[r, i, a]
                    last_send[r, l] = mu
                else:
                    # one slot per (arrival step, link): a newer message arriving at the same
                    # step replaces an older one (newest send time wins)
                    bq = (mu + p) % QB
                    q = bk_slot[r, bq, l]
                    if q < 0:
                        q = bk_len[r, bq]
                        bk_link[r, bq, q] = l
                        bk_slot[r, bq, l] = q
                        bk_len[r, bq] = q + 1
                        inflight[r] += 1
                    bk_sent[r, bq, q] = mu
                    for a in range(n):
                        bk_val[r, bq, q, a] = x[r, i, a]
        if models:
            for i in range(N):
                for a in range(n):
                    YS[r, mu, i, a] = ys[r, i, a]
            for l in range(E2):
                if model_identity:
                    for a in range(n):
                        YN[r, mu, l, a] = yn[r, l, a]
                else:
                    power_times(Mpow, mu - last_send[r, l], yn[r, l], YN[r, mu, l], scr)
        if mu == steps:
            mus[r] = mu
            phases[r] = 2
            status[r] = DONE
            return
        # -- 4. inputs and internal variables; 5. exact step -----------------------------------
        bad = -1
        for i in range(N):
            if two and not has_internal:
                x0 = x[r, i, 0]
                x1 = x[r, i, 1]
                a0 = aggbuf[r, i, 0]
                a1 = aggbuf[r, i, 1]
                aggprev[r, i, 0] = a0
                aggprev[r, i, 1] = a1
                t0 = deg[i] * x0 - a0
                t1 = deg[i] * x1 - a1
                n0 = 0.0 + g00 * x0 + g01 * x1
                n1 = 0.0 + g10 * x0 + g11 * x1
                for b in range(m):
                    acc = 0.0 + K[b, 0] * t0 + K[b, 1] * t1
                    if full:
                        U[r, mu, i, b] = acc
                    n0 += Gam[0, b] * acc
                    n1 += Gam[1, b] * acc
                xprev[r, i, 0] = x0
                xprev[r, i, 1] = x1
                x[r, i, 0] = n0
                x[r, i, 1] = n1
                if not (math.isfinite(n0) and math.isfinite(n1)) and bad < 0:
                    bad = i
                s0 = ys[r, i, 0]
                s1 = ys[r, i, 1]
                ysprev[r, i, 0] = s0
                ysprev[r, i, 1] = s1
                if not model_identity:
                    ys[r, i, 0] = 0.0 + m00 * s0 + m01 * s1
                    ys[r, i, 1] = 0.0 + m10 * s0 + m11 * s1
                continue
            for a in range(n):
                aggprev[r, i, a] = aggbuf[r, i, a]
                tmp[a] = deg[i] * x[r, i, a] - aggbuf[r, i, a]  # z_i with the models after step 3
            if has_internal:
                for a in range(n):
                    V[1, a] = zbuf[r, i, a]
                    V[4, a] = ys[r, i, a] - x[r, i, a]
                xi[r, i] = xi_decay[r] * xi[r, i] + eval_terms(f_kind, f_vec, f_mat, f_coef[r], i, V, xi[r, i])
            for b in range(m):
                acc = 0.0
                for a in range(n):
                    acc += K[b, a] * tmp[a]
                ubuf[b] = acc
                if full:
                    U[r, mu, i, b] = acc
            for a in range(n):
                xprev[r, i, a] = x[r, i, a]
                ysprev[r, i, a] = ys[r, i, a]
            for a in range(n):
                acc = 0.0
                for c in range(n):
                    acc += G[a, c] * xprev[r, i, c]
                for b in range(m):
                    acc += Gam[a, b] * ubuf[b]
                x[r, i, a] = acc
                if not math.isfinite(acc) and bad < 0:
                    bad = i
            if not model_identity:
                for a in range(n):
                    acc = 0.0
                    for c in range(n):
                        acc += Mm[a, c] * ysprev[r, i, c]
                    ys[r, i, a] = acc
        # propagate the neighbours' models: only their sum Σ_j a_ij y_ji is carried from step to step
        # (y_ji ← M y_ji for every link is linear, so the sum moves by M too); a model itself is
        # kept as sent and propagated when a message replaces it (eq:yij_prop).  Every
        # REFRESH_EVERY-th instant (and at every instant when M = I) the sums are formed afresh from
        # the models, so that rounding cannot accumulate in them over a long run
        if model_identity or (mu + 1) % refresh_every == 0:
            form_sums(r, mu + 1, unit_w, model_identity, Mpow, in_ptr, in_lnk, w, yn, last_send, aggbuf, agg, new,
                      scr)
        else:
            for i in range(N):
                if two:
                    a0 = aggbuf[r, i, 0]
                    a1 = aggbuf[r, i, 1]
                    aggbuf[r, i, 0] = 0.0 + m00 * a0 + m01 * a1
                    aggbuf[r, i, 1] = 0.0 + m10 * a0 + m11 * a1
                    continue
                for a in range(n):
                    tmp[a] = aggbuf[r, i, a]
                for a in range(n):
                    acc = 0.0
                    for c in range(n):
                        acc += Mm[a, c] * tmp[c]
                    aggbuf[r, i, a] = acc
        mu += 1
        phase = 0
        if bad >= 0:
            mus[r] = mu
            status[r] = NONFINITE_STATE
            info[r, 0] = mu
            info[r, 1] = bad
            return
