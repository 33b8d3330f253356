"""The reproduction report's rows on certificates, read from ``data/certificates/certificates.csv``.

Whether a certificate of practical consensus exists for the paper's example, for which rule,
σ_max and the bound, without and with the paper's delays: the tables are made by ``make certify``
(:mod:`petlab.products.certificate_tables`); these rows compare their numbers and never solve an LMI.
"""

from __future__ import annotations

import math

from .certificate_tables import RULES
from .claims import claim_group

__all__ = ["RATIO_TOL", "CONSERVATISM_AIM", "certificate_holds", "certificate_claims", "delayed_claims",
           "conservatism_claims"]

#: Attack ratio above which a certificate counts as broken (rounding of the simulation).
RATIO_TOL = 1e-9
#: The conservatism σ_max/σ_edge issue 29 aims at on the paper's example.
CONSERVATISM_AIM = 0.5

# ----------------------------------------------------------------------------------------------
#: What the paper says of each rule, without and with delays (Theorem 2 has none; Theorem 3 covers delays ≤ d).
_PAPER_VALUE = {
    ("relative", "none"): "not in the paper (the relative threshold of [HDT13] with the paper's models and an η)",
    ("relative", "paper"): "not in the paper (the relative threshold of [HDT13] with the paper's models and an η)",
    ("theorem2", "none"): "Theorem 2 (eq:DecCond, eq:eta): consensus for σ ∈ (0, 1) with η from eq:eta, which has no "
                          "solution for this A (notebook 12): no certificate",
    ("theorem2", "paper"): "Theorem 2 (eq:DecCond, eq:eta) is stated without delays; delays are Theorem 3's setting: "
                           "no certificate of this rule with delays",
    ("theorem3-state", "none"): "Theorem 3 (eq:CondDelay, eq:etadel): consensus for σ ∈ (0, 1) with η from eq:etadel, "
                                "which has no solution for this A (notebook 12): no certificate",
    ("theorem3-state", "paper"): "Theorem 3 (eq:CondDelay, eq:etadel): consensus with delays ≤ d for σ ∈ (0, 1) with η "
                                 "from eq:etadel, which has no solution for this A (notebook 12): no certificate",
}
_WHERE = {"relative": "sec:one ([HDT13])", "theorem2": "Theorem 2 (eq:DecCond, eq:eta)",
          "theorem3-state": "Theorem 3 (eq:CondDelay, eq:etadel)"}
_DELAYS_TEXT = {"none": "without delays",
                "paper": "with the paper's delays (every sequence of 5–7 steps, the same for every receiver; the rule "
                         "with a dead time of 7 steps)"}


def _settings(table):
    """``(delays, rule, rows by case)`` of every (delay setting, rule) of ``certificates.csv`` that has rows."""
    for dl in ("none", "paper"):
        for rule in RULES:
            t = table[(table["rule"] == rule) & (table["delays"] == dl)].set_index("case")
            if not t.empty:
                yield dl, rule, t


def certificate_holds(r) -> bool:
    """Whether a row of ``certificates.csv`` counts as certified: status certified, every margin at least
    the required one, the attack's largest ratios ≤ 1 + :data:`RATIO_TOL` (NaN fails every comparison).

    Parameters
    ----------
    r : mapping
        A row of ``certificates.csv``.

    Returns
    -------
    bool
    """
    return bool(r["status"] == "certified" and r["margin_lmi"] >= r["margin_required"]
                and r["margin_P"] >= r["margin_required"] and r["margin_bound"] >= r["margin_required"]
                and r["attack_max_ratio"] <= 1 + RATIO_TOL and r["attack_max_pair_ratio"] <= 1 + RATIO_TOL)


def _g(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4g}"


