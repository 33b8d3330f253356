"""The certificates of the paper's example and what a guarantee costs in broadcasts (``make certify``).

``python -m petlab.products.certificate_tables OUT_DIR`` (the Makefile passes ``data/certificates``) writes, for the
example of :func:`petlab.load_paper_example` and the rules of :data:`RULES`:

``certificates.csv``
    one row per (rule, delays, case): the case ``paper`` certifies the example's σ and η
    (``[trigger]`` of ``paper_example.toml``), the case ``sigma_max`` the largest σ with a
    certificate at that η (:func:`petlab.max_sigma`); each row has the certificate's status,
    message, rate, λ, V_inf, the ultimate bounds on the pairwise disagreement (at the samples and
    between them), the margins of the floating-point re-check, and the attack's largest
    V/envelope and pair/bound ratios (:func:`petlab.certificates.attack_certificate`).  ``delays`` is ``none``
    (the delay-free loop) or ``paper`` (the example's delay set, p = 7): a row the certificate
    method does not cover yet has the status ``not covered`` and the method's one-line reason.
``tradeoff_points.csv``
    the certified trade-off's candidates: for each rule, σ on a grid of fractions of σ_max and each
    target D on the ultimate ``max_ij ‖x_i − x_j‖`` (:data:`TARGETS`), the largest η whose
    certificate meets the target (the bound is linear in η, so η = D²/B₁(σ) with B₁ the bound at
    η = 1, times :data:`ETA_SAFETY`), its own certificate (solved and re-checked at that η), and
    the broadcasts and disagreement of the example's simulation (seeds :data:`SEEDS`), in the
    certified setting and with the example's random delays (the setting of ``data/comparison/``).
``tradeoff.csv``
    per (rule, target), the certified candidate with the fewest broadcasts (median over seeds).
``meta.json``
    what made the tables, their inputs and SHA-256, package versions (no path, no time stamp).

``timings.csv``
    the wall times ``solve_s`` and ``attack_s`` of every row of the four tables (``table``, ``row``):
    not results, so kept out of them (they change from run to run and machine to machine);
    :func:`read_certificates` joins them back.

Numbers are written as :mod:`petlab.precision` says (results with 6 significant digits).
The report's rows on certificates (:mod:`petlab.products.certificate_claims`) read ``certificates.csv``;
they never solve an LMI.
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
    "RULES", "TARGETS", "TABLE_NAMES", "TRADEOFF_COLUMNS", "SIGMA_FRACTIONS", "SEEDS", "ETA_SAFETY", "CERTIFICATE_COLUMNS", "rule_strategy",
    "certificate_row", "certificate_table", "tradeoff_tables", "delayed_table", "two_agent_system", "DELAY_SETTINGS", "DELAYED_RULE_SETTINGS",
    "DELAYED_COLUMNS", "TIMING_COLUMNS", "TIMINGS_FILE", "cost_of_guarantee", "write_certificates", "read_certificates",
    "main",
]

#: The rules certified: the relative threshold with η and the paper's models, and the paper's own rules.
RULES = ("relative", "theorem2", "theorem3-state")
#: Targets on the ultimate ``max_ij ‖x_i − x_j‖`` (between samples included) of the trade-off.
TARGETS = (0.1, 0.3, 1.0, 3.0, 10.0)
#: σ of the trade-off's candidates, as fractions of the rule's σ_max without delays.
SIGMA_FRACTIONS = (0.5, 0.9)
#: Delay seeds of every simulated candidate (those of :mod:`petlab.products.compare`).
SEEDS = tuple(range(10))
#: η of a candidate is this fraction of the η at which the bound equals the target exactly
#: (the solver's c is not exactly linear in η; the certificate's own bound is what the table reports).
ETA_SAFETY = 0.98
#: Largest σ searched by :func:`petlab.max_sigma` (eq:DecCond asks σ < 1 of the paper's rules).
SIGMA_HI = 1.0

CERTIFICATE_COLUMNS = (
    "rule", "strategy", "delays", "case", "sigma", "eta", "b", "sampling_period", "delay_bound", "status", "sigma_max",
    "sigma_bracket_high", "rate", "lam", "V_inf", "pair_bound", "intersample_bound", "ultimate_disagreement",
    "margin_lmi", "margin_P", "margin_bound", "margin_required", "attack_runs", "attack_steps", "attack_max_ratio",
    "attack_max_pair_ratio", "attack_held", "solves", "solve_s", "attack_s", "message",
)
TRADEOFF_COLUMNS = (
    "rule", "strategy", "delays", "target", "sigma_fraction", "sigma", "eta", "status", "rate", "V_inf",
    "ultimate_disagreement", "meets_target", "margin_lmi", "broadcasts_q10", "broadcasts_median", "broadcasts_q90",
    "final_q10", "final_median", "final_q90", "mean_q10", "mean_median", "mean_q90", "delayed_broadcasts_median",
    "delayed_final_median", "delayed_mean_median", "solve_s",
)
#: The tables of a certificates folder.
TABLE_NAMES = ("certificates", "tradeoff_points", "tradeoff", "certificates_delays")
#: The wall-time columns of the rows, written apart into ``timings.csv`` (:data:`TIMINGS_FILE`).
TIMING_COLUMNS = ("solve_s", "attack_s")
TIMINGS_FILE = "timings.csv"
#: The delay settings of ``certificates_delays.csv``: label → delays argument of :func:`petlab.certify`
#: (seconds): every delay in [0, d] (Theorem 3's setting) and the paper's set {0.010, 0.012, 0.014} s.
DELAY_SETTINGS = {"theorem3": 0.014, "paper": (0.010, 0.014)}
DELAYED_COLUMNS = (
    "system", "rule", "strategy", "delays", "p_min", "p_max", "delay_mode", "dead_time", "sigma", "eta", "status",
    "rate", "rate_source", "V_inf", "pair_bound", "intersample_bound", "ultimate_disagreement", "margin_lmi",
    "margin_P", "margin_bound", "margin_required", "modes", "lmis", "attack_runs", "attack_steps", "attack_max_ratio",
    "attack_max_pair_ratio", "attack_held", "solves", "solve_s", "attack_s", "sigma_max_no_delays",
    "sigma_max_with_delays", "message",
)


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
    """Two agents of the paper's example (its A, B, P and α on a path of 2): where the certificate with delays is reachable.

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


