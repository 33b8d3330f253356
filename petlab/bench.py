"""Benchmark of the simulators: ``make bench`` → ``python -m petlab.bench``.

Cases (issue 6), measured in one run on this machine, medians of ``--repeats`` runs:

1. the paper's example, 20 s (10 000 steps): the per-agent reference loop
   (``tests/reference.py``), the fast engine (:func:`petlab.engine.simulate_batch`) and
   :func:`solve_ivp_simulate`, the approach most users would write (``scipy.integrate.solve_ivp``
   over every sampling interval, the event logic in Python between calls);
2. a Monte Carlo ensemble: M = 1000 delay realisations of the paper's example in one call;
3. scaling on ``ring_with_chords(N, 4)``, n = 2, 5000 steps, N = 10 … 10 000: wall time, time
   per step per directed edge, peak traced memory (``tracemalloc``, a separate run);
4. an arithmetic lower bound per step of case 3 (flops and bytes a step must touch) against this
   machine's measured GEMM rate and copy bandwidth, and the fraction of it achieved.

Writes ``data/bench/bench.json`` (atomically) and prints a table.  ``--quick`` runs tiny
sizes (a smoke test; it writes to ``--out`` and never to data/ unless asked).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
import tracemalloc

import numpy as np

from .paths import DATA, ROOT

__all__ = ["solve_ivp_simulate", "run_bench", "main"]

PAPER_A = np.array([[0.2, -0.8], [0.26, 0.05]])
PAPER_B = np.array([[0.7], [-1.1]])


def _paper():
    """The paper's example (data/paper_example.toml) as (system, x0, keyword arguments)."""
    from .config import load_paper_example

    cfg = load_paper_example()
    kw = dict(
        sampling_period=cfg.sampling_period, horizon=cfg.horizon, strategy=cfg.strategy, eta=cfg.eta,
        sigma=cfg.sigma, b=cfg.b, delay_bound=cfg.delay_bound, delays=cfg.delay_model(),
    )
    return cfg.system(), np.asarray(cfg.x0, dtype=float), kw, int(cfg.seed)