def certificate_claims(table) -> list[tuple[str, ...]]:
    """The report's rows: per rule and delay setting, whether a certificate exists for the paper's example.

    Status ``certified`` when the σ_max row is certified with every margin at least the required
    one and the attack's largest ratios ≤ 1, ``not certified`` otherwise (the
    row says why: infeasible, inconclusive, or not covered by the method).

    Parameters
    ----------
    table : DataFrame
        ``certificates.csv``.

    Returns
    -------
    list of tuple
        ``(key, claim, where, paper_value, reproduced_value, status, explanation)``.
    """
    out = []
    for dl, rule, t in _settings(table):
        top, at = t.loc["sigma_max"], t.loc["paper"]
        ok, ok_paper = certificate_holds(top), certificate_holds(at)
        claim = (f"a certificate of practical consensus exists for the paper's example, rule {rule}, "
                 f"{_DELAYS_TEXT[dl]}")
        if top["status"] == "not covered":
            value = f"not computed: {top['message']}"
        elif ok:
            frac = t.loc["sigma_fraction"] if "sigma_fraction" in t.index else None
            value = (f"σ_max = {_g(top['sigma_max'])} at η = {_g(top['eta'])} (searched without an upper end, "
                     f"bracket [{_g(top['sigma_max'])}, {_g(top['sigma_bracket_high'])}), method "
                     f"{top['method']}): rate {_g(top['rate'])} 1/s, ultimate max‖x_i − x_j‖ ≤ "
                     f"{_g(top['ultimate_disagreement'])} (between samples); LMI margin {_g(top['margin_lmi'])}; "
                     f"attack: largest V/envelope {_g(top['attack_max_ratio'])} over {int(top['attack_runs'])} runs"
                     + (f"; at {_g(frac['sigma'] / top['sigma_max'])} σ_max = {_g(frac['sigma'])}: ultimate "
                        f"max‖x_i − x_j‖ ≤ {_g(frac['ultimate_disagreement'])}" if frac is not None
                        and certificate_holds(frac) else "")
                     + f"; at the example's σ = {_g(at['sigma'])}: {at['status']}"
                     + (f", ultimate max‖x_i − x_j‖ ≤ {_g(at['ultimate_disagreement'])} (largest steady-state "
                        f"disagreement seen in simulation {_g(at['steady_disagreement'])})" if ok_paper else ""))
        else:
            value = f"{top['status']} at every σ searched: {top['message']}"
        expl = ("S-procedure LMIs on the exact sampled loop (petlab.certify; without delays one per firing set, with "
                "delays the decomposed method: per-agent LMIs that imply every transition's, every transition "
                "re-checked), re-checked in floating point; 'certified' needs every margin ≥ the required one and "
                "the simulations of the attack (petlab.certificates.attack_certificate; with delays also the "
                "sequences of a beam search over the arrivals) under the envelope; read from "
                "data/certificates/certificates.csv (make certify)")
        out.append((f"certificate_{rule}_{dl}", claim, _WHERE[rule], _PAPER_VALUE[rule, dl], value,
                    "certified" if ok else "not certified", expl))
    return out


_DELAYED_TEXT = {"none": "without delays", "theorem3": "with every delay sequence in [0, 0.014] s (p = 0…7)",
                 "paper": "with every delay sequence in {0.010, 0.012, 0.014} s (p = 5…7), the same for every receiver",
                 "per-neighbour": "with every delay sequence in {0.010, 0.012, 0.014} s (p = 5…7), per neighbour"}