def delayed_table(cfg=None, *, rules=RULES, settings=None, attack_starts: int = 4, attack_seeds: int = 3,
                  log=None):
    """The rows of ``certificates_delays.csv``: two agents of the paper's example, without and with delays.

    For each rule (η of the example; its σ, or half the σ_max without delays when the example's σ
    has no certificate) the certificate without delays (its rate searched), then
    with each delay setting of :data:`DELAY_SETTINGS` (:func:`petlab.certificates.certify_delayed`, the
    rule with a dead time of p_max steps) at the rate found without delays, else a tenth of it, else
    :data:`petlab.certificates.RATE_FLOOR` (a full rate search costs ten solves of a minute or more each);
    ``sigma_max_with_delays`` is the σ_max without delays when it is certified with the delays too (one
    solve at the floor rate; NaN: it is not, and the σ_max with delays is not searched further, each σ
    costing minutes); each certificate is attacked (:func:`petlab.certificates.attack_delayed`: worst directions, longest,
    shortest, alternating and random delay sequences).

    Parameters
    ----------
    cfg : Config, optional
    rules : sequence of str
    settings : dict, optional
        Default :data:`DELAY_SETTINGS`.
    attack_starts, attack_seeds : int
        Initial directions and random delay sequences of each attack.
    log : callable, optional

    Returns
    -------
    DataFrame
        Columns :data:`DELAYED_COLUMNS`.
    """
    import pandas as pd

    from ..certificates import RATE_FLOOR, attack_certificate, certify, max_sigma
    from ..config import load_paper_example
    from ..parallel import map_cases

    cfg = load_paper_example() if cfg is None else cfg
    two = two_agent_system(cfg)
    chosen = settings is None  # the default settings: each rule with its own (DELAYED_RULE_SETTINGS)
    settings = DELAY_SETTINGS if settings is None else settings
    h = cfg.sampling_period
    rows = []

    cases = []
    for rule in rules:
        spec = rule_strategy(rule, cfg.eta)
        common = dict(sampling_period=h, eta=cfg.eta, b=cfg.b, delay_bound=cfg.delay_bound)
        sigma = cfg.sigma
        srch = max_sigma(two, spec, sigma_hi=SIGMA_HI, tol=1e-2, **common)
        base = certify(two, spec, sigma=sigma, **common)
        if not base.certified and srch.sigma_max is not None:  # the example's σ is beyond what holds: half σ_max
            sigma = float(f"{srch.sigma_max / 2:.3g}")
            base = certify(two, spec, sigma=sigma, **common)
        t0 = time.perf_counter()
        rep = attack_certificate(base, runs=8) if base.certified else None
        rows.append(_delayed_row(base, rep, rule, "none", "searched", time.perf_counter() - t0)
                    | {"sigma_max_no_delays": _nan(srch.sigma_max)})
        r0 = base.rate if base.certified else RATE_FLOOR
        cases += [(cfg, rule, spec, sigma, dl, d, r0, attack_starts, attack_seeds, srch.sigma_max)
                  for dl, d in settings.items() if not chosen or dl in DELAYED_RULE_SETTINGS.get(rule, settings)]
    # the delayed certificates are independent: one per worker process (a solve takes minutes), spawned
    # (petlab.parallel: this process has BLAS and numba threads by now)
    for r in map_cases(_delayed_case, cases, workers=2):
        rows.append(r)
        if log is not None:
            log(f"two agents {r['rule']:15s} delays={r['delays']:9s} {r['status']}: rate {r['rate']:.4g}, ultimate "
                f"max|xi-xj| {r['ultimate_disagreement']:.4g}, {r['modes']} storages, {r['lmis']} LMIs, attack "
                f"ratio {r['attack_max_ratio']:.4g}, {r['solve_s']:.0f} s")
    order = {r: k for k, r in enumerate(rules)}
    rows.sort(key=lambda r: (order[r["rule"]], r["delays"] != "none"))
    return pd.DataFrame(rows, columns=list(DELAYED_COLUMNS))


