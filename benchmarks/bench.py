"""Benchmark of the simulation core: ``make bench`` → ``python benchmarks/bench.py``.

Measured in one process on this machine (ratios are taken within the run), medians of
``--repeats`` runs:

1. the paper's example, 20 s (10 000 steps): :func:`petlab.simulate` with full recording (the user
   path), against two baselines that live here, outside the library: the per-agent oracle
   ``tests/reference.py`` and :func:`solve_ivp_simulate` (``scipy.integrate.solve_ivp`` over every
   sampling interval, the event logic in Python between calls, the approach most users would write);
2. a Monte Carlo ensemble: M = 1000 delay realisations of the paper's example in one
   :func:`petlab.simulate_batch` call;
3. ``python -m petlab sweep --grid data/sweep_example.toml`` (200 runs of 5 s) from a cold start
   with local workers, its table written;
4. scaling on ``ring_with_chords(N, 4)``, n = 2, 5000 steps, N = 10 … 100 000: wall time, time per
   step per directed edge, peak traced memory (``tracemalloc``, a separate run), against an
   arithmetic lower bound per step (flops and bytes a step must touch) at this machine's measured
   GEMM rate and copy bandwidth;
5. start-up: a fresh ``python -c "import petlab"``, ``python -m petlab --help``, and the kernel's
   compile time in a fresh process with an empty numba cache and with the cache filled;
6. memory of long runs with ``record="summary"``: the peak resident memory of a fresh process
   running the paper's example for 10⁴ … 1.5·10⁶ steps (its consensus trajectory grows like
   e^{0.125 t} and leaves the doubles after 1.55·10⁶ steps) and, for 10⁷ steps, the same graph,
   delays and rule with A shifted to Re λ(A) = 0 (A − 0.125 I, designed afresh), whose trajectory
   stays bounded;
7. certificates (:func:`certificate_case`): :func:`petlab.certify` on the paper's example for each rule,
   without and with its delays, and one feasibility solve on ``path_graph(N)``: N = 4, 6 with one LMI per firing
   set (2^N LMIs), N = 4, 6, 8, 10 with ``regions="per-agent"`` (2N LMIs), N = 4 … 20 with ``regions="local"``.

Every timing lasts at least :data:`MIN_TIMING_S` (0.5 s): a shorter call is repeated inside one timing and the
time divided by the count; bench.json's ``timing`` records the loop count, the spread of the repeats and how
far each median moved since the previous bench.json.

Writes ``data/bench/bench.json`` (atomically) and prints a table.  ``--quick`` runs tiny sizes
(a smoke test; it writes to ``--out`` and never to data/ unless asked).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
sys.path.insert(0, str(ROOT / "tests"))  # the oracle, tests/reference.py

import petlab  # noqa: E402

__all__ = ["solve_ivp_simulate", "certificate_case", "run_bench", "main"]

PAPER_A = np.array([[0.2, -0.8], [0.26, 0.05]])
PAPER_B = np.array([[0.7], [-1.1]])


def _paper():
    """The paper's example (data/paper_example.toml) as (system, x0, keyword arguments)."""
    cfg = petlab.load_paper_example()
    kw = dict(
        sampling_period=cfg.sampling_period, horizon=cfg.horizon, strategy=cfg.strategy, eta=cfg.eta,
        sigma=cfg.sigma, b=cfg.b, delay_bound=cfg.delay_bound, delays=cfg.delay_model(),
    )
    return cfg.system(), np.asarray(cfg.x0, dtype=float), kw, int(cfg.seed)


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

    from petlab.bounds import lambda_bar
    from petlab.delays import make_delay_model, seconds_to_steps
    from petlab.strategies import RuleContext, get_strategy

    strat = get_strategy(strategy)
    h = float(sampling_period)
    steps = int(seconds_to_steps(horizon, h))
    dmodel = make_delay_model(delays)
    d = (dmodel.max_seconds if np.isfinite(dmodel.max_seconds) else 0.0) if delay_bound is None else delay_bound
    N, n = system.N, system.n
    A, B = system.A, system.B
    Am = A if strat.propagate_models else np.zeros_like(A)
    K = system.c1 * system.F
    nbrs = [np.array([j - 1 for j in system.graph.neighbors(i + 1)]) for i in range(N)]
    import scipy.linalg as sla

    Gm = sla.expm(Am * h)
    ctx = RuleContext(system=system, x0=np.asarray(x0, dtype=float), h=h, eta=eta, sigma=sigma, b=b, delay_bound=d,
                      p=int(seconds_to_steps(d, h)), G=Gm, lambda_bar=lambda_bar(system))
    dterms = [] if strat.always else strat.delta_terms(ctx)
    tterms = strat.threshold_terms(ctx)

    def evaluate(terms, vec):  # the rule's declared terms, evaluated with numpy for every agent
        out = np.zeros(N)
        for t in terms:
            if t.kind == "const":
                out += t.coefficient
            elif t.kind == "quad":
                v = vec[t.vector]
                out += t.coefficient * np.einsum("ik,kl,il->i", v, t.matrix, v)
            elif t.kind == "norm":
                out += t.coefficient * np.linalg.norm(vec[t.vector] @ t.matrix.T, axis=1)
            else:
                raise ValueError(f"the solve_ivp baseline has no internal variables ({strat.name})")
        return out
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
    prev = ysp_prop = ynp_prop = None  # the models at the end of the previous period (set by its step)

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
            vec = {"e": e, "z": z, "z_breve": zc, "e_breve": ec}
            thr = evaluate(tterms, vec)
            fire = np.ones(N, bool) if strat.always else evaluate(dterms, vec) > thr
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
#: Every timing lasts at least this long: a call shorter than that is repeated inside one timing (``loops``) and
#: the timing divided by the loop count, so that a 7 ms run is not timed alone against the machine's noise.
MIN_TIMING_S = 0.5
#: label -> {"loops", "runs_s", "median_s", "spread"}: how each case was timed (written to bench.json "timing").
TIMINGS: dict = {}


