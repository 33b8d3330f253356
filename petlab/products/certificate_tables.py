"""The certificates of the paper's example, with and without its delays, and what a guarantee costs (``make certify``).

``python -m petlab.products.certificate_tables OUT_DIR`` (the Makefile passes ``data/certificates``) writes, for the
example of :func:`petlab.load_paper_example` (four agents on a path) and the rules of :data:`RULES`:

``certificates.csv``
    one row per (rule, delays, case): ``delays`` is ``none`` (the delay-free loop) or ``paper`` (the example's
    delay set, every sequence of delays of 5–7 steps, the same for every receiver, with the rule's dead time of
    7 steps; the decomposed method of :mod:`petlab.certificates.decomposed`, every transition re-checked); the
    case ``paper`` certifies the example's σ and η (``[trigger]`` of ``paper_example.toml``), ``sigma_max`` the
    largest σ with a certificate at that η (:func:`petlab.max_sigma` without an upper end: the LMIs do not need
    σ < 1, Theorems 2 and 3 do), ``sigma_fraction`` the certificate at :data:`SIGMA_REPORT_FRACTION` of σ_max
    (at σ_max the largest feasible rate tends to 0 and the bound with it).  Each row has the status, the
    method, the rate, V_inf, the ultimate bounds on the pairwise disagreement, the re-check's margins, the
    attack's largest ratios (:func:`petlab.certificates.attack_certificate`; with delays also under the delay
    sequences a beam search over the arrivals chooses), the empirical stability edge ``sigma_edge``
    (:func:`petlab.certificates.stability_edge`) and the conservatism ``sigma_max / sigma_edge``, and the largest
    steady-state disagreement seen in long runs at the row's σ (:func:`petlab.certificates.steady_disagreement`)
    beside the certified bound.
``certificates_delays.csv``
    the four agents with each delay setting of :data:`DELAY_SETTINGS` (the paper's set, per-neighbour delays,
    every delay in [0, 0.014] s) at the example's σ (or at :data:`SIGMA_REPORT_FRACTION` of σ_max with the
    paper's delays where the example's σ has no certificate), the rate searched from the delay-free one.
``edges.csv``
    every σ the edge searches tried: bounded or not, and the largest disagreement of the last quarter.
``tradeoff_points.csv``
    the certified trade-off's candidates, without delays and with the paper's delays: for each rule, σ on
    :data:`SIGMA_FRACTIONS` of σ_max and each target D on the ultimate ``max_ij ‖x_i − x_j‖``
    (:data:`TARGETS`), the largest η whose certificate meets the target (the bound is linear in η: the
    certificate at the example's η carried to η = :data:`ETA_SAFETY` · D²/B₁, re-checked,
    :meth:`petlab.certificates.Certificate.at_eta`), and the broadcasts and disagreement of the example's
    simulation (seeds :data:`SEEDS`) in the certified setting (the rule with its dead time, the example's random
    delays).
``tradeoff.csv``
    per (rule, delays, target), the certified candidate with the fewest broadcasts (median over seeds).
``meta.json``
    what made the tables, their inputs and SHA-256, package versions (no path, no time stamp).
``timings.csv``
    the wall times ``solve_s`` and ``attack_s`` of every row of the tables (``table``, ``row``): not results, so
    kept out of them (they change from run to run and machine to machine); :func:`read_certificates` joins them
    back.

Every ``strategy`` column holds a spec :func:`petlab.strategies.get_strategy` accepts (with the relative rule's η
and the dead time), so that a row re-runs from its table with its ``sigma``, ``eta`` and ``rate``.  Numbers are
written as :mod:`petlab.precision` says (results with 6 significant digits).  The report's rows on certificates
(:mod:`petlab.products.certificate_claims`) read the tables; they never solve an LMI.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from .._validate import PetlabValueError
from ..precision import table_csv

__all__ = [
    "RULES", "TARGETS", "TABLE_NAMES", "TRADEOFF_COLUMNS", "SIGMA_FRACTIONS", "SIGMA_REPORT_FRACTION", "SEEDS",
    "ETA_SAFETY", "CERTIFICATE_COLUMNS", "DELAY_SETTINGS", "DELAYED_COLUMNS", "EDGE_COLUMNS", "EDGE_SETTINGS",
    "TIMING_COLUMNS", "TIMINGS_FILE", "rule_strategy", "certificate_row", "rule_tables", "tradeoff_rows", "tradeoff_tables",
    "cost_of_guarantee", "two_agent_system", "write_certificates", "read_certificates", "main",
]

#: The rules certified: the relative threshold with η and the paper's models, and the paper's own rules.
RULES = ("relative", "theorem2", "theorem3-state")
#: Targets on the ultimate ``max_ij ‖x_i − x_j‖`` (between samples included) of the trade-off.
TARGETS = (0.1, 0.3, 1.0, 3.0, 10.0)
#: σ of the trade-off's candidates, as fractions of the rule's σ_max in the trade-off's setting.
SIGMA_FRACTIONS = (0.5, 0.75)
#: The certificate reported beside σ_max, at this fraction of it (case ``sigma_fraction``).
SIGMA_REPORT_FRACTION = 0.75
#: Delay seeds of every simulated candidate (those of :mod:`petlab.products.compare`).
SEEDS = tuple(range(10))
#: η of a candidate is this fraction of the η at which the bound equals the target exactly.
ETA_SAFETY = 0.98
#: The edge search and the steady-state runs (:func:`petlab.certificates.stability_edge`): seconds per run,
#: initial states, delay seeds with delays, relative width of the final bracket, first σ.
EDGE_SETTINGS = {"horizon": 100.0, "starts": 16, "seeds": (0, 1, 2, 3), "rtol": 0.05, "start": 1.0}
#: The delay settings of ``certificates_delays.csv``: label → (delays argument of :func:`petlab.certify` in
#: seconds, delay mode): the paper's set {0.010, 0.012, 0.014} s the same for every receiver, the same set per
#: neighbour, and every delay in [0, 0.014] s (Theorem 3's setting).
DELAY_SETTINGS = {"paper": ((0.010, 0.014), "same"), "per-neighbour": ((0.010, 0.014), "per-neighbour"),
                  "theorem3": (0.014, "same")}

CERTIFICATE_COLUMNS = (
    "rule", "strategy", "delays", "case", "sigma", "eta", "b", "sampling_period", "delay_bound", "status", "method",
    "sigma_max", "sigma_bracket_high", "rate", "lam", "V_inf", "pair_bound", "intersample_bound",
    "ultimate_disagreement", "margin_lmi", "margin_P", "margin_bound", "margin_required", "lmis", "attack_runs",
    "attack_steps", "attack_max_ratio", "attack_beam_ratio", "attack_max_pair_ratio", "attack_held", "solves",
    "sigma_edge", "sigma_edge_high", "conservatism", "steady_disagreement", "bound_over_steady", "solve_s",
    "attack_s", "message",
)
TRADEOFF_COLUMNS = (
    "rule", "strategy", "delays", "target", "sigma_fraction", "sigma", "eta", "status", "rate", "V_inf",
    "ultimate_disagreement", "meets_target", "margin_lmi", "broadcasts_q10", "broadcasts_median", "broadcasts_q90",
    "final_q10", "final_median", "final_q90", "mean_q10", "mean_median", "mean_q90", "delayed_broadcasts_median",
    "delayed_final_median", "delayed_mean_median", "solve_s",
)
DELAYED_COLUMNS = (
    "system", "rule", "strategy", "delays", "p_min", "p_max", "delay_mode", "dead_time", "sigma", "eta", "status",
    "method", "rate", "rate_source", "V_inf", "pair_bound", "intersample_bound", "ultimate_disagreement",
    "margin_lmi", "margin_P", "margin_bound", "margin_required", "modes", "lmis", "attack_runs", "attack_steps",
    "attack_max_ratio", "attack_beam_ratio", "attack_max_pair_ratio", "attack_held", "solves", "solve_s",
    "attack_s", "sigma_max_no_delays", "sigma_max_with_delays", "message",
)
EDGE_COLUMNS = ("rule", "strategy", "delays", "sigma", "bounded", "last_quarter_max", "runs", "horizon")
#: The tables of a certificates folder.
TABLE_NAMES = ("certificates", "certificates_delays", "edges", "tradeoff_points", "tradeoff")
#: The wall-time columns of the rows, written apart into ``timings.csv`` (:data:`TIMINGS_FILE`).
TIMING_COLUMNS = ("solve_s", "attack_s")
TIMINGS_FILE = "timings.csv"


def rule_strategy(rule: str, eta: float) -> str:
    """The strategy spec of a rule of :data:`RULES` at η (the relative rule takes η as an option).

    Parameters
    ----------
    rule : str
        ``relative`` (the relative threshold σ‖z_i‖² + η of [HDT13] with the paper's models,
        ``relative:models=1,eta=…``), ``theorem2`` or ``theorem3-state``.
    eta : float
        η ≥ 0.

    Returns
    -------
    str
    """
    if rule not in RULES:
        raise PetlabValueError(f"rule must be one of {', '.join(RULES)}; got {rule!r}")
    if rule == "relative":
        return f"relative:models=1,eta={float(eta)!r}" if eta > 0 else "relative:models=1"
    return rule


def _delays_argument(cfg, delays: str):
    """None (the delay-free loop) or the example's delay model (``[delays]`` of the config)."""
    return None if delays == "none" else cfg.delay_model()