#: Which delay settings of :data:`DELAY_SETTINGS` each rule is certified with in ``certificates_delays.csv``
#: (a solve with p = 7 takes minutes on two cores: Theorem 3's rule gets both, the others the paper's set).
DELAYED_RULE_SETTINGS = {"theorem3-state": ("theorem3", "paper"), "relative": ("paper",), "theorem2": ("paper",)}


def _delayed_case(case) -> dict:
    """One row of ``certificates_delays.csv`` with delays (a worker's job): certify at the rate without delays, a
    tenth of it, or RATE_FLOOR, then attack."""
    from ..certificates import RATE_FLOOR, attack_delayed, certify_delayed, delay_set

    cfg, rule, spec, sigma, dl, d, r0, starts, seeds, smax = case
    h = cfg.sampling_period
    two = two_agent_system(cfg)
    dead = delay_set(d, h).p_max
    dspec = f"{spec}{',' if ':' in spec else ':'}dead_time={dead}"
    cert = certify_delayed(two, dspec, sampling_period=h, sigma=sigma, eta=cfg.eta, b=cfg.b, delay_bound=cfg.delay_bound,
                           delays=d, rates=sorted({r0, r0 / 10, RATE_FLOOR}, reverse=True))
    src = ("the rate certified without delays" if cert.rate == r0 else
           "a tenth of the rate certified without delays" if cert.rate == r0 / 10 else "RATE_FLOOR")
    t0 = time.perf_counter()
    rep = attack_delayed(cert, starts=starts, seeds=seeds) if cert.certified else None
    row = _delayed_row(cert, rep, rule, dl, src, time.perf_counter() - t0)
    row["sigma_max_no_delays"] = _nan(smax)
    if smax is not None:  # does the σ_max without delays still hold with them? (one solve at the floor rate)
        top = certify_delayed(two, dspec, sampling_period=h, sigma=smax, eta=cfg.eta, b=cfg.b,
                              delay_bound=cfg.delay_bound, delays=d, rate=RATE_FLOOR)
        row["sigma_max_with_delays"] = smax if top.certified else math.nan
    return row


