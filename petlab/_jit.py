"""The numba-compiled functions of :mod:`petlab.kernel` (imported on first use; cached on disk by numba).

Kept at module level so that numba's on-disk cache (``__pycache__`` beside this file) serves every
later process; see :mod:`petlab.kernel` for what the kernel does.
"""

import math

import numba as nb
import numpy as np

from .kernel import DONE, EXACT_DISAGREEMENT_N, NEED_DRAWS, NEED_SPACE, NONFINITE_STATE, NONFINITE_TRIGGER, PAUSED

njit = nb.njit(cache=True, nogil=True, error_model="numpy")

@njit
def eval_terms(kind, vec, mat, coef, r, i, V, xi_i):
    total = 0.0
    n = V.shape[1]
    for t in range(kind.shape[0]):
        k = kind[t]
        if k == 2:
            total += coef[r, t, i]
            continue
        if k == 3:
            total += coef[r, t, i] * xi_i
            continue
        v = vec[t]
        s = 0.0
        for a in range(n):
            acc = 0.0
            for c in range(n):
                acc += mat[t, a, c] * V[v, c]
            s += V[v, a] * acc
        if k == 0:
            total += coef[r, t, i] * s
        else:
            total += coef[r, t, i] * math.sqrt(max(s, 0.0))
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
def run_one(r, steps, mu_stop, G, Gam, K, Mm, Mpow, model_identity,
            in_ptr, in_lnk, w, deg, out_ptr, out_lnk, snd, rcv,
            d_kind, d_vec, d_mat, d_coef, t_kind, t_vec, t_mat, t_coef, f_kind, f_vec, f_mat, f_coef,
            xi_decay, always, same_delay, loss_q, p_bound, tail_start, dis_every,
            bo_agent, bo_mu0, bo_mu1,
            dbuf, dpos, dlen, lbuf, lpos, llen,
            x, xprev, ys, ysprev, yn, aggprev, aggbuf, zbuf, last_send, bk_len, bk_link, bk_send, bk_val, inflight, xi,
            fire, mus, phases, status, info,
            count, last_ev, min_gap, n_lost, n_above, n_supp, dfinal, dmax, dtail,
            rec_every, X, VV, DIS, Pq, U, DEL, THR, Z, TRIG, SUPP, YS, YN, ev, ev_len, msg, msg_len):
    N, n = x.shape[1], x.shape[2]
    m = Gam.shape[1]
    E2 = yn.shape[1]
    QB = bk_len.shape[1]
    full = DEL.shape[1] > 0
    models = YS.shape[1] > 0
    log_msgs = msg.shape[1] > 0
    has_internal = f_kind.shape[0] > 0
    lnk_identity = True  # links already in receiver order and unweighted (the common case): skip the lookups
    unit_w = True
    for k in range(in_lnk.shape[0]):
        if in_lnk[k] != k:
            lnk_identity = False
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
    V = np.zeros((5, n))  # e, z, z_breve, e_breve, e_post
    agg = np.empty(n)
    tmp = np.empty(n)
    ubuf = np.empty(m)
    mu = mus[r]
    phase = phases[r]
    while True:
        if phase == 0:
            if mu >= mu_stop and mu > 0:
                mus[r] = mu
                phases[r] = 0
                status[r] = PAUSED
                return
            # -- record the sampled state ---------------------------------------------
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
                    s = bk_send[r, bq, l]
                    bk_send[r, bq, l] = -1
                    if s > last_send[r, l]:
                        P = Mpow[mu - s]
                        rc = rcv[l]
                        for a in range(n):
                            acc = 0.0
                            for c in range(n):
                                acc += P[a, c] * bk_val[r, bq, l, c]
                            aggbuf[r, rc, a] += w[l] * (acc - yn[r, l, a])  # the receiver's Σ_j a_ij y_ji
                            yn[r, l, a] = acc
                        last_send[r, l] = s
                inflight[r] -= bk_len[r, bq]
                bk_len[r, bq] = 0
            # -- 2. vectors and trigger ---------------------------------------------------
            for i in range(N):
                # Σ_j a_ij y_ji: formed while the models were propagated (step 5 of the previous instant)
                # and kept current through the arrivals; at μ = 0 from the initial models
                if mu == 0:
                    for a in range(n):
                        agg[a] = 0.0
                    for k in range(in_ptr[i], in_ptr[i + 1]):
                        l = in_lnk[k]
                        for a in range(n):
                            agg[a] += w[l] * yn[r, l, a]
                    for a in range(n):
                        aggbuf[r, i, a] = agg[a]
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
                thr = eval_terms(t_kind, t_vec, t_mat, t_coef, r, i, V, xi[r, i])
                if mu == 0:
                    dl = 0.0
                    f = True
                else:
                    dl = 0.0 if always else eval_terms(d_kind, d_vec, d_mat, d_coef, r, i, V, xi[r, i])
                    if not (math.isfinite(dl) and math.isfinite(thr)):
                        status[r] = NONFINITE_TRIGGER
                        info[r, 0] = mu
                        info[r, 1] = i
                        mus[r] = mu
                        return
                    f = always or dl > thr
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
                    for a in range(n):
                        aggbuf[r, rc, a] += w[l] * (x[r, i, a] - yn[r, l, a])
                        yn[r, l, a] = x[r, i, a]
                    last_send[r, l] = mu
                else:
                    # one slot per (arrival step, link): a newer message arriving at the same
                    # step replaces an older one (newest send time wins)
                    bq = (mu + p) % QB
                    if bk_send[r, bq, l] < 0:
                        bk_link[r, bq, bk_len[r, bq]] = l
                        bk_len[r, bq] += 1
                        inflight[r] += 1
                    bk_send[r, bq, l] = mu
                    for a in range(n):
                        bk_val[r, bq, l, a] = x[r, i, a]
        if models:
            for i in range(N):
                for a in range(n):
                    YS[r, mu, i, a] = ys[r, i, a]
            for l in range(E2):
                for a in range(n):
                    YN[r, mu, l, a] = yn[r, l, a]
        if mu == steps:
            mus[r] = mu
            phases[r] = 2
            status[r] = DONE
            return
        # -- 4. inputs and internal variables; 5. exact step ---------------------------------
        bad = -1
        for i in range(N):
            for a in range(n):
                aggprev[r, i, a] = aggbuf[r, i, a]
                tmp[a] = deg[i] * x[r, i, a] - aggbuf[r, i, a]  # z_i with the models after step 3
            if has_internal:
                for a in range(n):
                    V[1, a] = zbuf[r, i, a]
                    V[4, a] = ys[r, i, a] - x[r, i, a]
                xi[r, i] = xi_decay[r] * xi[r, i] + eval_terms(f_kind, f_vec, f_mat, f_coef, r, i, V, xi[r, i])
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
        # propagate the neighbour models, receiver by receiver, forming Σ_j a_ij y_ji for the next instant
        for i in range(N):
            for a in range(n):
                agg[a] = 0.0
            for k in range(in_ptr[i], in_ptr[i + 1]):
                l = k if lnk_identity else in_lnk[k]
                if not model_identity:
                    for a in range(n):
                        tmp[a] = yn[r, l, a]
                    for a in range(n):
                        acc = 0.0
                        for c in range(n):
                            acc += Mm[a, c] * tmp[c]
                        yn[r, l, a] = acc
                if unit_w:
                    for a in range(n):
                        agg[a] += yn[r, l, a]
                else:
                    for a in range(n):
                        agg[a] += w[l] * yn[r, l, a]
            for a in range(n):
                aggbuf[r, i, a] = agg[a]
        mu += 1
        phase = 0
        if bad >= 0:
            mus[r] = mu
            status[r] = NONFINITE_STATE
            info[r, 0] = mu
            info[r, 1] = bad
            return

@njit
def run_serial(runs, *args):
    for k in range(runs.shape[0]):
        run_one(runs[k], *args)