def _with_dead_time(spec: str, cfg, delays: str) -> str:
    """The rule with a dead time of p = ⌈d/h⌉ steps when the setting has delays (:mod:`petlab.certificates` needs it with delays)."""
    if delays == "none":
        return spec
    from ..delays import seconds_to_steps

    p = int(seconds_to_steps(cfg.delay_bound, cfg.sampling_period))
    return f"{spec}{',' if ':' in spec else ':'}dead_time={p}"


def two_agent_system(cfg=None):
    """Two agents of the paper's example (its A, B, P and α on a path of 2): the smallest case with delays.

    Parameters
    ----------
    cfg : Config, optional
        Default :func:`petlab.load_paper_example`.

    Returns
    -------
    MultiAgentSystem
    """
    from ..config import load_paper_example
    from ..consensus import MultiAgentSystem
    from ..graph import path_graph

    cfg = load_paper_example() if cfg is None else cfg
    s = cfg.system()
    return MultiAgentSystem((s.A, s.B), path_graph(2), P=s.P, alpha=s.alpha)


def _nan(v):
    return math.nan if v is None else float(v)


def _attack_columns(rep) -> dict:
    """The attack's columns of a row (``rep`` None: not attacked, the certificate is not certified)."""
    return {"attack_runs": 0 if rep is None else rep.runs, "attack_steps": 0 if rep is None else rep.steps,
            "attack_max_ratio": math.nan if rep is None else rep.max_ratio,
            "attack_beam_ratio": math.nan if rep is None else _nan(rep.beam_ratio),
            "attack_max_pair_ratio": math.nan if rep is None else rep.max_pair_ratio,
            "attack_held": False if rep is None else bool(rep.held)}