def _delayed_row(cert, rep, rule, dl, rate_source, ta) -> dict:
    m = cert.margins or {}
    ib = cert.intersample_bound
    ds = getattr(cert, "delays", None)
    return {"system": "two agents (path of 2)", "rule": rule, "strategy": cert.strategy
            if ds is None else f"{cert.strategy}:dead_time={cert.dead_time}", "delays": dl,
            "p_min": 0 if ds is None else ds.p_min, "p_max": 0 if ds is None else ds.p_max,
            "delay_mode": "" if ds is None else ds.mode, "dead_time": getattr(cert, "dead_time", 0),
            "sigma": cert.sigma, "eta": cert.eta, "status": cert.status, "rate": _nan(cert.rate),
            "rate_source": rate_source, "V_inf": _nan(cert.V_inf), "pair_bound": _nan(cert.pair_bound),
            "intersample_bound": _nan(ib), "ultimate_disagreement": math.nan if ib is None else math.sqrt(ib),
            "margin_lmi": _nan(m.get("lmi")), "margin_P": _nan(m.get("P")), "margin_bound": _nan(m.get("bound")),
            "margin_required": _nan(m.get("required")), "modes": getattr(cert, "modes", 1),
            "lmis": getattr(cert, "lmis", 0) or (len(cert.multipliers) if cert.multipliers is not None else 0),
            "attack_runs": 0 if rep is None else rep.runs, "attack_steps": 0 if rep is None else rep.steps,
            "attack_max_ratio": math.nan if rep is None else rep.max_ratio,
            "attack_max_pair_ratio": math.nan if rep is None else rep.max_pair_ratio,
            "attack_held": False if rep is None else bool(rep.held), "solves": cert.solves,
            "solve_s": cert.solve_s, "attack_s": ta, "sigma_max_no_delays": math.nan, "sigma_max_with_delays": math.nan,
            "message": cert.message}


def _nan(v):
    return math.nan if v is None else float(v)


def certificate_row(cert, attack=None, *, rule: str, delays: str, case: str, search=None,
                    attack_s: float = 0.0) -> dict:
    """One row of ``certificates.csv`` from a :class:`petlab.certificates.Certificate` (and its attack and σ search).

    Parameters
    ----------
    cert : Certificate
    attack : AttackReport, optional
        None when the certificate was not attacked (not certified).
    rule, delays, case : str
        The row's labels.
    search : SigmaSearch, optional
        The σ search the certificate came from (``sigma_max`` and its bracket).
    attack_s : float
        Wall time of the attack.

    Returns
    -------
    dict
        The keys of :data:`CERTIFICATE_COLUMNS`.
    """
    m = cert.margins or {}
    ib = cert.intersample_bound
    return {
        "rule": rule, "strategy": cert.strategy, "delays": delays, "case": case, "sigma": cert.sigma, "eta": cert.eta,
        "b": cert.b, "sampling_period": cert.sampling_period, "delay_bound": cert.delay_bound, "status": cert.status,
        "sigma_max": math.nan if search is None or search.sigma_max is None else search.sigma_max,
        "sigma_bracket_high": math.nan if search is None else search.bracket[1],
        "rate": _nan(cert.rate), "lam": _nan(cert.lam), "V_inf": _nan(cert.V_inf), "pair_bound": _nan(cert.pair_bound),
        "intersample_bound": _nan(ib), "ultimate_disagreement": math.nan if ib is None else math.sqrt(ib),
        "margin_lmi": _nan(m.get("lmi")), "margin_P": _nan(m.get("P")), "margin_bound": _nan(m.get("bound")),
        "margin_required": _nan(m.get("required")),
        "attack_runs": 0 if attack is None else attack.runs, "attack_steps": 0 if attack is None else attack.steps,
        "attack_max_ratio": math.nan if attack is None else attack.max_ratio,
        "attack_max_pair_ratio": math.nan if attack is None else attack.max_pair_ratio,
        "attack_held": False if attack is None else bool(attack.held), "solves": cert.solves,
        "solve_s": (search.solve_s if search is not None else cert.solve_s), "attack_s": attack_s,
        "message": cert.message,
    }