def _median_time(fn, repeats, label=None, min_s=MIN_TIMING_S, loops=None):
    """Median over ``repeats`` timings of one call of ``fn``; each timing runs ``fn`` ``loops`` times in a row.

    ``loops`` (default: from a first, untimed call, the count that makes one timing last ``min_s``) is recorded
    in :data:`TIMINGS` with the spread of the timings, ``(max − min)/median``.
    """
    out = None
    if loops is None:
        t0 = time.perf_counter()
        out = fn()  # a warm-up call that also sizes the loop
        first = time.perf_counter() - t0
        loops = max(1, int(np.ceil(min_s / max(first, 1e-9))))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            out = fn()
        times.append((time.perf_counter() - t0) / loops)
    med = statistics.median(times)
    if label is not None:
        TIMINGS[label] = {"loops": loops, "timing_s": med * loops, "median_s": med, "runs_s": times,
                          "spread": (max(times) - min(times)) / med if med > 0 else 0.0}
    return med, times, out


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


def _whole_process(cmd, repeats, env=None, label=None):
    """Median wall time of a fresh process running ``cmd`` (and every run's time)."""
    def once():
        subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=ROOT)
    return _median_time(once, repeats, label)[:2]


def _compile_times(repeats):
    """The kernel's first-call cost in a fresh process: with an empty numba cache, then with it filled."""
    code = ("import time, petlab; cfg = petlab.load_paper_example(); s = cfg.system(); t = time.perf_counter(); "
            "petlab.simulate(s, cfg.x0, sampling_period=0.002, horizon=0.01, eta=1.0, strategy='theorem2'); "
            "print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        first = float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                                     env=env, cwd=ROOT).stdout)
        cached = [float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                                       env=env, cwd=ROOT).stdout) for _ in range(repeats)]
    return first, statistics.median(cached)