def _certificate_columns(cert) -> dict:
    """The columns every table takes from a certificate: status, method, rate, bounds, margins."""
    m = cert.margins or {}
    ib = cert.intersample_bound
    return {"sigma": cert.sigma, "eta": cert.eta, "status": cert.status, "method": cert.method,
            "rate": _nan(cert.rate), "V_inf": _nan(cert.V_inf), "pair_bound": _nan(cert.pair_bound),
            "intersample_bound": _nan(ib), "ultimate_disagreement": math.nan if ib is None else math.sqrt(ib),
            "margin_lmi": _nan(m.get("lmi")), "margin_P": _nan(m.get("P")), "margin_bound": _nan(m.get("bound")),
            "margin_required": _nan(m.get("required")), "solves": cert.solves, "message": cert.message}


def certificate_row(cert, attack=None, *, rule: str, delays: str, case: str, strategy: str, search=None,
                    attack_s: float = 0.0) -> dict:
    """One row of ``certificates.csv`` from a certificate (and its attack and σ search); the edge columns NaN.

    Parameters
    ----------
    cert : Certificate
    attack : AttackReport, optional
        None when the certificate was not attacked (not certified).
    rule, delays, case : str
        The row's labels.
    strategy : str
        The spec the certificate was computed for (:func:`petlab.strategies.get_strategy` accepts it).
    search : SigmaSearch, optional
        The σ search the certificate came from (``sigma_max`` and its bracket).
    attack_s : float
        Wall time of the attack.

    Returns
    -------
    dict
        The keys of :data:`CERTIFICATE_COLUMNS`.
    """
    return {
        "rule": rule, "strategy": strategy, "delays": delays, "case": case, "b": cert.b,
        "sampling_period": cert.sampling_period, "delay_bound": cert.delay_bound,
        "sigma_max": math.nan if search is None or search.sigma_max is None else search.sigma_max,
        "sigma_bracket_high": math.nan if search is None else search.bracket[1], "lam": _nan(cert.lam),
        "lmis": cert.lmis or (len(cert.multipliers) if cert.multipliers is not None else 0),
        **_certificate_columns(cert), **_attack_columns(attack),
        "sigma_edge": math.nan, "sigma_edge_high": math.nan, "conservatism": math.nan,
        "steady_disagreement": math.nan, "bound_over_steady": math.nan,
        "solve_s": (search.solve_s if search is not None else cert.solve_s), "attack_s": attack_s,
    }


def _attacked(cert, attack_runs: int):
    """``(report, wall seconds)`` of the attack on a certified certificate (with delays: the beam's sequences too)."""
    from ..certificates import attack_certificate, attack_delayed

    if not cert.certified:
        return None, 0.0
    t0 = time.perf_counter()
    delayed = getattr(cert, "delays", None) is not None
    rep = attack_delayed(cert) if delayed else attack_certificate(cert, runs=attack_runs)
    return rep, time.perf_counter() - t0