def delayed_claims(table) -> list[tuple[str, ...]]:
    """The report's rows on the four agents with each delay setting (``certificates_delays.csv``).

    Status ``certified`` when the row is certified with every margin at least the required one and
    the attack's largest ratios ≤ 1 + :data:`RATIO_TOL`, ``not certified`` otherwise.

    Parameters
    ----------
    table : DataFrame
        ``certificates_delays.csv``.

    Returns
    -------
    list of tuple
        ``(key, claim, where, paper_value, reproduced_value, status, explanation)``.
    """
    out = []
    for _, r in table.iterrows():
        ok = certificate_holds(r)
        claim = (f"a certificate of practical consensus exists for the paper's example (four agents), rule {r['rule']} "
                 f"with a dead time of {int(r['dead_time'])} steps, {_DELAYED_TEXT.get(r['delays'], r['delays'])}")
        if ok:
            smax = r.get("sigma_max_with_delays", math.nan)
            value = (f"σ = {_g(r['sigma'])}, η = {_g(r['eta'])}: rate {_g(r['rate'])} 1/s ({r['rate_source']}), ultimate "
                     f"max‖x_i − x_j‖ ≤ {_g(r['ultimate_disagreement'])} (between samples) for every delay sequence; "
                     f"{int(r['modes'])} storages, {int(r['lmis'])} transitions re-checked (method {r['method']}), LMI "
                     f"margin {_g(r['margin_lmi'])}; attack: largest V/envelope {_g(r['attack_max_ratio'])} over "
                     f"{int(r['attack_runs'])} runs (beam-searched delay sequences {_g(r['attack_beam_ratio'])})"
                     + (f"; σ_max with these delays {_g(smax)} (without delays {_g(r['sigma_max_no_delays'])})"
                        if not math.isnan(smax) else ""))
        else:
            value = f"{r['status']}: {r['message']}"
        expl = ("petlab.certificates, the decomposed method with delays: a common disagreement storage plus per-agent "
                "clock-dependent terms, per-agent LMIs that imply the LMI of every transition of the network (arrivals, "
                "firing set, delays), every transition re-checked in floating point and the bound attacked by simulation "
                "(worst directions; longest, shortest, alternating, random and beam-searched delay sequences); the dead "
                "time (no broadcast within p_max steps of the last) is a deviation from the paper's rules, the same in "
                "the kernel; read from data/certificates/certificates_delays.csv (make certify)")
        out.append((f"certificate_four_agents_{r['rule']}_{r['delays']}", claim, _WHERE[r["rule"]],
                    _PAPER_VALUE[r["rule"], "paper"], value, "certified" if ok else "not certified", expl))
    return out


def conservatism_claims(table) -> list[tuple[str, ...]]:
    """The report's rows on the method's conservatism: σ_max against the empirical stability edge, per rule and delays.

    Status ``holds empirically``: the edge is what simulations show (bounded runs from many starts up to
    ``sigma_edge``), beyond what any certificate here proves; the row gives ``σ_max / σ_edge`` against
    :data:`CONSERVATISM_AIM`.

    Parameters
    ----------
    table : DataFrame
        ``certificates.csv``.

    Returns
    -------
    list of tuple
        ``(key, claim, where, paper_value, reproduced_value, status, explanation)``.
    """
    out = []
    for dl, rule, t in _settings(table):
        if "sigma_max" in t.index and not math.isnan(t.loc["sigma_max", "sigma_edge"]):
            top = t.loc["sigma_max"]
            ratio = top["conservatism"]
            value = (f"σ_edge = {_g(top['sigma_edge'])} (bracket [{_g(top['sigma_edge'])}, "
                     f"{_g(top['sigma_edge_high'])})), σ_max = {_g(top['sigma_max'])}: σ_max/σ_edge = {_g(ratio)}, "
                     + ("at least" if ratio >= CONSERVATISM_AIM else "far below")
                     + f" the aim {_g(CONSERVATISM_AIM)}")
            expl = ("the edge: the largest σ at which 100 s runs from 16 starts (the paper's x0, the storage's worst "
                    "directions, random states at ×0.1, ×1, ×10), with delays under 4 delay seeds, stay bounded "
                    "(petlab.certificates.stability_edge: the last quarter's peak ≤ 2× the second's); near it the runs "
                    "are bounded with large disagreements, broadcasts are rare and the loop runs almost open on the "
                    "models, which one quadratic storage decreasing by λ at every instant cannot express; at σ_max the "
                    "largest feasible rate tends to the floor")
            out.append((f"certificate_conservatism_{rule}_{dl}", f"how far the certificates reach: rule {rule}, "
                        f"{_DELAYS_TEXT[dl]}, σ_max against the empirical stability edge", _WHERE[rule],
                        "the paper's theorems ask σ < 1 and certify nothing for this A", value, "holds empirically",
                        expl))
    return out


@claim_group("certificates", statuses=("certified", "not certified", "holds empirically"))
def _certificate_report_rows(ctx):
    """The report's rows on certificates (none until ``make certify`` has written the table)."""
    from ..paths import output_path

    path = output_path("data/certificates/certificates.csv")
    if path is None or not path.exists():
        return None
    import pandas as pd

    table = pd.read_csv(path)
    rows = certificate_claims(table) + conservatism_claims(table)
    delayed = path.parent / "certificates_delays.csv"
    if delayed.exists():
        rows += delayed_claims(pd.read_csv(delayed))
    return rows