def _not_covered_row(cfg, rule: str, delays: str, case: str, sigma: float, eta: float, message: str,
                     spec: str | None = None) -> dict:
    row = {k: math.nan for k in CERTIFICATE_COLUMNS}
    row.update(rule=rule, strategy=rule_strategy(rule, eta) if spec is None else spec, delays=delays, case=case, sigma=sigma, eta=eta, b=cfg.b,
               sampling_period=cfg.sampling_period, delay_bound=cfg.delay_bound, status="not covered",
               attack_runs=0, attack_steps=0, attack_held=False, solves=0, solve_s=0.0, attack_s=0.0, message=message)
    return row


def _attacked(cert, attack_runs: int):
    from ..certificates import attack_certificate

    if not cert.certified:
        return None, 0.0
    t0 = time.perf_counter()
    rep = attack_certificate(cert, runs=attack_runs)
    return rep, time.perf_counter() - t0


def certificate_table(cfg=None, *, rules=RULES, delays=("none", "paper"), attack_runs: int = 16, tol: float = 1e-2,
                      log=None):
    """The rows of ``certificates.csv``: per rule and delay setting, the example's σ and η, and σ_max.

    Parameters
    ----------
    cfg : Config, optional
        Default :func:`petlab.load_paper_example`.
    rules : sequence of str
        Some of :data:`RULES`.
    delays : sequence of {"none", "paper"}
        The delay settings.
    attack_runs : int
        Initial directions of each attack (each at three sizes).
    tol : float
        Relative tolerance of σ_max.
    log : callable, optional
        Receives one line per row.

    Returns
    -------
    DataFrame
        Columns :data:`CERTIFICATE_COLUMNS`.
    """
    import pandas as pd

    from ..certificates import certify, max_sigma
    from ..config import load_paper_example

    cfg = load_paper_example() if cfg is None else cfg
    system = cfg.system()
    common = dict(sampling_period=cfg.sampling_period, b=cfg.b, delay_bound=cfg.delay_bound)
    rows = []
    for dl in delays:
        for rule in rules:
            spec, eta, sigma = _with_dead_time(rule_strategy(rule, cfg.eta), cfg, dl), cfg.eta, cfg.sigma
            try:
                d_arg = _delays_argument(cfg, dl)
                cert = certify(system, spec, sigma=sigma, eta=eta, delays=d_arg, **common)
                rep, ta = _attacked(cert, attack_runs)
                rows.append(certificate_row(cert, rep, rule=rule, delays=dl, case="paper", attack_s=ta))
                srch = max_sigma(system, spec, eta=eta, delays=d_arg, sigma_hi=SIGMA_HI, tol=tol, **common)
                rep, ta = _attacked(srch.certificate, attack_runs)
                rows.append(certificate_row(srch.certificate, rep, rule=rule, delays=dl, case="sigma_max",
                                            search=srch, attack_s=ta))
            except PetlabValueError as exc:  # the method does not cover this setting (e.g. delays): say so
                for case in ("paper", "sigma_max"):
                    rows.append(_not_covered_row(cfg, rule, dl, case, sigma, eta, str(exc), spec))
            if log is not None:
                for r in rows[-2:]:
                    log(f"{r['rule']:15s} delays={r['delays']:5s} {r['case']:9s} σ={r['sigma']:.4g} η={r['eta']:.4g}: "
                        f"{r['status']} (σ_max {r['sigma_max']:.4g}, ultimate max|xi-xj| {r['ultimate_disagreement']:.4g},"
                        f" attack ratio {r['attack_max_ratio']:.4g}, {r['solve_s']:.1f} s)")
    return pd.DataFrame(rows, columns=list(CERTIFICATE_COLUMNS))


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