def _certified_cases(system, cfg, rule: str, dl: str, *, attack_runs: int, tol: float, rate_start=None) -> tuple:
    """The rows ``paper``, ``sigma_max`` and ``sigma_fraction`` of one (rule, delay setting), and the certificates.

    With delays the σ search tests each σ by the solver's feasibility at the floor rate (the re-check of every
    transition costs more than a solve) and re-checks the final certificates (``verify_each=False``); the rate
    searches walk from ``rate_start`` (the delay-free rate).
    """
    from ..certificates import certify, max_sigma

    spec, eta = _with_dead_time(rule_strategy(rule, cfg.eta), cfg, dl), cfg.eta
    common = dict(sampling_period=cfg.sampling_period, b=cfg.b, delay_bound=cfg.delay_bound,
                  delays=_delays_argument(cfg, dl), eta=eta)
    cert = certify(system, spec, sigma=cfg.sigma, rate_start=rate_start, **common)
    rep, ta = _attacked(cert, attack_runs)
    rows = [certificate_row(cert, rep, rule=rule, delays=dl, case="paper", strategy=spec, attack_s=ta)]
    srch = max_sigma(system, spec, sigma_hi=None, tol=tol, fraction=SIGMA_REPORT_FRACTION, rate_start=rate_start,
                     verify_each=dl == "none", **common)
    certs = {"paper": cert, "sigma_max": srch.certificate, "sigma_fraction": srch.fraction_certificate}
    for case in ("sigma_max", "sigma_fraction"):
        if certs[case] is None:
            continue
        rep, ta = _attacked(certs[case], attack_runs)
        rows.append(certificate_row(certs[case], rep, rule=rule, delays=dl, case=case, strategy=spec, search=srch,
                                    attack_s=ta))
    return rows, certs, srch


def _edge_columns(system, cfg, rule: str, dl: str, rows: list, certs: dict, srch, e: dict) -> list:
    """The empirical stability edge of (rule, delay setting) into its rows, the steady-state disagreement at each
    row's σ; returns the edge search's evaluations (rows of ``edges.csv``)."""
    from ..certificates import stability_edge, steady_disagreement

    spec = _with_dead_time(rule_strategy(rule, cfg.eta), cfg, dl)
    run = dict(sampling_period=cfg.sampling_period, x0=cfg.x0, eta=cfg.eta, b=cfg.b, delays=_delays_argument(cfg, dl),
               delay_bound=cfg.delay_bound, horizon=e["horizon"], starts=e["starts"],
               seeds=e["seeds"] if dl != "none" else (0,))
    worst = certs["paper"] if certs["paper"].certified else None
    edge = stability_edge(system, spec, certificate=worst, rtol=e["rtol"], start=e["start"], **run)
    for r in rows:
        r["sigma_edge"], r["sigma_edge_high"] = _nan(edge.sigma_edge), edge.bracket[1]
        if srch.sigma_max is not None and edge.sigma_edge:
            r["conservatism"] = srch.sigma_max / edge.sigma_edge
        if r["status"] == "certified":
            c = certs[r["case"]]
            r["steady_disagreement"] = steady_disagreement(system, spec, sigma=r["sigma"], certificate=c, **run)
            r["bound_over_steady"] = r["ultimate_disagreement"] / r["steady_disagreement"]
    return [{"rule": rule, "strategy": spec, "delays": dl, "sigma": s, "bounded": ok, "last_quarter_max": peak,
             "runs": edge.runs, "horizon": edge.horizon} for s, ok, peak in edge.evaluations]


def _delayed_rows(system, cfg, rule: str, certs: dict, srch_free, srch_delays, rate_start, settings: dict) -> list:
    """The rows of ``certificates_delays.csv`` of one rule: the example with each delay setting (:data:`DELAY_SETTINGS`;
    the one equal to the example's own delays is the certificate of ``certificates.csv``, not solved again)."""
    from ..certificates import certify_delayed, delay_set

    h = cfg.sampling_period
    base = certs["paper"]
    sigma = cfg.sigma if base.certified or srch_delays.sigma_max is None else (
        SIGMA_REPORT_FRACTION * srch_delays.sigma_max)
    rows, own = [], delay_set(cfg.delay_model(), h)
    for label, (d, mode) in settings.items():
        ds = delay_set(d, h, mode=mode)
        spec = f"{rule_strategy(rule, cfg.eta)}{',' if rule == 'relative' else ':'}dead_time={ds.p_max}"
        cert = None
        if ds == own:  # the certificate of certificates.csv at this σ: not solved twice
            cert = next((c for c in (base, certs["sigma_fraction"]) if c is not None and c.sigma == sigma), None)
        if cert is None:
            cert = certify_delayed(system, spec, sampling_period=h, delays=d, mode=mode, sigma=sigma, eta=cfg.eta,
                                   b=cfg.b, delay_bound=cfg.delay_bound, rate_start=rate_start)
        rep, ta = _attacked(cert, 0)
        rows.append({"system": f"the paper's example ({system.N} agents)", "rule": rule, "strategy": spec, "delays": label,
                     "p_min": ds.p_min, "p_max": ds.p_max, "delay_mode": ds.mode, "dead_time": ds.p_max,
                     **_certificate_columns(cert), **_attack_columns(rep),
                     "rate_source": "searched from the delay-free rate" if rate_start else "searched",
                     "modes": cert.modes, "lmis": cert.lmis, "solve_s": cert.solve_s, "attack_s": ta,
                     "sigma_max_no_delays": _nan(srch_free.sigma_max),
                     "sigma_max_with_delays": _nan(srch_delays.sigma_max) if ds == own else math.nan})
    return rows