_LONG_RUN = """
import json, sys, time
import numpy as np
import petlab


def hwm_mib():  # VmHWM: this process's peak resident memory (ru_maxrss would carry the parent's across exec)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024


which, steps = sys.argv[1], int(sys.argv[2])
cfg = petlab.load_paper_example()
system = cfg.system()
if which == "neutral":
    system = petlab.MultiAgentSystem((system.A - 0.125 * np.eye(2), system.B), system.graph)
kw = dict(sampling_period=cfg.sampling_period, strategy=cfg.strategy, eta=cfg.eta, sigma=cfg.sigma, b=cfg.b,
          delay_bound=cfg.delay_bound, delays=cfg.delay_model(), seed=int(cfg.seed), record="summary")
petlab.simulate(system, cfg.x0, horizon=10 * cfg.sampling_period, **kw)
before = hwm_mib()
t = time.perf_counter()
res = petlab.simulate(system, cfg.x0, horizon=steps * cfg.sampling_period, **kw)
wall = time.perf_counter() - t
peak = hwm_mib()
print(json.dumps({"steps": int(res.params["steps"]), "rss_before_mib": before, "peak_rss_mib": peak,
                  "events": int(len(res.events)), "final_disagreement": float(res.final_disagreement),
                  "wall_s": wall}))
"""


def _long_run_memory(which: str, steps: int) -> dict:
    """Peak resident memory of a fresh process running one summary-recorded run (``_LONG_RUN``)."""
    out = subprocess.run([sys.executable, "-c", _LONG_RUN, which, str(steps)], check=True, capture_output=True,
                         text=True, cwd=ROOT).stdout
    return json.loads(out)


def certificate_case(*, quick=False, repeats=1, log=print) -> dict:
    """Case 7: certificates (:func:`petlab.certify`) of the paper's example, and the cost of 2^N firing sets.

    The example at its own σ, η, d for each rule of :data:`petlab.products.certificate_tables.RULES` without
    delays (goal ≤ 5 s each) and with its delays (p = 7, goal ≤ 60 s; a row says when the method
    does not cover them); then one feasibility solve (rate fixed at ``RATE_FLOOR``, what
    :func:`petlab.max_sigma` does per σ) of ``theorem2`` on ``path_graph(N)`` with the paper's
    agents: ``regions="all"`` for N = 4 and 6 (2^N LMIs), ``regions="per-agent"`` for N = 4, 6, 8, 10 (2N
    LMIs), ``regions="local"`` for N = 4, 6, 8, 10, 20; what is not run is recorded with the reason (``not_run``).
    """
    from petlab.certificates import RATE_FLOOR
    from petlab.products.certificate_tables import RULES, rule_strategy

    cfg = petlab.load_paper_example()
    system = cfg.system()
    common = dict(sampling_period=cfg.sampling_period, b=cfg.b, delay_bound=cfg.delay_bound)
    out = {"example": [], "path": []}
    for delays in ("none", "paper"):
        for rule in RULES[:1] if quick else RULES:
            spec = rule_strategy(rule, cfg.eta)
            d_arg = None if delays == "none" else cfg.delay_model()
            try:
                t, ts, cert = _median_time(lambda: petlab.certify(system, spec, sigma=cfg.sigma, eta=cfg.eta,
                                                                   delays=d_arg, **common), repeats,
                                           label=f"case7 {rule} {delays}")
                row = {"rule": rule, "delays": delays, "wall_s": t, "wall_runs_s": ts, "status": cert.status,
                       "solves": cert.solves, "goal_s": 5.0 if delays == "none" else 60.0}
            except petlab.PetlabValueError as exc:
                row = {"rule": rule, "delays": delays, "wall_s": None, "status": "not covered", "message": str(exc),
                       "goal_s": 5.0 if delays == "none" else 60.0}
            out["example"].append(row)
            log(f"case 7 certify {rule} delays={delays}: {row['status']}"
                + (f" in {row['wall_s']:.2f} s ({row['solves']} solves; goal {row['goal_s']:g} s)"
                   if row["wall_s"] is not None else ""))
    # path graphs: one solve at the floor rate (what max_sigma does per σ), regions="all" (2^N LMIs, halved by the
    # mirror symmetry), regions="per-agent" (2N LMIs of the same size and one normalisation LMI) and regions="local"
    # (2N + O(N) LMIs of sizes independent of N)
    plan = {"all": (4,) if quick else (4, 6), "per-agent": (4,) if quick else (4, 6, 8, 10),
            "local": (4,) if quick else (4, 6, 8, 10, 20)}
    for regions, Ns in plan.items():
        for N in Ns:
            sysN = petlab.MultiAgentSystem((PAPER_A, PAPER_B), petlab.path_graph(N), P=system.P, alpha=system.alpha)
            t, ts, cert = _median_time(lambda: petlab.certify(sysN, "theorem2", sampling_period=cfg.sampling_period,
                                                               sigma=0.1, eta=1.0, rate=RATE_FLOOR, regions=regions),
                                       repeats, label=f"case7 path{N} {regions}", loops=1)
            row = {"N": N, "regions": regions, "firing_sets": 2 ** N, "dim": (2 * N - 1) * 2, "wall_s": t,
                   "wall_runs_s": ts, "status": cert.status, "feasible": cert.status == "certified", "rule": "theorem2",
                   "sigma": 0.1, "eta": 1.0, "rate": RATE_FLOOR, "V_inf": cert.V_inf, "pair_bound": cert.pair_bound,
                   "margin_lmi": cert.margins.get("lmi")}
            out["path"].append(row)
            log(f"case 7 path_graph({N}) regions={regions}: {2 ** N} firing sets, dim {row['dim']}: {cert.status} in "
                f"{t:.2f} s" + (f", pair bound {cert.pair_bound:.4g}" if cert.certified else ""))
    # regions="all": one solve of N = 8 took 741 s on the loaded two-core machine (128 LMIs of size 30 after the mirror
    # symmetry), too long for `make bench`; regions="per-agent" keeps a dense storage on the whole lifted state: its 2N
    # LMIs of size 4N − 2 grow about 5 times per two more agents
    out["not_run"] = {f"all N={N}": f"2^{N} = {2 ** N} LMIs of size {(2 * N - 1) * 2}: one solve of N = 8 took 741 s "
                                    "(loaded two-core machine)" for N in (8, 10, 20)}
    out["not_run"]["per-agent N=20"] = ("40 LMIs of size 78 with dense slacks: beyond the two-core machine (about 5 "
                                        "times the time per two more agents); regions='local' answers N = 20")
    return out