def tradeoff_tables(cert_table, cfg=None, *, rules=RULES, targets=TARGETS, fractions=SIGMA_FRACTIONS, seeds=SEEDS,
                    log=None):
    """The certified trade-off: for each target on the ultimate disagreement, certified (σ, η) and their broadcasts.

    For each rule with a σ_max in ``cert_table`` (the delay setting ``paper`` when it is
    certified, else ``none``) and each σ = fraction · σ_max: the certificate at η = 1 gives the
    bound B₁(σ) on ``max_ij ‖x_i − x_j‖²``; the bound is linear in η (the LMIs do not involve η,
    the constant is linear in it), so η = ETA_SAFETY · D²/B₁(σ) is certified afresh at B₁'s rate
    and simulated on the example (x0, h, horizon of ``cfg``: the comparison's system ``paper``; ``seeds``), without delays
    and with the example's delays.  The candidate of a (rule, target) is the certified one that
    meets the target with the fewest broadcasts (median) in the certified setting.

    Parameters
    ----------
    cert_table : DataFrame
        ``certificates.csv`` (from :func:`certificate_table`).
    cfg : Config, optional
        Default :func:`petlab.load_paper_example`.
    rules, targets, fractions, seeds
        See :data:`RULES`, :data:`TARGETS`, :data:`SIGMA_FRACTIONS`, :data:`SEEDS`.
    log : callable, optional

    Returns
    -------
    (DataFrame, DataFrame)
        ``tradeoff_points`` (every candidate, :data:`TRADEOFF_COLUMNS`) and ``tradeoff`` (the chosen
        one per rule and target).
    """
    import pandas as pd

    from ..certificates import certify
    from ..config import load_paper_example

    cfg = load_paper_example() if cfg is None else cfg
    system = cfg.system()
    common = dict(sampling_period=cfg.sampling_period, b=cfg.b, delay_bound=cfg.delay_bound)
    rows = []
    for rule in rules:
        t = cert_table[(cert_table["rule"] == rule) & (cert_table["case"] == "sigma_max")]
        cert_ok = t[t["status"] == "certified"]
        if cert_ok.empty:
            continue
        dl = "paper" if (cert_ok["delays"] == "paper").any() else "none"
        smax = float(cert_ok[cert_ok["delays"] == dl]["sigma_max"].iloc[0])
        for frac in fractions:
            sigma = float(f"{frac * smax:.4g}")
            unit = certify(system, rule_strategy(rule, 1.0), sigma=sigma, eta=1.0,
                           delays=_delays_argument(cfg, dl), **common)
            if not unit.certified or not unit.intersample_bound > 0:
                continue
            for D in targets:
                eta = float(f"{ETA_SAFETY * D * D / unit.intersample_bound:.4g}")
                spec = rule_strategy(rule, eta)
                c = certify(system, spec, sigma=sigma, eta=eta, rate=unit.rate, delays=_delays_argument(cfg, dl),
                            **common)
                row = {"rule": rule, "strategy": spec, "delays": dl, "target": D, "sigma_fraction": frac, "sigma": sigma,
                       "eta": eta, "status": c.status, "rate": _nan(c.rate), "V_inf": _nan(c.V_inf),
                       "ultimate_disagreement": math.sqrt(c.intersample_bound) if c.certified else math.nan,
                       "margin_lmi": _nan(c.margins.get("lmi")), "solve_s": c.solve_s}
                row["meets_target"] = bool(c.certified and row["ultimate_disagreement"] <= D)
                sim = _simulate_candidate(system, cfg, spec, sigma, eta, dl == "paper", seeds)
                for k in ("broadcasts", "final", "mean"):
                    row[f"{k}_q10"], row[f"{k}_median"], row[f"{k}_q90"] = sim[k]
                if dl == "none":
                    sim_d = _simulate_candidate(system, cfg, spec, sigma, eta, True, seeds)
                else:
                    sim_d = sim
                row["delayed_broadcasts_median"] = sim_d["broadcasts"][1]
                row["delayed_final_median"], row["delayed_mean_median"] = sim_d["final"][1], sim_d["mean"][1]
                rows.append(row)
                if log is not None:
                    log(f"{rule:15s} D={D:<6g} σ={sigma:<8.4g} η={eta:<10.4g} {c.status}: bound "
                        f"{row['ultimate_disagreement']:.4g}, broadcasts {row['broadcasts_median']:.0f} "
                        f"(with delays {row['delayed_broadcasts_median']:.0f})")
    points = pd.DataFrame(rows, columns=list(TRADEOFF_COLUMNS))
    ok = points[points["meets_target"]]
    best = (ok.sort_values(["rule", "target", "broadcasts_median", "sigma"])
            .groupby(["rule", "target"], sort=True).head(1).reset_index(drop=True))
    return points, best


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
               "certificates_delays": DELAYED_COLUMNS}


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