def rule_tables(case: dict) -> dict:
    """Every table's rows of one rule (a worker's job): the certificates without and with the example's delays, the
    edges, the example with each delay setting, the trade-off's candidates.

    Parameters
    ----------
    case : dict
        ``cfg``, ``rule``, ``delays`` (some of ``"none"``, ``"paper"``), ``settings`` (as :data:`DELAY_SETTINGS`),
        ``attack_runs``, ``tol``, ``edge`` (as :data:`EDGE_SETTINGS`), ``targets``, ``fractions``, ``seeds``.

    Returns
    -------
    dict
        ``{table name: list of rows}`` and ``log`` (lines).
    """
    cfg, rule = case["cfg"], case["rule"]
    system = cfg.system()
    out = {"certificates": [], "certificates_delays": [], "edges": [], "tradeoff_points": [], "log": []}
    found = {}
    rate0 = None
    for dl in case["delays"]:
        rows, certs, srch = _certified_cases(system, cfg, rule, dl, attack_runs=case["attack_runs"], tol=case["tol"],
                                             rate_start=rate0)
        out["edges"] += _edge_columns(system, cfg, rule, dl, rows, certs, srch, case["edge"])
        out["certificates"] += rows
        found[dl] = (certs, srch)
        rate0 = certs["paper"].rate if dl == "none" and certs["paper"].certified else rate0
        out["log"] += [f"{r['rule']:15s} delays={dl:5s} {r['case']:14s} σ={r['sigma']:.4g}: {r['status']} (σ_max "
                       f"{r['sigma_max']:.4g}, edge {r['sigma_edge']:.4g}, bound {r['ultimate_disagreement']:.4g}, "
                       f"steady {r['steady_disagreement']:.4g}, attack {r['attack_max_ratio']:.4g})" for r in rows]
    if "paper" in found and case["settings"]:
        out["certificates_delays"] = _delayed_rows(system, cfg, rule, found["paper"][0], found.get(
            "none", found["paper"])[1], found["paper"][1], rate0, case["settings"])
    for dl in case["delays"] if case["targets"] else ():  # without delays too: the explorer's designs start there
        out["tradeoff_points"] += tradeoff_rows(system, cfg, rule, dl, *found[dl], targets=case["targets"],
                                                fractions=case["fractions"], seeds=case["seeds"])
    return out


def _quantiles(v) -> tuple:
    v = np.asarray(v, dtype=float)
    return tuple(float(q) for q in np.quantile(v, [0.1, 0.5, 0.9]))


def _simulate_candidate(system, cfg, spec: str, sigma: float, eta: float, delayed: bool, seeds) -> dict:
    """Broadcasts, final and time-averaged disagreement over seeds, measured as
    :func:`petlab.products.compare.run_batch` does (the comparison's system ``paper`` is this example: same x0, h,
    horizon and delays)."""
    from ..simulate import simulate_batch
    from .compare import DECIMATE

    ens = simulate_batch(system, np.asarray(cfg.x0), strategy=spec, eta=max(eta, 1e-300), sigma=sigma,
                         seeds=list(seeds), record="states", decimate=DECIMATE, sampling_period=cfg.sampling_period,
                         horizon=cfg.horizon, delays=cfg.delay_model() if delayed else None,
                         delay_bound=cfg.delay_bound, allow_unstable=True)
    dis = ens.disagreement
    mean = np.trapezoid(dis, ens.t, axis=1) / (ens.t[-1] - ens.t[0])
    return {"broadcasts": _quantiles(ens.broadcast_counts.sum(axis=1)), "final": _quantiles(ens.final_disagreement),
            "mean": _quantiles(mean)}