def delayed_certificate_case(*, quick=False, repeats=1, log=print) -> dict:
    """Case 8: certificates with delays (:mod:`petlab.certificates`, the decomposed method): time and answer.

    The paper's example (four agents) with its delays (every sequence of 5–7 steps, the same for every receiver),
    ``theorem3-state`` with a dead time of 7 steps at the example's σ and η, the rate walked from the delay-free
    certificate's (goal ≤ 60 s: the solves, the re-check of every one of its 104 976 transitions and the bounds);
    then paths of N = 6, 8, 10 of the paper's agents with the paper's delays (storage ``"none"``: the agent blocks
    on their own errors and lags; the proof is the local LMIs plus a sample of global transitions), at σ = 0.5 and,
    for N = 10, also σ = 0.1 (goal: N = 10 within 10 minutes).  ``quick``: the paper's example only.
    """
    from petlab.certificates import certify_delayed, problem_size

    cfg = petlab.load_paper_example()
    h = cfg.sampling_period
    common = dict(sampling_period=h, eta=cfg.eta, b=cfg.b, delay_bound=cfg.delay_bound, delays=(0.010, 0.014))
    base = petlab.certify(cfg.system(), "theorem3-state", sigma=cfg.sigma, **{k: v for k, v in common.items()
                                                                              if k != "delays"})
    cases = [("paper's example", cfg.system(), cfg.sigma)]
    if not quick:
        cases += [(f"path of {N}", petlab.MultiAgentSystem((PAPER_A, PAPER_B), petlab.path_graph(N), P=cfg.system().P,
                                                            alpha=cfg.system().alpha), sigma)
                  for N, sigma in ((6, 0.5), (8, 0.5), (10, 0.5), (10, 0.1))]
    rows = []
    for name, system, sigma in cases:
        size = problem_size(system, (0.010, 0.014), sampling_period=h)
        t, ts, cert = _median_time(lambda: certify_delayed(system, "theorem3-state:dead_time=7", sigma=sigma,
                                                           rate_start=base.rate, **common), repeats,
                                   label=f"case8 {name} σ={sigma}", loops=1)
        row = {"system": name, "N": system.N, "sigma": sigma, "rule": "theorem3-state:dead_time=7",
               "transitions": size["lmis"], "modes": size["modes"], "wall_s": t, "wall_runs_s": ts,
               "status": cert.status, "method": cert.method, "rate": cert.rate, "solves": cert.solves,
               "ultimate_disagreement": (math.sqrt(cert.intersample_bound)  # a path's storage "none": no bound
                                         if cert.certified and cert.intersample_bound is not None else None),
               "margin_lmi": cert.margins.get("lmi"), "goal_s": 60.0 if system.N == 4 else 600.0}
        rows.append(row)
        log(f"case 8 {name} (N = {system.N}) σ = {sigma}, paper's delays: {size['lmis']:.3g} transitions: "
            f"{cert.status} ({cert.method}) in {t:.1f} s" + (f", ultimate max|xi-xj| <= {row['ultimate_disagreement']:.4g}"
                                                            if row["ultimate_disagreement"] is not None else ""))
    return {"rows": rows, "goal": "the paper's example with its delays in ≤ 60 s; a path of 10 within 10 minutes"}


