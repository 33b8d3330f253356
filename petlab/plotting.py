"""Plotting helpers: each returns a matplotlib Figure and never saves or shows by itself.

Saving happens in one place, :func:`save_figure`, which writes PDF and PNG with
metadata stripped of dates so that ``make figures`` is byte-reproducible.

Figures of the paper (names as written by ``make figures`` into ``figures/``):

==========================  =====================================================  ==================================
file stem                   what it shows (from real simulation data)              drawn by
==========================  =====================================================  ==================================
fig1_sampling_events        sampling instants t_μ vs event instants t_{k_i},       :func:`plot_sampling_events`
                            ``x_i(t)`` and ``y_i(t_μ)`` (Fig. 1, fig:tutki)
fig2_discretisation_errors  ``x̆_i(t_μ⁻)``, ``y̆_j(t_μ⁻)`` from current and          :func:`plot_discretisation_errors`
                            previous samples (Fig. 2, eq:DExiyj)
fig3_delayed_models         ``x_i``, ``y_ii``, ``y_ij``, ``e_ii``, ``e_ij`` under  :func:`plot_delayed_models`
                            a delay (Fig. 3, eq:eii, eq:eij)
fig4_per_neighbour_delays   different delays to different neighbours (Fig. 4)      :func:`plot_delayed_models`
fig5_states                 states of the four agents, both dimensions (Fig. 5)    :func:`plot_states`
fig6_broadcasts             broadcast instants per agent (Fig. 6)                  :func:`plot_broadcasts`
fig7_broadcasts_zoom        the same, first 3 s (Fig. 7)                           :func:`plot_broadcasts`
==========================  =====================================================  ==================================

:func:`paper_figures` draws all of them (the notebooks and ``tests/test_figures.py``
call it), :func:`save_paper_figures` saves them and writes ``figures/meta.json``.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import matplotlib
import numpy as np

from ._validate import PetlabValueError, as_int, as_scalar
from .io import write_bytes_atomic

__all__ = [
    "save_figure",
    "subplots",
    "FIGURE_FORMATS",
    "PAPER_FIGURES",
    "EXPLANATORY_FIGURES",
    "EXAMPLE_FIGURES",
    "plot_states",
    "plot_broadcasts",
    "plot_lyapunov",
    "plot_tradeoff",
    "plot_certificate_tradeoff",
    "plot_storage_trace",
    "plot_sampling_events",
    "plot_discretisation_errors",
    "plot_delayed_models",
    "explanatory_runs",
    "explanatory_figures",
    "example_figures",
    "paper_figures",
    "save_paper_figures",
    "write_figure_meta",
    "figure_sources",
    "EXPLANATORY_SETTINGS",
    "EXPLANATORY_RUN_OF",
]

FIGURE_FORMATS = ("pdf", "png")
_METADATA = {
    "pdf": {"CreationDate": None, "ModDate": None, "Producer": None, "Creator": "petlab"},
    "png": {"Software": None},
    "svg": {"Date": None, "Creator": "petlab"},
}

EXPLANATORY_FIGURES = (
    "fig1_sampling_events",
    "fig2_discretisation_errors",
    "fig3_delayed_models",
    "fig4_per_neighbour_delays",
)
EXAMPLE_FIGURES = ("fig5_states", "fig6_broadcasts", "fig7_broadcasts_zoom")
PAPER_FIGURES = EXPLANATORY_FIGURES + EXAMPLE_FIGURES

#: One style for every figure, independent of the user's matplotlibrc (reproducible bytes).
_STYLE = {
    "figure.figsize": (6.4, 4.2),
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "lines.linewidth": 1.2,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.prop_cycle": matplotlib.cycler(color=["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]),
}


def save_figure(fig, name: str, folder: Path | str, formats=FIGURE_FORMATS, dpi: int = 150) -> list[Path]:
    """Write ``fig`` as ``folder/name.<fmt>`` for each format, atomically and deterministically.

    Dates are removed from the metadata, and ``svg.hashsalt`` is fixed, so the same figure
    gives the same bytes on every run.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    name : str
        File stem (``fig5_states``).
    folder : path
        Destination folder (``make figures`` passes the repository's ``figures/``, ``petlab.paths.FIGURES``).
    formats : sequence of str, optional
        File formats (default PDF and PNG).
    dpi : int, optional
        Resolution of the raster formats.

    Returns
    -------
    list of pathlib.Path
        The written files.
    """
    folder = Path(folder)
    out = []
    with matplotlib.rc_context({"svg.hashsalt": "petlab", "pdf.compression": 6}):
        for fmt in formats:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=dpi, metadata=_METADATA.get(fmt))
            path = folder / f"{name}.{fmt}"
            write_bytes_atomic(path, buf.getvalue())
            out.append(path)
    return out


def subplots(*args, fig=None, **kwargs):
    """``plt.subplots`` in the house style; with ``fig`` (a Figure pyplot does not manage), the same axes on it.

    A given ``fig`` is cleared and resized, so a widget can redraw the same Figure: pyplot never
    sees it, so the inline backend cannot publish it on its own (into the wrong output area).

    Parameters
    ----------
    *args
        ``nrows, ncols`` as ``matplotlib.pyplot.subplots``.
    fig : matplotlib.figure.Figure, optional
        A Figure to draw on again.
    **kwargs
        As ``matplotlib.pyplot.subplots`` (``figsize``, ``sharex``, …).

    Returns
    -------
    (Figure, Axes or array of Axes)
    """
    with matplotlib.rc_context(_STYLE):
        if fig is None:
            import matplotlib.pyplot as plt

            return plt.subplots(*args, **kwargs)
        fig.clear()
        fig.set_size_inches(kwargs.pop("figsize", matplotlib.rcParams["figure.figsize"]))
        return fig, fig.subplots(*args, **kwargs)


def _stride(n: int, target: int = 2500) -> int:
    """Plot every k-th sample so a line has at most ~``target`` points (the curves are smooth at that scale)."""
    return max(1, int(np.ceil(n / target)))


# -- Figures 5-7 and the notebooks' plots ----------------------------------------------------------
def plot_states(result, title: str | None = None, *, fig=None):
    """States of every agent, one panel per state dimension (Fig. 5, fig:states).

    The samples ``x_i(t_μ)`` are drawn (every k-th, at most ~2500 points per line).

    Parameters
    ----------
    result : SimulationResult
    title : str, optional
    fig : matplotlib.figure.Figure, optional
        Draw onto this figure (cleared) instead of a new pyplot figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    N, n = result.x.shape[1:]
    fig, axes = subplots(n, 1, sharex=True, squeeze=False, figsize=(6.4, 1.9 * n + 0.6), fig=fig)
    k = _stride(len(result.t))
    for d in range(n):
        ax = axes[d, 0]
        for i in range(N):
            ax.plot(result.t[::k], result.x[::k, i, d], label=f"agent {i + 1}")
        ax.set_ylabel(f"$x_{{i,{d + 1}}}(t)$")
    axes[0, 0].legend(ncol=min(N, 4), loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].set_title(title or f"States of the {N} agents ({result.strategy})")
    fig.tight_layout()
    return fig


def plot_broadcasts(result, t_max: float | None = None, title: str | None = None, *, fig=None):
    """Broadcast instants ``t_{k_i}`` of each agent (Fig. 6, fig:comm; Fig. 7 with ``t_max = 3``).

    The initial exchange at t = 0 is included (the simulator records it as every agent's
    first event).  With ``t_max`` only ``t ≤ t_max`` is shown.

    Parameters
    ----------
    result : SimulationResult
    t_max : float, optional
        Last time shown (default: the horizon).
    title : str, optional
    fig : matplotlib.figure.Figure, optional
        Draw onto this figure (cleared) instead of a new pyplot figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    N = result.x.shape[1]
    t_end = float(result.t[-1]) if t_max is None else as_scalar("t_max", t_max, low=0, low_open=True)
    fig, ax = subplots(figsize=(6.4, 0.55 * N + 1.3), fig=fig)
    for i in range(N):
        ev = result.event_times(i + 1)
        ev = ev[ev <= t_end + 1e-12]
        ax.vlines(ev, i + 1 - 0.38, i + 1 + 0.38, color=f"C{i % 6}", linewidth=0.8)
    ax.set_yticks(range(1, N + 1), [f"agent {i + 1}" for i in range(N)])
    ax.set_ylim(0.4, N + 0.6)
    ax.set_xlim(-0.01 * t_end, t_end)  # the initial exchange at t = 0 stays visible
    ax.invert_yaxis()
    ax.grid(axis="y", visible=False)
    ax.set_xlabel("t (s)")
    counts = [int(np.sum(result.event_times(i + 1) <= t_end + 1e-12)) for i in range(N)]
    ax.set_title(title or f"Broadcast instants, t ≤ {t_end:g} s ({result.strategy}); counts {counts}")
    fig.tight_layout()
    return fig


def plot_lyapunov(result, eta: float | None = None, title: str | None = None):
    """``V(t)`` (eq:LyapV, Q = P) on a log scale with the envelope eq:Voft and the level Nη/β.

    ``eta`` defaults to the run's η; for the ``continuous`` protocol (Lemma 2) the
    envelope is ``V(0)e^{−βt}`` (η = 0 in eq:Voft) unless ``eta`` is given.

    Parameters
    ----------
    result : SimulationResult
    eta : float, optional
        η of the envelope (default: the run's).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    s = result.system
    V = result.V
    k = _stride(len(result.t))
    fig, ax = subplots(figsize=(6.4, 3.2))
    ax.semilogy(result.t[::k], V[::k], label="$V(t)$")
    if eta is None and result.strategy == "continuous":
        ax.semilogy(result.t[::k], V[0] * np.exp(-s.beta * result.t[::k]), "k--", label=r"$V(0)e^{-\beta t}$")
    else:
        eta = result.params["eta"] if eta is None else eta
        from .bounds import V_envelope

        ax.semilogy(result.t[::k], V_envelope(s, V[0], eta, result.t[::k]), "k--", label="eq:Voft envelope")
        ax.axhline(s.N * eta / s.beta, color="0.5", linestyle=":", label=r"$N\eta/\beta$")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("V")
    ax.legend(loc="upper right")
    ax.set_title(title or f"Lyapunov function ({result.strategy}), β = {s.beta:.4g}")
    fig.tight_layout()
    return fig


def plot_tradeoff(results, title: str | None = None, *, fig=None):
    """Total broadcasts against final disagreement ``max_ij ‖x_i − x_j‖`` at the horizon, one point per run.

    Parameters
    ----------
    results : dict name -> SimulationResult, or sequence of SimulationResult
        A ``continuous`` run (no broadcasts: ideal continuous communication) is drawn
        as a horizontal line at its disagreement.
    title : str, optional
    fig : matplotlib.figure.Figure, optional
        Draw onto this figure (cleared) instead of a new pyplot figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    items = list(results.items() if isinstance(results, dict) else [(r.strategy, r) for r in results])
    fig, ax = subplots(figsize=(6.4, 3.6), fig=fig)
    totals = [int(r.broadcast_counts.sum()) for _, r in items if r.strategy != "continuous"]
    for k, (name, r) in enumerate(items):
        dis = float(r.disagreement[-1])
        if r.strategy == "continuous":
            ax.axhline(dis, color="0.4", linestyle="--", linewidth=1)
            ax.annotate(f"{name} (ideal)", (1, dis), xycoords=("axes fraction", "data"), ha="right", va="bottom")
            continue
        total = int(r.broadcast_counts.sum())
        ax.loglog([total], [dis], "o", color=f"C{k % 6}")
        # the rightmost point is labelled on its left, so the label stays inside the axes
        right = total == max(totals) and total > min(totals)
        ax.annotate(name, (total, dis), textcoords="offset points", xytext=(-5 if right else 5, 4),
                    ha="right" if right else "left")
    if totals:  # a margin of a factor 2 in log scale around the points keeps labels off the frame
        ax.set_xlim(min(totals) / 2, max(totals) * 2)
    ax.margins(y=0.12)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("broadcasts, all agents (initial exchange included)")
    ax.set_ylabel("final disagreement")
    ax.set_title(title or "Communication against disagreement")
    fig.tight_layout()
    return fig


def plot_storage_trace(cert, result, title: str | None = None, *, fig=None):
    """A certificate's storage along a simulated run against its certified envelope (log scale).

    ``V(ξ_μ)`` (with delays ``V_{m_μ}(ξ_μ)``, the storage of the mode the run is in) at
    ``t_{μ−1}``, the envelope ``λ^{μ−1} V(ξ_1) + (1 − λ^{μ−1}) V_∞`` and V_∞
    (:meth:`petlab.certificates.Certificate.storage_trace`).

    Parameters
    ----------
    cert : Certificate
        A certified certificate (:func:`petlab.certify`).
    result : SimulationResult
        A run of the certified rule with ``record="full"`` and ``record_models=True``.
    title : str, optional
        Default: the rule, σ and η.
    fig : matplotlib.figure.Figure, optional
        Draw onto this figure (cleared).

    Returns
    -------
    matplotlib.figure.Figure
    """
    mu, V, env = cert.storage_trace(result)
    t = (mu - 1) * cert.sampling_period
    fig, ax = subplots(figsize=(6.4, 3.4), fig=fig)
    ax.semilogy(t, V, lw=1, label="V(ξ_μ) of the run" + (", mode-dependent storage" if cert.modes > 1 else ""))
    ax.semilogy(t, env, "--", lw=1.2, label="certified envelope")
    ax.axhline(cert.V_inf, color="grey", ls=":", lw=1, label="V_∞")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("V")
    ax.set_title(title or f"{cert.strategy}, σ = {cert.sigma:.3g}, η = {cert.eta:g}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_certificate_tradeoff(tradeoff, fronts, system: str = "paper", *, measure: str = "final_disagreement",
                              rules=None, styles=None, fig=None):
    """The certified trade-off on the axes of the empirical fronts (notebook 13): what a guarantee costs.

    Left: each rule's certified curve, the fewest broadcasts (median over seeds, 10-90 % bars) of a
    certified (σ, η) against the target D on the ultimate ``max_ij ‖x_i − x_j‖`` it certifies
    (filled markers), with the same runs' simulated disagreement at the horizon (open markers),
    over the empirical Pareto fronts of ``data/comparison/`` (thin pale lines, the
    ``measure`` of :func:`petlab.products.compare.plot_fronts`).  Right: broadcasts against the target.

    Parameters
    ----------
    tradeoff : DataFrame
        ``data/certificates/tradeoff.csv`` (:func:`petlab.products.certificate_tables.tradeoff_tables`).
    fronts : DataFrame
        ``data/comparison/fronts.csv``.
    system : str
        The comparison's system the certified runs share (``paper``).
    measure : {"final_disagreement", "mean_disagreement"}
        The empirical fronts' measure (the certified runs' simulated value of the same measure is
        drawn with open markers).
    rules : sequence of str, optional
        The certified rules to draw (default: all in ``tradeoff``).
    styles : dict, optional
        rule → (colour, marker, line style) of the fronts (notebook 13 passes
        ``petlab.products.compare.RULE_STYLE``); default: matplotlib's colour cycle.
    fig : matplotlib.figure.Figure, optional
        Draw onto this figure (cleared).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if measure not in ("final_disagreement", "mean_disagreement"):
        raise PetlabValueError(f"measure must be 'final_disagreement' or 'mean_disagreement'; got {measure!r}")
    fig, (ax, ax2) = subplots(1, 2, figsize=(10.4, 4.0), fig=fig)
    f = fronts[(fronts["system"] == system) & (fronts["measure"] == measure)]
    for k, (rule, g) in enumerate(f.groupby("rule", sort=True)):
        g = g.sort_values("order")
        color, marker, _ = (styles or {}).get(rule, (f"C{k % 10}", ".", ":"))
        ax.plot(g["broadcasts_median"], g["quality_median"], color=color, marker=marker, ms=2.5, lw=0.7, alpha=0.45,
                label=f"{rule} (empirical)")
    sim_col = {"final_disagreement": "final", "mean_disagreement": "mean"}[measure]
    cert_style = {"relative": ("#2ca02c", "^"), "theorem2": ("#ff7f0e", "s"), "theorem3-state": ("#d62728", "o")}
    for rule in (sorted(tradeoff["rule"].unique()) if rules is None else rules):
        g = tradeoff[tradeoff["rule"] == rule].sort_values("target")
        if g.empty:
            continue
        color, marker = cert_style.get(rule, ("black", "D"))
        x = g["broadcasts_median"].to_numpy(dtype=float)
        xerr = [x - g["broadcasts_q10"].to_numpy(dtype=float), g["broadcasts_q90"].to_numpy(dtype=float) - x]
        ax.errorbar(x, g["ultimate_disagreement"], xerr=xerr, color=color, marker=marker, ms=6, lw=2.0, capsize=2,
                    label=f"{rule} certified (bound)")
        ax.plot(x, g[f"{sim_col}_median"], color=color, marker=marker, mfc="white", ms=6, lw=0.9, ls="--",
                label=f"{rule} certified (simulated)")
        ax2.errorbar(g["target"], x, yerr=xerr, color=color, marker=marker, ms=5, lw=1.5, capsize=2, label=rule)
    for a in (ax, ax2):
        a.set_xscale("log")
        a.set_yscale("log")
    ax.set_xlabel("total broadcasts (median over seeds)")
    ax.set_ylabel({"mean_disagreement": "time-averaged disagreement", "final_disagreement": "disagreement"}[measure]
                  + " / certified ultimate bound")
    ax.set_title(f"{system}: certified against empirical fronts")
    ax.legend(fontsize=6, ncol=2, loc="upper right")
    ax2.set_xlabel("target: certified ultimate max |x_i - x_j|")
    ax2.set_ylabel("fewest broadcasts of a certified (σ, η)")
    ax2.set_title("what a guarantee costs")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return fig


# -- Figures 1-4: from real runs with recorded models ------------------------------------------------
def _need_models(result):
    if result.y_self is None or result.y_neighbors is None:
        raise PetlabValueError("this figure needs the models: simulate(..., record_models=True)")


def _window(result, t0: float, t1: float, substeps: int):
    td, xd = result.dense(substeps)
    sel = (td >= t0 - 1e-12) & (td <= t1 + 1e-12)
    return td[sel], xd[sel]


def _link(result, sender: int, receiver: int) -> int:
    """Row of ``y_neighbors`` holding the model of ``sender`` as seen by ``receiver`` (0-based)."""
    snd, rcv = result.neighbor_links
    k = np.flatnonzero((snd == sender) & (rcv == receiver))
    if len(k) != 1:
        raise PetlabValueError(f"agents {sender + 1} and {receiver + 1} are not neighbours")
    return int(k[0])


def plot_sampling_events(result, agent: int, first_event: int = 1, n_events: int = 2, component: int = 0,
                         substeps: int = 20):
    """Sampling instants against event instants (Fig. 1, fig:tutki), from a run with ``record_models``.

    Draws the exact ``x_i(t)`` (``result.dense``), the model ``y_i(t_μ)`` (eq:models: ``y_i ← Gy_i``
    between events, reset to ``x_i(t_{k_i})`` at an event), every sampling instant t_μ and the
    event instants ``t_{k_i}`` of agent ``agent`` (1-based) from its ``first_event``-th event
    (0 = the initial exchange) over ``n_events`` inter-event intervals.

    Parameters
    ----------
    result : SimulationResult
        A run with ``record_models=True``.
    agent : int
        Agent number, 1-based.
    first_event : int, optional
        First event shown (0 = the initial exchange).
    n_events : int, optional
        Number of inter-event intervals shown.
    component : int, optional
        State component drawn (0-based).
    substeps : int, optional
        Points per sampling period of the exact ``x_i(t)``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    _need_models(result)
    i = as_int("agent", agent, low=1, high=result.x.shape[1]) - 1
    ev = result.event_steps(i + 1)
    first_event = as_int("first_event", first_event, low=0, high=max(0, len(ev) - 1 - n_events))
    mu0, mu1 = int(ev[first_event]), int(ev[first_event + n_events])
    h = result.h
    a, b = max(mu0 - 2, 0), min(mu1 + 2, result.steps)
    td, xd = _window(result, a * h, b * h, substeps)
    mus = np.arange(a, b + 1)
    fig, ax = subplots(figsize=(6.4, 3.4))
    ax.plot(td, xd[:, i, component], color="C0", label=f"$x_{{{i + 1}}}(t)$")
    ax.plot(result.t[mus], result.y_self[mus, i, component], "s", color="C1", markersize=4,
            label=f"$y_{{{i + 1}}}(t_\\mu)$")
    ax.plot(result.t[mus], result.x[mus, i, component], ".", color="C0", markersize=5, label=r"samples $x_i(t_\mu)$")
    ymin = ax.get_ylim()[0]
    for m in mus:
        ax.axvline(result.t[m], color="0.8", linewidth=0.6, zorder=0)
    in_win = ev[(ev >= a) & (ev <= b)]
    for k, m in enumerate(in_win):
        ax.axvline(result.t[m], color="C3", linestyle="--", linewidth=1.1)
        ax.annotate(f"$t_{{k_{{{i + 1}}}{'+' + str(k) if k else ''}}}$", (result.t[m], ymin),
                    textcoords="offset points", xytext=(3, 3), color="C3")
    gaps = np.diff(in_win).tolist()
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"component {component + 1}")
    ax.set_title(f"Agent {i + 1}: samples every h = {h:g} s; events {gaps} samples apart")
    ax.legend(loc="best")
    fig.tight_layout()
    return fig


def plot_discretisation_errors(result, agent: int, neighbour: int, step: int, component: int = 0,
                               substeps: int = 40):
    """``x̆_i(t_μ⁻) = x_i(t_{μ−1}) − x_i(t_μ)`` and ``y̆_j(t_μ⁻) = y_j(t_{μ−1}) − y_j(t_μ⁻)`` (Fig. 2, eq:DExiyj).

    Left: the exact ``x_i(t)`` on ``[t_{μ−2}, t_{μ+1}]``; right: agent ``neighbour``'s model as
    seen by ``agent``, drawn between samples as the hypothetical continuous model eq:ContModel
    ``y_j(t) = e^{A(t−t_{μ−1})} y_j(t_{μ−1})``.  Both errors are the differences of two
    samples, so the agent computes them locally at ``t_μ`` (the arrows).

    Parameters
    ----------
    result : SimulationResult
        A run with ``record_models=True``.
    agent, neighbour : int
        Agent numbers i and j, 1-based; j must be a neighbour of i.
    step : int
        Sampling step μ shown.
    component : int, optional
        State component drawn (0-based).
    substeps : int, optional
        Points per sampling period of the exact curves.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import scipy.linalg as sla

    _need_models(result)
    N = result.x.shape[1]
    i = as_int("agent", agent, low=1, high=N) - 1
    j = as_int("neighbour", neighbour, low=1, high=N) - 1
    mu = as_int("step", step, low=2, high=result.steps - 1)
    k = _link(result, j, i)
    h, A = result.h, result.system.A
    td, xd = _window(result, (mu - 2) * h, (mu + 1) * h, substeps)
    fig, (ax1, ax2) = subplots(1, 2, figsize=(6.8, 3.2))
    ax1.plot(td, xd[:, i, component], color="C0", label=f"$x_{{{i + 1}}}(t)$")
    for m in (mu - 2, mu - 1, mu, mu + 1):
        ax1.plot(result.t[m], result.x[m, i, component], "o", color="C0", markersize=4)
        for ax in (ax1, ax2):
            ax.axvline(result.t[m], color="0.8", linewidth=0.6, zorder=0)
    xa, xb = result.x[mu - 1, i, component], result.x[mu, i, component]
    ax1.annotate("", (result.t[mu], xa), (result.t[mu], xb), arrowprops={"arrowstyle": "<->", "color": "C3"})
    ax1.hlines(xa, result.t[mu - 1], result.t[mu], colors="C3", linestyles=":")
    ax1.annotate(r"$\breve{x}_i(t_\mu^-)$", (result.t[mu], (xa + xb) / 2), textcoords="offset points",
                 xytext=(4, 0), color="C3")
    ax1.set_title(f"agent {i + 1}: own state")
    # neighbour model: continuous between samples (eq:ContModel), jumps only at updates
    for m in (mu - 2, mu - 1, mu):
        taus = np.linspace(0, h, substeps + 1)
        y0 = result.y_neighbors[m, k]
        ys = np.array([sla.expm(A * tau) @ y0 for tau in taus])
        ax2.plot(result.t[m] + taus, ys[:, component], color="C1", label="$y_j(t)$ (eq:ContModel)" if m == mu - 2 else None)
        ax2.plot(result.t[m], y0[component], "s", color="C1", markersize=4)
    ya = result.y_neighbors[mu - 1, k, component]
    yb = (sla.expm(A * h) @ result.y_neighbors[mu - 1, k])[component]  # y_j(t_μ⁻) = G y_j(t_{μ−1})
    ax2.annotate("", (result.t[mu], ya), (result.t[mu], yb), arrowprops={"arrowstyle": "<->", "color": "C3"})
    ax2.hlines(ya, result.t[mu - 1], result.t[mu], colors="C3", linestyles=":")
    ax2.annotate(r"$\breve{y}_j(t_\mu^-)$", (result.t[mu], (ya + yb) / 2), textcoords="offset points",
                 xytext=(4, 0), color="C3")
    ax2.set_title(f"model of agent {j + 1} held by agent {i + 1}")
    ticks = [result.t[m] for m in (mu - 2, mu - 1, mu, mu + 1)]
    for ax in (ax1, ax2):
        ax.set_xticks(ticks, [r"$t_{\mu-2}$", r"$t_{\mu-1}$", r"$t_\mu$", r"$t_{\mu+1}$"])
        ax.legend(loc="best")
    ax1.set_ylabel(f"component {component + 1}")
    fig.suptitle(f"Discretisation errors from two samples (eq:DExiyj), μ = {mu}, h = {h:g} s")
    fig.tight_layout()
    return fig


def plot_delayed_models(result, agent: int, event: int, neighbours=None, component: int = 0,
                        before: int = 3, after: int = 4, substeps: int = 20):
    """State, models and errors around one broadcast with delays (Figs. 3 and 4; eq:yii, eq:yij, eq:eii, eq:eij).

    Top: exact ``x_i(t)``, ``y_ii(t_μ)`` (the agent's own model, reset at ``t_{k_i}``) and
    ``y_ij(t_μ)`` for each neighbour j (agent i's model as seen by j, updated with
    ``G^{p_ij} x_i(t_{k_i})`` at ``t_{k_i} + h p_ij``, eq:yij_prop).  Bottom: ``e_ii = y_ii − x_i``
    and ``e_ij = y_ij − x_i``; ``e_ij`` coincides with ``e_ii`` from the arrival on.

    Parameters
    ----------
    result : SimulationResult
        A run with ``record_models=True``.
    agent : int
        Agent number i, 1-based.
    event : int
        Index of the broadcast among agent ``agent``'s events (0 = initial exchange).
    neighbours : sequence of int (1-based), optional
        Default: every neighbour of ``agent``.
    component : int, optional
        State component drawn (0-based).
    before, after : int, optional
        Sampling periods shown before the broadcast and after the last arrival.
    substeps : int, optional
        Points per sampling period of the exact ``x_i(t)``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    _need_models(result)
    N = result.x.shape[1]
    i = as_int("agent", agent, low=1, high=N) - 1
    ev = result.event_steps(i + 1)
    event = as_int("event", event, low=1, high=len(ev) - 1)
    mu_k = int(ev[event])
    nbrs = result.system.graph.neighbors(i + 1) if neighbours is None else [int(j) for j in neighbours]
    m = result.messages
    arrivals = {}
    for j in nbrs:
        sel = (m["sender"] == i + 1) & (m["receiver"] == j) & (m["event_step"] == mu_k)
        arrivals[j] = int(m["arrival_step"][sel][0])
    h = result.h
    a = max(mu_k - before, 0)
    b = min(max(arrivals.values()) + after, result.steps)
    if event + 1 < len(ev):
        b = min(b, int(ev[event + 1]) - 1)  # stop before the next event of agent i
    td, xd = _window(result, a * h, b * h, substeps)
    mus = np.arange(a, b + 1)
    t = result.t[mus]
    fig, (ax1, ax2) = subplots(2, 1, sharex=True, figsize=(6.4, 4.8))
    ax1.plot(td, xd[:, i, component], color="C0", label=f"$x_{{{i + 1}}}(t)$")
    ax1.plot(t, result.y_self[mus, i, component], "s", color="k", markersize=5, mfc="none",
             label=f"$y_{{{i + 1}{i + 1}}}$")
    ax2.plot(t, result.y_self[mus, i, component] - result.x[mus, i, component], "s-", color="k", markersize=4,
             mfc="none", label=f"$e_{{{i + 1}{i + 1}}}$")
    markers = "o^vD"
    for c, j in enumerate(nbrs):
        k = _link(result, i, j - 1)
        col = f"C{(c + 1) % 6}"
        ax1.plot(t, result.y_neighbors[mus, k, component], markers[c % 4], color=col, markersize=3.5,
                 label=f"$y_{{{i + 1}{j}}}$")
        ax2.plot(t, result.y_neighbors[mus, k, component] - result.x[mus, i, component], markers[c % 4] + "-",
                 color=col, markersize=3, linewidth=0.8, label=f"$e_{{{i + 1}{j}}}$")
        for ax in (ax1, ax2):
            ax.axvline(result.t[arrivals[j]], color=col, linestyle=":", linewidth=1.2)
        p = arrivals[j] - mu_k
        ax2.annotate(f"$p_{{{i + 1}{j}}}$ = {p}", (result.t[arrivals[j]], 0.93 - 0.11 * c),
                     xycoords=("data", "axes fraction"), textcoords="offset points", xytext=(3, 0), color=col)
    for ax in (ax1, ax2):
        ax.axvline(result.t[mu_k], color="C3", linestyle="--", linewidth=1.1)
    ax1.annotate(f"$t_{{k_{{{i + 1}}}}}$", (result.t[mu_k], ax1.get_ylim()[1]), textcoords="offset points",
                 xytext=(3, -12), color="C3")
    ax1.set_ylabel(f"component {component + 1}")
    ax2.set_ylabel("errors")
    ax2.set_xlabel("t (s)")
    ax1.legend(loc="best", ncol=2)
    ax2.legend(loc="best", ncol=2)
    ax1.set_title(f"Agent {i + 1} broadcasts at t = {result.t[mu_k]:.3g} s; delays "
                  f"{[arrivals[j] - mu_k for j in nbrs]} × h, h = {h:g} s")
    fig.tight_layout()
    return fig


# -- the figures of the paper, all drawn in one place ------------------------------------------------
#: Runs behind Figures 1-4.  The paper draws them as sketches; here they come from the paper's
#: agents (A, B, P, x(0)) with a coarser sampling period, so that a few samples are visible
#: between events (ASSUMPTION: h, delays, strategy and window are choices of petlab, not the paper's).
EXPLANATORY_SETTINGS = {
    "fig1_fig2": {"sampling_period": 0.02, "horizon": 3.0, "strategy": "theorem2", "delays": None,
                  "agent": 4, "first_event": 1, "neighbour": 3, "step": 40},
    "fig3": {"sampling_period": 0.02, "horizon": 3.0, "strategy": "theorem3-state",
             "delays": [0.04, 0.06, 0.08], "mode": "same", "agent": 2, "event": 2},
    "fig4": {"sampling_period": 0.02, "horizon": 3.0, "strategy": "theorem3-state",
             "delays": [0.02, 0.04, 0.06, 0.08], "mode": "per-neighbour", "edges": [[1, 2], [1, 3], [1, 4]],
             "agent": 1},
}


def explanatory_runs(seed: int = 0) -> dict:
    """The three simulations behind Figures 1-4 (see :data:`EXPLANATORY_SETTINGS`), with models recorded.

    The keys are ``"fig1_fig2"``, ``"fig3"`` and ``"fig4"``.  Fig. 4 uses the
    paper's agents on a star (agent 1 with neighbours 2, 3, 4, like the three neighbours of
    the paper's sketch) with a delay drawn per neighbour (``RandomDelay(mode="per-neighbour")``).

    Parameters
    ----------
    seed : int, optional
        Seed of the delay draws.

    Returns
    -------
    dict of str to SimulationResult
    """
    from .config import load_paper_example, run_config

    cfg = load_paper_example()
    out = {}
    for key, s in EXPLANATORY_SETTINGS.items():
        ch = {"sampling_period": s["sampling_period"], "horizon": s["horizon"], "strategy": s["strategy"],
              "seed": seed}
        if s["delays"] is None:
            ch.update(delay_set=None, delay_bound=0.0)
        else:
            ch.update(delay_set=s["delays"], delay_bound=max(s["delays"]), delay_mode=s["mode"])
        if "edges" in s:
            ch["edges"] = s["edges"]
        out[key] = run_config(cfg.replace(**ch), record_models=True)
    return out


def _fig4_event(result, agent: int) -> int:
    """First broadcast (after the initial exchange) whose delays to the neighbours all differ."""
    m = result.messages
    ev = result.event_steps(agent)
    for k in range(1, len(ev) - 1):
        d = m["delay_steps"][(m["sender"] == agent) & (m["event_step"] == ev[k])]
        if len(set(d.tolist())) == len(d):
            return k
    return 1


#: Which of :func:`explanatory_runs` each of Figures 1-4 is drawn from.
EXPLANATORY_RUN_OF = {
    "fig1_sampling_events": "fig1_fig2",
    "fig2_discretisation_errors": "fig1_fig2",
    "fig3_delayed_models": "fig3",
    "fig4_per_neighbour_delays": "fig4",
}


def figure_sources(runs: dict | None = None, example_result=None) -> dict:
    """``{figure stem: SimulationResult}`` for the figures whose runs are given.

    Parameters
    ----------
    runs : dict, optional
        The runs of :func:`explanatory_runs`.
    example_result : SimulationResult, optional
        The run of the paper's example.

    Returns
    -------
    dict of str to SimulationResult
    """
    out = {}
    if runs is not None:
        out.update({stem: runs[key] for stem, key in EXPLANATORY_RUN_OF.items()})
    if example_result is not None:
        out.update({stem: example_result for stem in EXAMPLE_FIGURES})
    return out


def explanatory_figures(runs: dict | None = None) -> dict:
    """Figures 1-4 as ``{file stem: Figure}`` (from :func:`explanatory_runs` unless given).

    Parameters
    ----------
    runs : dict, optional
        The runs of :func:`explanatory_runs`.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
    """
    runs = explanatory_runs() if runs is None else runs
    s12, s3, s4 = (EXPLANATORY_SETTINGS[k] for k in ("fig1_fig2", "fig3", "fig4"))
    r12 = runs["fig1_fig2"]
    return {
        "fig1_sampling_events": plot_sampling_events(r12, s12["agent"], first_event=s12["first_event"]),
        "fig2_discretisation_errors": plot_discretisation_errors(r12, s12["agent"], s12["neighbour"], s12["step"]),
        "fig3_delayed_models": plot_delayed_models(runs["fig3"], s3["agent"], s3["event"]),
        "fig4_per_neighbour_delays": plot_delayed_models(runs["fig4"], s4["agent"], _fig4_event(runs["fig4"], s4["agent"])),
    }


def example_figures(result=None, zoom: float = 3.0) -> dict:
    """Figures 5-7 of the paper's example as ``{file stem: Figure}``.

    From ``run_config(load_paper_example())`` unless a result is given.

    Parameters
    ----------
    result : SimulationResult, optional
        The run of the paper's example.
    zoom : float, optional
        The time window of Fig. 7 (the paper shows the first 3 s).

    Returns
    -------
    dict of str to matplotlib.figure.Figure
    """
    if result is None:
        from .config import load_paper_example, run_config

        result = run_config(load_paper_example())
    return {
        "fig5_states": plot_states(result, title="States of four second-order agents converging to a single trajectory"),
        "fig6_broadcasts": plot_broadcasts(result),
        "fig7_broadcasts_zoom": plot_broadcasts(result, t_max=zoom),
    }


def paper_figures(which=PAPER_FIGURES, example_result=None, runs=None) -> dict:
    """Draw the paper's Figures 1-7, as ``{file stem: Figure}``.

    Parameters
    ----------
    which : sequence of str, optional
        File stems to draw (default all of :data:`PAPER_FIGURES`).
    example_result : SimulationResult, optional
        The run of the paper's example.
    runs : dict, optional
        The runs of :func:`explanatory_runs`.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
    """
    unknown = sorted(set(which) - set(PAPER_FIGURES))
    if unknown:
        raise PetlabValueError(f"unknown figure(s) {unknown}; known: {list(PAPER_FIGURES)}")
    out = {}
    if set(which) & set(EXPLANATORY_FIGURES):
        out.update(explanatory_figures(runs))
    if set(which) & set(EXAMPLE_FIGURES):
        out.update(example_figures(example_result))
    for k in list(out):
        if k not in which:
            import matplotlib.pyplot as plt

            plt.close(out.pop(k))
    return {k: out[k] for k in PAPER_FIGURES if k in out}


def _run_record(result) -> dict:
    p = dict(result.params)
    return {"strategy": result.strategy, "params": p, "x0": result.x[0].tolist(),
            "edges": result.system.graph.edge_list(), "summary": result.summary()}


def write_figure_meta(entries: dict, folder: Path | str) -> Path:
    """Merge ``{figure stem: run record}`` into ``folder/meta.json`` and write it atomically.

    The file holds the resolved parameters and seed of the run behind every figure (its computed
    numbers rounded as :mod:`petlab.precision` says), petlab's version and the numerical packages' versions (``petlab.io.provenance``).  The
    git commit is left out on purpose: a committed file cannot hold the hash of its own
    commit, so it would be stale in every checkout and change at every commit.

    Parameters
    ----------
    entries : dict
        ``{figure stem: run record}``.
    folder : path
        Folder of ``meta.json``.

    Returns
    -------
    pathlib.Path
        The written ``meta.json``.
    """
    from .io import json_default, provenance
    from .precision import rounded_tree

    path = Path(folder) / "meta.json"
    meta = json.loads(path.read_text()) if path.is_file() else {}
    prov = provenance()
    meta["petlab_version"] = prov["petlab_version"]
    meta["package_versions"] = prov["packages"]
    figs = meta.setdefault("figures", {})
    figs.update(rounded_tree(json.loads(json.dumps(entries, default=json_default))))  # results to 6 digits
    meta["figures"] = dict(sorted(figs.items()))
    text = json.dumps(meta, indent=2, sort_keys=True, default=json_default, allow_nan=True) + "\n"
    write_bytes_atomic(path, text.encode())
    return path


def save_paper_figures(figures: dict, runs: dict, folder: Path | str) -> list[Path]:
    """Save ``{stem: Figure}`` with :func:`save_figure` and record each figure's run in ``meta.json``.

    ``runs`` maps each stem to the SimulationResult it was drawn from.

    Parameters
    ----------
    figures : dict of str to matplotlib.figure.Figure
    runs : dict of str to SimulationResult
        The run each figure was drawn from.
    folder : path
        Destination folder.

    Returns
    -------
    list of pathlib.Path
        The written files.
    """
    paths = []
    for stem, fig in figures.items():
        paths += save_figure(fig, stem, folder)
    write_figure_meta({stem: {**_run_record(runs[stem]), "files": [f"{stem}.{f}" for f in FIGURE_FORMATS]}
                       for stem in figures}, folder)
    return paths