def tradeoff_rows(system, cfg, rule: str, delays: str, certs: dict, srch, *, targets=TARGETS,
                  fractions=SIGMA_FRACTIONS, seeds=SEEDS) -> list:
    """The certified trade-off's candidates of one rule: for σ = fraction · σ_max and each target D, the largest η
    whose certificate meets D, and its broadcasts in simulation.

    The certificate at σ and the example's η₀ (the σ search's at :data:`SIGMA_REPORT_FRACTION`, else solved, its
    rate walked from that one's) bounds ``max_ij ‖x_i − x_j‖²`` by B(η₀); the LMIs do not involve η and the
    constant is linear in it, so at η = :data:`ETA_SAFETY` · D² η₀/B(η₀) the same storages certify the target
    (:meth:`petlab.certificates.Certificate.at_eta`, re-checked on every transition).  Each candidate is simulated
    on the example (x0, h, horizon of ``cfg``: the comparison's system ``paper``; ``seeds``) in the certified
    setting (with delays: the rule with its dead time under the example's random delays), and with the example's
    delays.

    Parameters
    ----------
    system : MultiAgentSystem
    cfg : Config
    rule : str
        One of :data:`RULES`.
    delays : {"none", "paper"}
        The setting the certificates hold in.
    certs : dict
        The setting's certificates (``paper``, ``sigma_max``, ``sigma_fraction``) from its σ search ``srch``.
    srch : SigmaSearch
    targets, fractions, seeds
        See :data:`TARGETS`, :data:`SIGMA_FRACTIONS`, :data:`SEEDS`.

    Returns
    -------
    list of dict
        Rows of :data:`TRADEOFF_COLUMNS`.
    """
    from ..certificates import certify

    if srch.sigma_max is None:
        return []
    near = certs["sigma_fraction"]
    rows = []
    for frac in fractions:
        sigma = frac * srch.sigma_max
        base = near if near is not None and math.isclose(near.sigma, sigma, rel_tol=1e-12) else certify(
            system, _with_dead_time(rule_strategy(rule, cfg.eta), cfg, delays), sampling_period=cfg.sampling_period,
            sigma=sigma, eta=cfg.eta, b=cfg.b, delay_bound=cfg.delay_bound, delays=_delays_argument(cfg, delays),
            rate_start=None if near is None or not near.certified else near.rate)
        if not base.certified or not base.intersample_bound > 0:
            continue
        for D in targets:
            eta = float(f"{ETA_SAFETY * D * D * base.eta / base.intersample_bound:.4g}")
            spec = _with_dead_time(rule_strategy(rule, eta), cfg, delays)
            t0 = time.perf_counter()
            c = base.at_eta(eta, strategy=spec)
            row = {"rule": rule, "strategy": spec, "delays": delays, "target": D, "sigma_fraction": frac,
                   "sigma": sigma, "eta": eta, "status": c.status, "rate": _nan(c.rate), "V_inf": _nan(c.V_inf),
                   "ultimate_disagreement": math.sqrt(c.intersample_bound) if c.certified else math.nan,
                   "margin_lmi": _nan(c.margins.get("lmi")), "solve_s": time.perf_counter() - t0}
            row["meets_target"] = bool(c.certified and row["ultimate_disagreement"] <= D)
            sim = _simulate_candidate(system, cfg, spec, sigma, eta, delays == "paper", seeds)
            for k in ("broadcasts", "final", "mean"):
                row[f"{k}_q10"], row[f"{k}_median"], row[f"{k}_q90"] = sim[k]
            sim_d = sim if delays == "paper" else _simulate_candidate(system, cfg, spec, sigma, eta, True, seeds)
            row["delayed_broadcasts_median"] = sim_d["broadcasts"][1]
            row["delayed_final_median"], row["delayed_mean_median"] = sim_d["final"][1], sim_d["mean"][1]
            rows.append(row)
    return rows


def _best_candidates(points):
    """Per (rule, delays, target), the candidate that meets the target with the fewest broadcasts (``tradeoff.csv``)."""
    ok = points[points["meets_target"].astype(bool)]
    return (ok.sort_values(["rule", "delays", "target", "broadcasts_median", "sigma"])
            .groupby(["rule", "delays", "target"], sort=True).head(1).reset_index(drop=True))


def tradeoff_tables(cert_table, cfg=None, *, rules=RULES, targets=TARGETS, fractions=SIGMA_FRACTIONS, seeds=SEEDS,
                    delays: str = "none"):
    """The certified trade-off from a table of σ_max (:func:`tradeoff_rows` per rule): what the explorer asks off the
    tables of ``make certify``.

    Parameters
    ----------
    cert_table : DataFrame
        Rows with ``rule``, ``case``, ``status``, ``delays`` and ``sigma_max``: the certified ``sigma_max`` row of
        each rule in the setting ``delays`` gives its σ_max (rules without one are skipped).
    cfg : Config, optional
        Default :func:`petlab.load_paper_example`.
    rules, targets, fractions, seeds
        See :data:`RULES`, :data:`TARGETS`, :data:`SIGMA_FRACTIONS`, :data:`SEEDS`.
    delays : {"none", "paper"}
        The setting.

    Returns
    -------
    (DataFrame, DataFrame)
        The candidates (:data:`TRADEOFF_COLUMNS`) and the chosen one per rule and target.
    """
    import pandas as pd

    from ..certificates import SigmaSearch
    from ..config import load_paper_example

    cfg = load_paper_example() if cfg is None else cfg
    system, rows = cfg.system(), []
    for rule in rules:
        t = cert_table[(cert_table["rule"] == rule) & (cert_table["case"] == "sigma_max")
                       & (cert_table["status"] == "certified") & (cert_table["delays"] == delays)]
        if t.empty:
            continue
        srch = SigmaSearch(float(t["sigma_max"].iloc[0]), None, (), [], 0.0)
        rows += tradeoff_rows(system, cfg, rule, delays, {"sigma_fraction": None}, srch, targets=targets,
                              fractions=fractions, seeds=seeds)
    points = pd.DataFrame(rows, columns=list(TRADEOFF_COLUMNS))
    return points, _best_candidates(points)