def run_bench(*, quick=False, repeats=3, out=None, log=print, cases=(1, 2, 3, 4, 5, 6, 7, 8)) -> dict:
    """Run the cases (cases 1, 2, 4 and 5 always; 3, 6, 7 and 8 when in ``cases``); return the dict written to ``bench.json``."""
    from reference import reference_simulate

    from petlab.graph import ring_with_chords

    system, x0, kw, seed = _paper()
    horizon = 0.2 if quick else kw["horizon"]
    kw1 = dict(kw, horizon=horizon)
    res: dict = {"machine": _machine(), "repeats": repeats, "quick": bool(quick)}
    petlab.simulate(system, x0, seed=seed, **dict(kw1, horizon=0.01))  # load the compiled kernel

    # -- case 1 ---------------------------------------------------------------------------------
    t_ref, ts_ref, r = _median_time(lambda: reference_simulate(system, x0, seed=seed, **kw1), repeats,
                                        "paper_example.reference")
    t_sim, ts_sim, s1 = _median_time(lambda: petlab.simulate(system, x0, seed=seed, **kw1), max(repeats, 7),
                                       "paper_example.simulate")
    t_ivp, ts_ivp, (xi, ti) = _median_time(lambda: solve_ivp_simulate(system, x0, seed=seed, **kw1), repeats,
                                                "paper_example.solve_ivp")
    scale = np.abs(r["x"]).max()
    res["paper_example"] = {
        "steps": int(s1.steps), "strategy": kw["strategy"], "record": "full",
        "reference_s": t_ref, "simulate_s": t_sim, "solve_ivp_s": t_ivp,
        "reference_runs_s": ts_ref, "simulate_runs_s": ts_sim, "solve_ivp_runs_s": ts_ivp,
        "speedup_vs_reference": t_ref / t_sim, "speedup_vs_solve_ivp": t_ivp / t_sim,
        "simulate_max_rel_err_vs_reference": float(np.abs(s1.x - r["x"]).max() / scale),
        "simulate_same_events_as_reference": bool(np.array_equal(r["triggered"], s1.triggered)),
        "solve_ivp_max_rel_err_vs_reference": float(np.abs(xi - r["x"]).max() / scale),
        "solve_ivp_same_events_as_reference": bool(np.array_equal(ti, r["triggered"])),
        "broadcasts": s1.broadcast_counts.tolist(),
    }
    log(f"case 1 paper example ({s1.steps} steps, {kw['strategy']}): reference {t_ref:.3f} s, simulate {t_sim:.4f} s "
        f"({t_ref / t_sim:.0f}x), solve_ivp {t_ivp:.2f} s ({t_ivp / t_sim:.0f}x)")

    # -- case 2 ---------------------------------------------------------------------------------
    M = 20 if quick else 1000
    seeds = np.arange(M)
    t_ens, ts_ens, en = _median_time(lambda: petlab.simulate_batch(system, x0, seeds=seeds, **kw1), repeats,
                                        "ensemble")
    res["ensemble"] = {
        "runs": M, "steps": int(en.steps), "wall_s": t_ens, "wall_runs_s": ts_ens, "runs_per_s": M / t_ens,
        "record": en.record, "broadcasts_mean": en.broadcast_counts.mean(axis=0).tolist(),
        "final_disagreement_mean": float(en.final_disagreement.mean()),
    }
    log(f"case 2 ensemble: {M} runs in {t_ens:.2f} s ({M / t_ens:.0f} runs/s)")

    # -- case 3 ---------------------------------------------------------------------------------
    if not quick and 3 in cases:
        def sweep_once():
            with tempfile.TemporaryDirectory() as d:
                subprocess.run([sys.executable, "-m", "petlab", "sweep", "--grid", "data/sweep_example.toml",
                                "--out", d], check=True, capture_output=True, cwd=ROOT)
                return sum(1 for _ in open(Path(d) / "sweep.csv")) - 1
        t_sw, ts_sw, n_sw = _median_time(sweep_once, repeats, "sweep", loops=1)  # one sweep is seconds long
        res["sweep"] = {"runs": n_sw, "wall_s": t_sw, "wall_runs_s": ts_sw,
                        "what": "python -m petlab sweep --grid data/sweep_example.toml, whole process, local workers"}
        log(f"case 3 sweep: {n_sw} runs in {t_sw:.2f} s (whole process)")

    # -- case 4 ---------------------------------------------------------------------------------
    flops_rate, bandwidth = _machine_rates()
    sizes = (10, 100) if quick else (10, 100, 1000, 10000, 100000)
    steps3 = 50 if quick else 5000
    h = kw["sampling_period"]
    rows = []
    for N in sizes:
        t0 = time.perf_counter()
        g = ring_with_chords(N, 4.0)
        sysN = petlab.MultiAgentSystem((PAPER_A, PAPER_B), g, P=system.P, alpha=system.alpha)
        setup = time.perf_counter() - t0
        xN = np.random.default_rng(N).uniform(-10, 10, size=(N, 2))
        steps_N = steps3 if N <= 10000 else steps3 // 10  # the largest N: fewer steps (the per-step figure counts)
        kw3 = dict(kw, horizon=steps_N * h, strategy="theorem3-state")
        run = lambda: petlab.simulate_batch(sysN, xN, seeds=0, record="summary", **kw3)  # noqa: E731
        petlab.simulate_batch(sysN, xN, seeds=0, record="summary", **dict(kw3, horizon=10 * h))  # warm caches
        t3, ts3, e3 = _median_time(run, repeats, f"scaling.N={N}")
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
            "broadcasts_total": int(e3.broadcast_counts.sum()), "final_disagreement": float(e3.final_disagreement[0]),
            "lower_bound_flops_per_step": fl, "lower_bound_bytes_per_step": by, "lower_bound_s_per_step": t_lb,
            "fraction_of_lower_bound": t_lb / per_step,
        }
        rows.append(row)
        log(f"case 4 N={N:6d} |E|={row['edges']:6d}: {t3:7.2f} s, {row['s_per_step_per_edge'] * 1e9:8.1f} ns/step/edge, "
            f"peak {row['peak_mib']:8.1f} MiB, lower bound {t_lb * 1e6:8.2f} us/step = {100 * t_lb / per_step:.2f}% "
            f"(setup {setup:.1f} s)")
    res["scaling"] = rows
    res["lower_bound_machine"] = {"gemm_flop_per_s": flops_rate, "copy_bytes_per_s": bandwidth}

    # -- case 5 ---------------------------------------------------------------------------------
    res["import_s"], res["import_runs_s"] = _whole_process([sys.executable, "-c", "import petlab"], repeats,
                                                        label="import")
    res["cli_help_s"], res["cli_help_runs_s"] = _whole_process([sys.executable, "-m", "petlab", "--help"], repeats,
                                                            label="cli_help")
    res["compile_s"], res["compile_cached_s"] = _compile_times(1 if quick else repeats)
    log(f"case 5 start-up: import {res['import_s']:.2f} s, --help {res['cli_help_s']:.2f} s, kernel compile "
        f"{res['compile_s']:.1f} s (empty cache) / {res['compile_cached_s']:.2f} s (cached)")

    # -- case 6 ---------------------------------------------------------------------------------
    if 6 in cases:
        paper_steps = (1000, 10000) if quick else (10_000, 100_000, 1_000_000, 1_500_000)
        neutral_steps = (1000, 10000) if quick else (10_000, 1_000_000, 10_000_000)
        res["summary_memory"] = {
            "record": "summary",
            "paper_example": [_long_run_memory("paper", k) for k in paper_steps],
            "neutral_variant": [_long_run_memory("neutral", k) for k in neutral_steps],
            "what": "peak RSS (VmHWM) of a fresh process before and after one simulate(record='summary') call",
        }
        for name in ("paper_example", "neutral_variant"):
            for row in res["summary_memory"][name]:
                log(f"case 6 {name}: {row['steps']:9d} steps, peak RSS {row['peak_rss_mib']:.0f} MiB "
                    f"(after warm-up {row['rss_before_mib']:.0f} MiB), {row['events']} events, {row['wall_s']:.1f} s")
    if 7 in cases:
        res["certificate"] = certificate_case(quick=quick, repeats=1, log=log)
    if 8 in cases:
        res["certificate_delays"] = delayed_certificate_case(quick=quick, repeats=1, log=log)
    res["timing"] = {"min_timing_s": MIN_TIMING_S, "cases": dict(TIMINGS)}
    if out is not None and os.path.exists(out):
        # how far each median moved since the bench.json this run replaces (the between-runs spread)
        try:
            before = json.loads(Path(out).read_text()).get("timing", {}).get("cases", {})
        except ValueError:
            before = {}
        res["timing"]["change_vs_previous"] = {k: v["median_s"] / before[k]["median_s"] - 1
                                               for k, v in TIMINGS.items() if k in before and before[k]["median_s"]}
    if out is not None:
        from petlab.io import write_bytes_atomic

        out = os.fspath(out)
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        write_bytes_atomic(out, (json.dumps(res, indent=2) + "\n").encode())
    return res