def write_certificates(out_dir, cfg=None, *, rules=RULES, delays=("none", "paper"), targets=TARGETS,
                       fractions=SIGMA_FRACTIONS, seeds=SEEDS, attack_runs: int = 16, log=None) -> dict:
    """Compute and write ``certificates.csv``, ``tradeoff_points.csv``, ``tradeoff.csv`` and ``meta.json``.

    Parameters
    ----------
    out_dir : path
        The folder (created if missing; ``make certify`` passes ``data/certificates``).
    cfg : Config, optional
        Default :func:`petlab.load_paper_example`.
    rules, delays, targets, fractions, seeds, attack_runs
        See :func:`certificate_table` and :func:`tradeoff_tables`; an empty ``targets`` skips the
        trade-off (its tables are then written empty).
    log : callable, optional

    Returns
    -------
    dict
        The meta data written.
    """
    from ..config import load_paper_example
    from ..io import package_versions, write_bytes_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_paper_example() if cfg is None else cfg
    table = certificate_table(cfg, rules=rules, delays=delays, attack_runs=attack_runs, log=log)
    if targets:
        points, best = tradeoff_tables(table, cfg, rules=rules, targets=targets, fractions=fractions, seeds=seeds,
                                       log=log)
    else:
        import pandas as pd

        points = best = pd.DataFrame(columns=list(TRADEOFF_COLUMNS))
    delayed = delayed_table(cfg, rules=rules, log=log) if "paper" in delays else None
    if delayed is None:
        import pandas as pd

        delayed = pd.DataFrame(columns=list(DELAYED_COLUMNS))
    results, timings = _split_timings({"certificates": table, "tradeoff_points": points, "tradeoff": best,
                                       "certificates_delays": delayed})
    data = {name: table_csv(df) for name, df in results.items()}
    for name, b in data.items():
        write_bytes_atomic(out / f"{name}.csv", b)
    write_bytes_atomic(out / TIMINGS_FILE, table_csv(timings, sig=3))
    meta = {
        "what": "certificates of practical consensus (S-procedure LMIs on the exact sampled loop, issue 22) for the "
                "paper's example, and the certified trade-off between the ultimate disagreement and broadcasts",
        "made_by": "python -m petlab.products.certificate_tables OUT_DIR (make certify)",
        "example": {"sampling_period": cfg.sampling_period, "delay_bound": cfg.delay_bound, "eta": cfg.eta,
                    "sigma": cfg.sigma, "b": cfg.b, "delay_set": None if cfg.delay_set is None else list(cfg.delay_set),
                    "horizon": cfg.horizon},
        "rules": {r: rule_strategy(r, cfg.eta) for r in rules}, "delays": list(delays),
        "targets": list(targets), "sigma_fractions": list(fractions), "seeds": list(seeds), "eta_safety": ETA_SAFETY,
        "sigma_hi": SIGMA_HI, "attack_runs": attack_runs,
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
        ``certificates``, ``tradeoff_points``, ``tradeoff``, ``certificates_delays`` (DataFrames, with the
        columns of ``timings.csv`` when it is there) and ``meta`` (dict).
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