def cost_of_guarantee(tradeoff, fronts, system: str = "paper", measure: str = "final_disagreement"):
    """Broadcasts of the cheapest certified (σ, η) per target against the empirical fronts at matched disagreement.

    For each target D of ``tradeoff``: the certified candidate with the fewest broadcasts over the
    rules (its certificate guarantees ``max_ij ‖x_i − x_j‖ ≤ D`` ultimately), and the fewest
    broadcasts of any point of the uncertified fronts (``data/comparison/fronts.csv``, seed
    medians) whose simulated ``measure`` is ≤ D (the same quality, observed, not guaranteed).

    Parameters
    ----------
    tradeoff : DataFrame
        ``tradeoff.csv``.
    fronts : DataFrame
        ``fronts.csv`` of the comparison.
    system, measure : str
        The comparison's system and measure.

    Returns
    -------
    DataFrame
        target, certified_rule, sigma, eta, certified_bound, certified_broadcasts, certified_simulated (the
        certified runs' own ``measure``), empirical_rule, empirical_broadcasts, empirical_quality, cost_ratio
        (certified / empirical broadcasts; NaN where no front point reaches D).
    """
    import pandas as pd

    f = fronts[(fronts["system"] == system) & (fronts["measure"] == measure)]
    col = {"final_disagreement": "final_median", "mean_disagreement": "mean_median"}[measure]
    rows = []
    for D, g in tradeoff.groupby("target", sort=True):
        best = g.sort_values(["broadcasts_median", "rule"]).iloc[0]
        reach = f[f["quality_median"] <= D]
        emp = reach.sort_values(["broadcasts_median", "rule"]).iloc[0] if not reach.empty else None
        rows.append({"target": float(D), "certified_rule": best["rule"], "sigma": best["sigma"], "eta": best["eta"],
                     "certified_bound": best["ultimate_disagreement"], "certified_broadcasts": best["broadcasts_median"],
                     "certified_simulated": best[col],
                     "empirical_rule": None if emp is None else emp["rule"],
                     "empirical_broadcasts": math.nan if emp is None else emp["broadcasts_median"],
                     "empirical_quality": math.nan if emp is None else emp["quality_median"]})
    out = pd.DataFrame(rows)
    if not out.empty:
        out["cost_ratio"] = out["certified_broadcasts"] / out["empirical_broadcasts"]
    return out


#: The columns of each table, in order (the wall times among them, as the rows hold them).
_COLUMNS_OF = {"certificates": CERTIFICATE_COLUMNS, "tradeoff_points": TRADEOFF_COLUMNS, "tradeoff": TRADEOFF_COLUMNS,
               "certificates_delays": DELAYED_COLUMNS, "edges": EDGE_COLUMNS}


def _split_timings(tables: dict):
    """``({name: table without its wall times}, timings table)``: results and timings apart."""
    import pandas as pd

    results, timings = {}, []
    for name, df in tables.items():
        cols = [c for c in TIMING_COLUMNS if c in df.columns]
        results[name] = df.drop(columns=cols)
        t = df[cols].copy()
        t.insert(0, "row", range(len(df)))
        t.insert(0, "table", name)
        timings.append(t)
    return results, pd.concat(timings, ignore_index=True)[["table", "row", *TIMING_COLUMNS]]