def _reference_module():
    spec = importlib.util.spec_from_file_location("petlab_reference_oracle", ROOT / "tests" / "reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def solve_ivp_simulate(system, x0, *, sampling_period, horizon, strategy, eta, sigma=0.5, b=1.0,
                       delay_bound=None, delays=None, seed=0, rtol=1e-10, atol=1e-12):
    """The "obvious" implementation: ``solve_ivp`` (RK45) over every sampling interval.

    Plants eq:agents with the held inputs eq:newinputs and the models eq:models
    (``ẏ = A y``, or ``ẏ = 0`` for the ZOH rules) are integrated together over
    ``[t_μ, t_{μ+1}]``; arrivals, triggers (the strategies' own δ_i and thresholds) and
    broadcasts follow simulate's order of operations in Python between the calls, with the
    same seeded delay draws.  Returns ``(x (steps+1, N, n), triggered (steps+1, N))``.
    """
    from scipy.integrate import solve_ivp

    from .bounds import lambda_bar, theorem3_constants
    from .delays import make_delay_model, seconds_to_steps
    from .strategies import TriggerContext, get_strategy
    from .system import c2d_zoh

    strat = get_strategy(strategy)
    h = float(sampling_period)
    steps = int(np.ceil(horizon / h - 1e-9))
    dmodel = make_delay_model(delays)
    d = (dmodel.max_seconds if np.isfinite(dmodel.max_seconds) else 0.0) if delay_bound is None else delay_bound
    N, n = system.N, system.n
    A, B = system.A, system.B
    Am = A if strat.propagate_models else np.zeros_like(A)
    K = system.c1 * system.F
    nbrs = [np.array([j - 1 for j in system.graph.neighbors(i + 1)]) for i in range(N)]
    k3 = theorem3_constants(system, x0, h, d, b, eta, strict=strat.include_constants) if strat.needs_theorem3 else None
    G, _ = c2d_zoh(A, B, h)  # only carried in the context (no rule reads it)
    ctx = TriggerContext(PBBP=system.PBBP, c=system.c, c1=system.c1, N=N, N_i=system.graph.neighbor_counts.astype(float),
                         b=b, sigma=sigma, eta=eta, G=G, lambda_bar=lambda_bar(system), theorem3=k3)
    delay_rng, _ = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    x = np.array(x0, dtype=float)
    ys = x.copy()
    yn = {(i, j): x[j].copy() for i in range(N) for j in nbrs[i]}  # model of j kept by i
    last = {k: 0 for k in yn}
    inbox = []
    X = np.empty((steps + 1, N, n))
    TRIG = np.zeros((steps + 1, N), dtype=bool)
    TRIG[0] = True
    keys = list(yn)
    prev = None

    def rhs(_t, s, u):
        S = s.reshape(-1, n)
        out = S @ Am.T
        out[:N] = S[:N] @ A.T + u @ B.T
        return out.ravel()

    for mu in range(steps + 1):
        X[mu] = x
        if mu > 0:
            keep = []
            for (arr, r, snd, sent, val, p) in inbox:
                if arr == mu:
                    if sent > last[(r, snd)]:
                        yn[(r, snd)] = val
                        last[(r, snd)] = sent
                else:
                    keep.append((arr, r, snd, sent, val, p))
            inbox = keep
            xp, ysp, ynp = prev
            z = np.array([sum(x[i] - yn[(i, j)] for j in nbrs[i]) for i in range(N)])
            e = ys - x
            xc = xp - x
            # eq:DExiyj: y̆ = y(t_{μ−1}) − y(t_μ⁻), y(t_μ⁻) the model integrated without its jump
            zc = np.array([sum(xc[i] - (ynp[(i, j)] - ynp_prop[(i, j)]) for j in nbrs[i]) for i in range(N)])
            ec = (ysp - ysp_prop) - xc
            thr = strat.threshold(ctx, z)
            fire = np.ones(N, bool) if strat.always else strat.delta(ctx, e, zc, ec) > thr
            TRIG[mu] = fire
            for i in np.flatnonzero(fire):
                ys[i] = x[i]
                p = dmodel.draw_steps(i, nbrs[i], mu, delay_rng, h)
                for j, pj in zip(nbrs[i], p):
                    if pj == 0:
                        yn[(int(j), i)] = x[i].copy()
                        last[(int(j), i)] = mu
                    else:
                        inbox.append((mu + int(pj), int(j), i, mu, None, int(pj)))
        if mu == steps:
            break
        z_in = np.array([sum(x[i] - yn[(i, j)] for j in nbrs[i]) for i in range(N)])
        u = z_in @ K.T
        prev = (x.copy(), ys.copy(), {k: v.copy() for k, v in yn.items()})
        # pending messages travel as the sender's model, integrated with the others (eq:yij_prop)
        pend = [m for m in inbox]
        s0 = np.concatenate([x.ravel(), ys.ravel(), np.concatenate([yn[k] for k in keys])] +
                            [x[m[2]] if m[4] is None else m[4] for m in pend]).ravel()
        sol = solve_ivp(rhs, (mu * h, (mu + 1) * h), s0, args=(u,), rtol=rtol, atol=atol)
        S = sol.y[:, -1].reshape(-1, n)
        x = S[:N].copy()
        ys_prop = S[N:2 * N].copy()
        ysp_prop = ys_prop
        ys = ys_prop.copy()
        off = 2 * N
        ynp_prop = {k: S[off + q].copy() for q, k in enumerate(keys)}
        yn = {k: v.copy() for k, v in ynp_prop.items()}
        off += len(keys)
        inbox = [(a, r, snd, sent, S[off + q].copy(), p) for q, (a, r, snd, sent, _v, p) in enumerate(pend)]
    return X, TRIG