def format_table(res: dict) -> str:
    """The bench table as text."""
    p, en = res["paper_example"], res["ensemble"]
    lines = [
        f"medians of {res['repeats']} runs (simulate: {len(p['simulate_runs_s'])} runs)",
        "case 1: paper example, %d steps (%s), petlab.simulate with full recording" % (p["steps"], p["strategy"]),
        f"  reference loop   {p['reference_s']:10.4f} s   {p['speedup_vs_reference']:8.1f}x the time of simulate",
        f"  solve_ivp        {p['solve_ivp_s']:10.4f} s   {p['speedup_vs_solve_ivp']:8.1f}x the time of simulate",
        f"  petlab.simulate  {p['simulate_s']:10.4f} s   (max rel err vs reference "
        f"{p['simulate_max_rel_err_vs_reference']:.1e}, same events: {p['simulate_same_events_as_reference']})",
        f"case 2: {en['runs']} runs in one call: {en['wall_s']:.2f} s, {en['runs_per_s']:.0f} runs/s",
    ]
    if "sweep" in res:
        lines.append(f"case 3: sweep of {res['sweep']['runs']} runs, whole process: {res['sweep']['wall_s']:.2f} s")
    lines += ["case 4: ring_with_chords(N, 4), n = 2",
              "       N   edges  steps     wall_s  ns/step/edge  peak_MiB  lower_bound_us/step  fraction"]
    for r in res["scaling"]:
        lines.append(
            f"  {r['N']:6d} {r['edges']:7d} {r['steps']:6d} {r['wall_s']:10.3f} {r['s_per_step_per_edge'] * 1e9:13.1f} "
            f"{r['peak_mib']:9.1f} {r['lower_bound_s_per_step'] * 1e6:20.3f} {r['fraction_of_lower_bound']:9.4f}"
        )
    lines.append(f"case 5: import {res['import_s']:.3f} s, --help {res['cli_help_s']:.3f} s, compile "
                 f"{res['compile_s']:.2f} s (empty cache) / {res['compile_cached_s']:.3f} s (cached)")
    if "timing" in res:
        change = res["timing"].get("change_vs_previous", {})
        lines.append(f"timings (each >= {res['timing']['min_timing_s']} s; spread = (max - min)/median of the repeats; "
                     "change = this median / the previous bench.json's - 1)")
        for k, v in res["timing"]["cases"].items():
            ch = f"{100 * change[k]:+7.1f} %" if k in change else "       -"
            lines.append(f"  {k:26s} loops {v['loops']:5d}  median {v['median_s']:10.5f} s  spread "
                         f"{100 * v['spread']:5.1f} %  change {ch}")
    if "summary_memory" in res:
        lines.append("case 6: record='summary', peak RSS of a fresh process")
        for name in ("paper_example", "neutral_variant"):
            for r in res["summary_memory"][name]:
                lines.append(f"  {name:16s} {r['steps']:9d} steps  {r['peak_rss_mib']:7.1f} MiB "
                             f"(after warm-up {r['rss_before_mib']:.1f})  {r['events']:6d} events  {r['wall_s']:6.2f} s")
    if "certificate" in res:
        lines.append("case 7: certificates (petlab.certify)")
        for r in res["certificate"]["example"]:
            lines.append(f"  paper example {r['rule']:15s} delays={r['delays']:5s} {r['status']:12s} "
                         + (f"{r['wall_s']:8.2f} s  {r['solves']:3d} solves  (goal {r['goal_s']:g} s)"
                            if r.get("wall_s") is not None else ""))
        for r in res["certificate"]["path"]:
            bound = f"pair bound {r['pair_bound']:.4g}" if r.get("pair_bound") is not None else ""
            lines.append(f"  path N = {r['N']:2d} regions={r['regions']:9s} dim {r['dim']:3d} {r['status']:12s} "
                         f"{r['wall_s']:8.2f} s  sigma {r['sigma']:g}  {bound}")
        for k, why in res["certificate"].get("not_run", {}).items():
            lines.append(f"  not run: {k}: {why}")
    if "certificate_delays" in res:
        lines.append("case 8: certificates with the paper's delays (petlab.certificates, decomposed), theorem3-state, "
                     "the rate searched")
        for r in res["certificate_delays"]["rows"]:
            bound = "" if r["ultimate_disagreement"] is None else f"  bound {r['ultimate_disagreement']:.4g}"
            lines.append(f"  {r['system']:16s} σ = {r['sigma']:<4g} {r['transitions']:10.3g} transitions  "
                         f"{r['status']:12s} {r['wall_s']:8.1f} s (goal {r['goal_s']:g} s){bound}")
        lines.append(f"  {res['certificate_delays']['goal']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/bench.py", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test of the bench code")
    ap.add_argument("--repeats", type=int, default=3, help="runs per measurement (median reported)")
    ap.add_argument("--out", default=None, help="JSON path (default data/bench/bench.json; --quick: none)")
    ap.add_argument("--skip", default="", help="comma-separated cases to leave out, of 3 (sweep), 6 (memory), 7 (certificates) and 8 (certificates with delays)")
    a = ap.parse_args(argv)
    out = a.out if a.out is not None else (None if a.quick else DATA / "bench" / "bench.json")
    skip = {int(k) for k in a.skip.split(",") if k.strip()}
    if skip - {3, 6, 7, 8}:
        ap.error("--skip takes cases 3, 6, 7 and 8 only")
    res = run_bench(quick=a.quick, repeats=max(1, a.repeats), out=out, log=lambda s: print(s, file=sys.stderr),
                    cases=tuple(k for k in range(1, 9) if k not in skip))
    print(format_table(res))
    if out is not None:
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