def write_certificates(out_dir, cfg=None, *, rules=RULES, delays=("none", "paper"), settings=None, targets=TARGETS,
                       fractions=SIGMA_FRACTIONS, seeds=SEEDS, attack_runs: int = 16, tol: float = 1e-2, edge=None,
                       workers: int = 3, log=None) -> dict:
    """Compute and write the tables of the module notes (:data:`TABLE_NAMES`), ``timings.csv`` and ``meta.json``.

    Each rule is one job (:func:`rule_tables`), on ``workers`` spawned processes (:func:`petlab.parallel.map_cases`).

    Parameters
    ----------
    out_dir : path
        The folder (created if missing; ``make certify`` passes ``data/certificates``).
    cfg : Config, optional
        Default :func:`petlab.load_paper_example`.
    rules : sequence of str
        Some of :data:`RULES`.
    delays : sequence of {"none", "paper"}
        The settings of ``certificates.csv``: without delays, with the example's (``[delays]`` of the config).
    settings : dict, optional
        The delay settings of ``certificates_delays.csv`` (default :data:`DELAY_SETTINGS`; written when ``delays``
        holds ``"paper"``).
    targets, fractions, seeds
        See :data:`TARGETS`, :data:`SIGMA_FRACTIONS`, :data:`SEEDS`; an empty ``targets`` skips the trade-off (its
        tables are then written empty).
    attack_runs : int
        Initial directions of each delay-free attack (each at three sizes).
    tol : float
        Relative width of the σ_max brackets.
    edge : dict, optional
        Changes to :data:`EDGE_SETTINGS`.
    workers : int
        Worker processes.
    log : callable, optional

    Returns
    -------
    dict
        The meta data written.
    """
    import pandas as pd

    from ..config import load_paper_example
    from ..io import package_versions, write_bytes_atomic
    from ..parallel import map_cases

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_paper_example() if cfg is None else cfg
    settings = DELAY_SETTINGS if settings is None else dict(settings)
    edge = {**EDGE_SETTINGS, **(edge or {})}
    parts = map_cases(rule_tables, [dict(cfg=cfg, rule=r, delays=tuple(delays), settings=settings,
                                         attack_runs=attack_runs, tol=tol, edge=edge, targets=tuple(targets),
                                         fractions=tuple(fractions), seeds=tuple(seeds)) for r in rules],
                      workers=min(workers, len(rules)))
    tables = {}
    for name in ("certificates", "certificates_delays", "edges", "tradeoff_points"):
        tables[name] = pd.DataFrame([r for p in parts for r in p[name]], columns=list(_COLUMNS_OF[name]))
    tables["tradeoff"] = _best_candidates(tables["tradeoff_points"])
    for p in parts:
        for line in p["log"]:
            log is not None and log(line)
    results, timings = _split_timings({n: tables[n] for n in TABLE_NAMES})
    data = {name: table_csv(df) for name, df in results.items()}
    for name, b in data.items():
        write_bytes_atomic(out / f"{name}.csv", b)
    write_bytes_atomic(out / TIMINGS_FILE, table_csv(timings, sig=3))
    meta = {
        "what": "certificates of practical consensus (S-procedure LMIs on the exact sampled loop; with delays the "
                "decomposed method, every transition re-checked) for the paper's example without and with its delays, "
                "the empirical stability edges, and the certified trade-off between the ultimate disagreement and "
                "broadcasts",
        "made_by": "python -m petlab.products.certificate_tables OUT_DIR (make certify)",
        "example": {"sampling_period": cfg.sampling_period, "delay_bound": cfg.delay_bound, "eta": cfg.eta,
                    "sigma": cfg.sigma, "b": cfg.b, "delay_set": None if cfg.delay_set is None else list(cfg.delay_set),
                    "horizon": cfg.horizon},
        "rules": {r: rule_strategy(r, cfg.eta) for r in rules},
        "delays": list(delays),
        "delay_settings": {k: [list(d) if isinstance(d, tuple) else d, m] for k, (d, m) in settings.items()},
        "targets": list(targets), "sigma_fractions": list(fractions), "sigma_report_fraction": SIGMA_REPORT_FRACTION,
        "seeds": list(seeds), "eta_safety": ETA_SAFETY, "sigma_tol": tol, "attack_runs": attack_runs,
        "edge": {k: list(v) if isinstance(v, tuple) else v for k, v in edge.items()},
        "files": {f"{n}.csv": hashlib.sha256(b).hexdigest() for n, b in data.items()},
        "timings": f"{TIMINGS_FILE}: the wall times {', '.join(TIMING_COLUMNS)} of every row (not results)",
        "versions": {k: v for k, v in package_versions().items() if v is not None},
    }
    write_bytes_atomic(out / "meta.json", (json.dumps(meta, indent=1, sort_keys=True) + "\n").encode())
    return meta


def read_certificates(folder) -> dict:
    """The tables of a certificates folder (``data/certificates/``), with their wall times joined back.

    Parameters
    ----------
    folder : path

    Returns
    -------
    dict
        The tables of :data:`TABLE_NAMES` (DataFrames, with the columns of ``timings.csv`` when it is there) and
        ``meta`` (dict).
    """
    import pandas as pd

    folder = Path(folder)
    missing = [n for n in TABLE_NAMES if not (folder / f"{n}.csv").exists()]
    if missing:
        raise PetlabValueError(f"{folder.name}/ lacks {', '.join(m + '.csv' for m in missing)}; run `make certify`")
    out = {n: pd.read_csv(folder / f"{n}.csv") for n in TABLE_NAMES}
    if (folder / TIMINGS_FILE).exists():
        timings = pd.read_csv(folder / TIMINGS_FILE)
        for n in TABLE_NAMES:
            t = timings[timings["table"] == n].set_index("row")
            for c in TIMING_COLUMNS:
                if t[c].notna().any():
                    out[n][c] = t[c].reindex(range(len(out[n]))).to_numpy()
            order = _COLUMNS_OF[n]
            out[n] = out[n][[c for c in order if c in out[n].columns] + [c for c in out[n].columns if c not in order]]
    out["meta"] = json.loads((folder / "meta.json").read_text())
    return out


def main(argv=None) -> int:
    """``python -m petlab.products.certificate_tables OUT_DIR [--quick]``: write the certificate tables into OUT_DIR."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m petlab.products.certificate_tables", description=main.__doc__)
    ap.add_argument("out", help="the folder of the tables (make certify: data/certificates)")
    ap.add_argument("--no-tradeoff", action="store_true", help="skip the trade-off (empty tradeoff tables)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        write_certificates(args.out, targets=() if args.no_tradeoff else TARGETS, log=lambda s: print(s, flush=True))
    except PetlabValueError as exc:
        print(f"error: {exc}", flush=True)
        return 2
    print(f"certificates written to {args.out} in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