# ----------------------------------------------------------------------------------------------
def _median_time(fn, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, out


def _machine():
    import scipy

    info = {
        "platform": platform.platform(), "python": platform.python_version(), "processor": platform.processor(),
        "cpu_count": os.cpu_count(), "numpy": np.__version__, "scipy": scipy.__version__,
    }
    try:
        import psutil

        info["memory_gib"] = round(psutil.virtual_memory().total / 2**30, 1)
    except Exception:  # pragma: no cover - psutil is in the lock
        pass
    if hasattr(os, "getloadavg"):
        info["load_average_at_start"] = [round(v, 2) for v in os.getloadavg()]
    return info


def _machine_rates():
    """Measured dense GEMM rate (flop/s) and array-copy bandwidth (bytes/s, read + write)."""
    a = np.random.default_rng(0).random((1000, 1000))
    t, _, _ = _median_time(lambda: a @ a, 5)
    flops = 2e9 / t
    big = np.ones(2**24)  # 128 MiB
    dst = np.empty_like(big)
    t, _, _ = _median_time(lambda: np.copyto(dst, big), 5)
    return flops, 2 * big.nbytes / t


def _lower_bound(N, E2, n, m):
    """Flops and bytes one step must touch (step path): propagate x, y_ii (N) and y_ji (2|E|)
    models (2n² each), inputs (2nm + 2mn per agent), the aggregation Σ_j y_ji twice (z_i, z̆_i),
    three quadratic forms per agent; bytes: read and write every state once (8 B per float)."""
    flops = 2 * n * n * (2 * N + E2) + 4 * n * m * N + 2 * 2 * n * E2 + 3 * N * (2 * n * m + m) + 10 * N * n
    bytes_ = 2 * 8 * n * (2 * N + E2)
    return flops, bytes_


def run_bench(*, quick=False, repeats=3, out=None, log=print) -> dict:
    """Run the four cases; return the dict written to ``bench.json``."""
    from .engine import simulate_batch
    from .consensus import MultiAgentSystem
    from .graph import ring_with_chords

    system, x0, kw, seed = _paper()
    horizon = 0.2 if quick else kw["horizon"]
    kw1 = dict(kw, horizon=horizon)
    res: dict = {"machine": _machine(), "repeats": repeats, "quick": bool(quick)}

    # -- case 1 ---------------------------------------------------------------------------------
    ref = _reference_module()
    t_ref, ts_ref, r = _median_time(lambda: ref.reference_simulate(system, x0, seed=seed, **kw1), repeats)
    t_fast, ts_fast, e = _median_time(lambda: simulate_batch(system, x0, seeds=seed, decimate=1, **kw1), max(repeats, 5))
    t_ivp, ts_ivp, (xi, ti) = _median_time(lambda: solve_ivp_simulate(system, x0, seed=seed, **kw1), repeats)
    scale = np.abs(r["x"]).max()
    res["paper_example"] = {
        "steps": int(e.steps), "strategy": kw["strategy"], "method": e.method,
        "reference_s": t_ref, "fast_s": t_fast, "solve_ivp_s": t_ivp,
        "reference_runs_s": ts_ref, "fast_runs_s": ts_fast, "solve_ivp_runs_s": ts_ivp,
        "speedup_vs_reference": t_ref / t_fast, "speedup_vs_solve_ivp": t_ivp / t_fast,
        "fast_max_rel_err_vs_reference": float(np.abs(e.x[0] - r["x"]).max() / scale),
        "fast_same_events_as_reference": bool(np.array_equal(r["triggered"].sum(0), e.broadcasts[0])),
        "solve_ivp_max_rel_err_vs_reference": float(np.abs(xi - r["x"]).max() / scale),
        "solve_ivp_same_events_as_reference": bool(np.array_equal(ti, r["triggered"])),
        "broadcasts": e.broadcasts[0].tolist(),
    }
    log(f"case 1 paper example ({e.steps} steps, {kw['strategy']}): reference {t_ref:.3f} s, fast {t_fast:.4f} s "
        f"({t_ref / t_fast:.0f}x), solve_ivp {t_ivp:.2f} s ({t_ivp / t_fast:.0f}x)")

    # -- case 2 ---------------------------------------------------------------------------------
    M = 20 if quick else 1000
    seeds = np.arange(M)
    t_ens, ts_ens, en = _median_time(lambda: simulate_batch(system, x0, seeds=seeds, **kw1), repeats)
    res["ensemble"] = {
        "runs": M, "steps": int(en.steps), "wall_s": t_ens, "wall_runs_s": ts_ens, "runs_per_s": M / t_ens,
        "method": en.method, "broadcasts_mean": en.broadcasts.mean(axis=0).tolist(),
        "final_disagreement_mean": float(en.final_disagreement.mean()),
    }
    log(f"case 2 ensemble: {M} runs in {t_ens:.2f} s ({M / t_ens:.0f} runs/s, {en.method} path)")

    # -- case 3 and 4 ---------------------------------------------------------------------------
    flops_rate, bandwidth = _machine_rates()
    sizes = (10, 100) if quick else (10, 100, 1000, 10000)
    steps3 = 50 if quick else 5000
    h = kw["sampling_period"]
    rows = []
    for N in sizes:
        t0 = time.perf_counter()
        g = ring_with_chords(N, 4.0)
        sysN = MultiAgentSystem((PAPER_A, PAPER_B), g, P=system.P, alpha=system.alpha)
        setup = time.perf_counter() - t0
        xN = np.random.default_rng(N).uniform(-10, 10, size=(N, 2))
        kw3 = dict(kw, horizon=steps3 * h, strategy="theorem3-state")
        run = lambda: simulate_batch(sysN, xN, seeds=0, method="step", **kw3)  # noqa: E731
        t3, ts3, e3 = _median_time(run, repeats)
        tracemalloc.start()
        run()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        E2 = 2 * len(g.edges)
        fl, by = _lower_bound(N, E2, 2, 1)
        t_lb = max(fl / flops_rate, by / bandwidth)
        per_step = t3 / e3.steps
        row = {
            "N": N, "edges": int(len(g.edges)), "directed_edges": E2, "steps": int(e3.steps), "wall_s": t3,
            "wall_runs_s": ts3, "setup_s": setup, "s_per_step_per_edge": per_step / E2, "peak_mib": peak / 2**20,
            "broadcasts_total": int(e3.broadcasts.sum()), "final_disagreement": float(e3.final_disagreement[0]),
            "lower_bound_flops_per_step": fl, "lower_bound_bytes_per_step": by, "lower_bound_s_per_step": t_lb,
            "fraction_of_lower_bound": t_lb / per_step,
        }
        rows.append(row)
        log(f"case 3 N={N:6d} |E|={row['edges']:6d}: {t3:7.2f} s, {row['s_per_step_per_edge'] * 1e9:8.1f} ns/step/edge, "
            f"peak {row['peak_mib']:8.1f} MiB, lower bound {t_lb * 1e6:8.2f} us/step = {100 * t_lb / per_step:.2f}% "
            f"(setup {setup:.1f} s)")
    res["scaling"] = rows
    res["lower_bound_machine"] = {"gemm_flop_per_s": flops_rate, "copy_bytes_per_s": bandwidth}
    if out is not None:
        from .io import write_bytes_atomic

        out = os.fspath(out)
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        write_bytes_atomic(out, (json.dumps(res, indent=2) + "\n").encode())
    return res


def format_table(res: dict) -> str:
    """The bench table as text."""
    p, en = res["paper_example"], res["ensemble"]
    lines = [
        f"medians of {res['repeats']} runs (fast engine: {len(p['fast_runs_s'])} runs)",
        "case 1: paper example, %d steps (%s)" % (p["steps"], p["strategy"]),
        f"  reference loop   {p['reference_s']:10.4f} s   {p['speedup_vs_reference']:8.1f}x slower than fast",
        f"  solve_ivp        {p['solve_ivp_s']:10.4f} s   {p['speedup_vs_solve_ivp']:8.1f}x slower than fast",
        f"  fast engine      {p['fast_s']:10.4f} s   ({p['method']} path; max rel err vs reference "
        f"{p['fast_max_rel_err_vs_reference']:.1e})",
        f"case 2: {en['runs']} runs in one call: {en['wall_s']:.2f} s, {en['runs_per_s']:.0f} runs/s",
        "case 3/4: ring_with_chords(N, 4), n = 2",
        "       N   edges  steps     wall_s  ns/step/edge  peak_MiB  lower_bound_us/step  fraction",
    ]
    for r in res["scaling"]:
        lines.append(
            f"  {r['N']:6d} {r['edges']:7d} {r['steps']:6d} {r['wall_s']:10.3f} {r['s_per_step_per_edge'] * 1e9:13.1f} "
            f"{r['peak_mib']:9.1f} {r['lower_bound_s_per_step'] * 1e6:20.3f} {r['fraction_of_lower_bound']:9.4f}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m petlab.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test of the bench code")
    ap.add_argument("--repeats", type=int, default=3, help="runs per measurement (median reported)")
    ap.add_argument("--out", default=None, help="JSON path (default data/bench/bench.json; --quick: none)")
    a = ap.parse_args(argv)
    out = a.out if a.out is not None else (None if a.quick else DATA / "bench" / "bench.json")
    res = run_bench(quick=a.quick, repeats=max(1, a.repeats), out=out, log=lambda s: print(s, file=sys.stderr))
    print(format_table(res))
    if out is not None:
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
