"""The reproduction report's rows on certificates, read from ``data/certificates/certificates.csv``.

Whether a certificate of practical consensus exists for the paper's example, for which rule,
σ_max and the bound, without and with the paper's delays: the tables are made by ``make certify``
(:mod:`petlab.products.certificate_tables`); these rows compare their numbers and never solve an LMI.
"""

from __future__ import annotations

import math

from .certificate_tables import RULES
from .claims import claim_group

__all__ = ["RATIO_TOL", "certificate_holds", "certificate_claims", "delayed_claims"]

#: Attack ratio above which a certificate counts as broken (rounding of the simulation).
RATIO_TOL = 1e-9

# ----------------------------------------------------------------------------------------------
_PAPER_VALUE = {
    "relative": "not in the paper (the relative threshold of [HDT13] with the paper's models and an η)",
    "theorem2": "Theorem 2 (eq:DecCond, eq:eta): consensus for σ ∈ (0, 1) with η from eq:eta, which has no solution "
                "for this A (notebook 12): no certificate",
    "theorem3-state": "Theorem 3 (eq:CondDelay, eq:etadel): consensus for σ ∈ (0, 1) with η from eq:etadel, which has "
                      "no solution for this A (notebook 12): no certificate",
}
_WHERE = {"relative": "sec:one ([HDT13])", "theorem2": "Theorem 2 (eq:DecCond, eq:eta)",
          "theorem3-state": "Theorem 3 (eq:CondDelay, eq:etadel)"}
_DELAYS_TEXT = {"none": "without delays", "paper": "with the paper's delays (p = 7)"}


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
    for dl in ("none", "paper"):
        for rule in RULES:
            t = table[(table["rule"] == rule) & (table["delays"] == dl)].set_index("case")
            if t.empty:
                continue
            top, at = t.loc["sigma_max"], t.loc["paper"]
            ok, ok_paper = certificate_holds(top), certificate_holds(at)
            claim = (f"a certificate of practical consensus exists for the paper's example, rule {rule}, "
                     f"{_DELAYS_TEXT[dl]}")
            if top["status"] == "not covered":
                value = f"not computed: {top['message']}"
            elif ok:
                value = (f"σ_max = {_g(top['sigma_max'])} at η = {_g(top['eta'])} (bracket [{_g(top['sigma_max'])}, "
                         f"{_g(top['sigma_bracket_high'])})): rate {_g(top['rate'])} 1/s, ultimate max‖x_i − x_j‖ ≤ "
                         f"{_g(top['ultimate_disagreement'])} (between samples); LMI margin {_g(top['margin_lmi'])}; "
                         f"attack: largest V/envelope {_g(top['attack_max_ratio'])} over {int(top['attack_runs'])} runs; "
                         f"at the example's σ = {_g(at['sigma'])}: {at['status']}"
                         + (f", ultimate max‖x_i − x_j‖ ≤ {_g(at['ultimate_disagreement'])}" if ok_paper else ""))
            else:
                value = f"{top['status']} at every σ searched: {top['message']}"
            expl = ("S-procedure LMIs on the exact sampled loop (petlab.certify), one per firing set, re-checked in "
                    "floating point; 'certified' needs every margin ≥ the required one and the simulations of the attack "
                    "(petlab.attack_certificate) under the envelope; read from data/certificates/certificates.csv "
                    "(make certify)")
            out.append((f"certificate_{rule}_{dl}", claim, _WHERE[rule], _PAPER_VALUE[rule], value,
                        "certified" if ok else "not certified", expl))
    return out


_DELAYED_TEXT = {"none": "without delays", "theorem3": "with every delay sequence in [0, 0.014] s (p = 0…7)",
                 "paper": "with every delay sequence in {0.010, 0.012, 0.014} s (p = 5…7)"}


def _sigma_max_text(r) -> str:
    smax = r.get("sigma_max_no_delays", math.nan)
    if smax is None or (isinstance(smax, float) and math.isnan(smax)):
        return ""
    held = not math.isnan(r.get("sigma_max_with_delays", math.nan))
    return (f"; the σ_max without delays ({_g(smax)}) is " + ("certified with these delays too" if held else
            "not certified with these delays (σ_max with delays not searched further)"))


def delayed_claims(table) -> list[tuple[str, ...]]:
    """The report's rows on certificates with delays (two agents of the paper's example, ``certificates_delays.csv``).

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
        if r["delays"] == "none":
            continue
        ok = certificate_holds(r)
        claim = (f"a certificate of practical consensus exists for two agents of the paper's example (A, B, P on a path "
                 f"of 2), rule {r['rule']} with a dead time of {int(r['dead_time'])} steps, {_DELAYED_TEXT.get(r['delays'], r['delays'])}")
        if ok:
            value = (f"σ = {_g(r['sigma'])}, η = {_g(r['eta'])}: rate {_g(r['rate'])} 1/s ({r['rate_source']}), ultimate "
                     f"max‖x_i − x_j‖ ≤ {_g(r['ultimate_disagreement'])} (between samples) for every delay sequence; "
                     f"{int(r['modes'])} storages, {int(r['lmis'])} LMIs, LMI margin {_g(r['margin_lmi'])}; attack: "
                     f"largest V/envelope {_g(r['attack_max_ratio'])} over {int(r['attack_runs'])} runs"
                     + _sigma_max_text(r))
        else:
            value = f"{r['status']}: {r['message']}"
        expl = ("petlab.delayed: the lifted loop with one discrepancy per message in flight, one storage per mode (clocks, "
                "messages in flight), one LMI per transition (arrivals, firing set, delays), re-checked in floating point "
                "and attacked by simulation (longest, shortest, alternating and random delays); the dead time (no "
                "broadcast within p steps of the last) is a deviation from the paper's rules, the same in the kernel; "
                "read from data/certificates/certificates_delays.csv (make certify)")
        out.append((f"certificate_two_agents_{r['rule']}_{r['delays']}", claim, _WHERE[r["rule"]],
                    "Theorem 3 (eq:CondDelay, eq:etadel) covers delays ≤ d, but eq:etadel has no solution for this A",
                    value, "certified" if ok else "not certified", expl))
    return out


@claim_group("certificates", statuses=("certified", "not certified"))
def _certificate_report_rows(ctx):
    """The report's rows on certificates (none until ``make certify`` has written the table)."""
    from ..paths import output_path

    path = output_path("data/certificates/certificates.csv")
    if path is None or not path.exists():
        return None
    import pandas as pd

    rows = certificate_claims(pd.read_csv(path))
    delayed = path.parent / "certificates_delays.csv"
    if delayed.exists():
        rows += delayed_claims(pd.read_csv(delayed))
    return rows
