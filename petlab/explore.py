"""The interactive explorer: ``petlab.explore(cfg)`` returns a widget with controls and one live picture.

The controls are the run's parameters (η, σ and b of eq:CondDelay / eq:deltadel, the sampling period h,
the delay bound d, the triggering rule, the horizon and the seed), their ranges taken from the
configuration's own values.  A change re-simulates the run (:func:`petlab.run_config`) and redraws one
picture: the states (Fig. 5), the broadcast instants (Fig. 6) and the count/disagreement trade-off
against the ``periodic`` and ``continuous`` baselines at the same h and d.

Redraws update the existing artists (``set_data``, ``set_segments``, ``set_text``) of one Figure on its
own Agg canvas, which is encoded once to PNG and put into an ``ipywidgets.Image``: no figure is built
after the first.  Redraws run in one worker thread, one at a time; changes made during a redraw are
drawn once after it, with the latest values (the latest control state wins).  The run is recorded
decimated to the points drawn (``record="states"``), and a redraw that only brings a certificate
reuses the last run.

Is what the explorer shows guaranteed?  For the current rule, σ, η, b, h and delays the explorer asks
``petlab._certifier`` (the certificate method of :func:`petlab.certify` behind one adapter) for the
certificate's status, the certified ultimate bound on ``max_ij ‖x_i − x_j‖`` (a band around the agents'
mean on the states' panel, a line on the trade-off panel) and σ_max; solves run in a worker process,
one at a time, the latest request first, and the picture says "certifying…" until the answer comes;
a redraw never waits for a solve.  Moving η rescales a certified bound without a solve when the rule's
constants are proportional to η.  A target on the ultimate disagreement gives the certified (σ, η)
with the fewest broadcasts (the trade-off of ``make certify``), and a button moves the controls there.

``petlab.explore`` runs in JupyterLab, in Voilà (``make app``) and anywhere ipywidgets render; it needs
``ipywidgets`` (the ``notebooks`` extra).
"""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np

from ._certifier import RELATIVE_MODELS

#: The rules the explorer also offers with a dead time of the configuration's longest delay, when it has delays:
#: the paper's Theorem 3 setting, which the certificate method covers with delays (issue 29).
DEAD_TIME_RULES = ("theorem3-state", "theorem2")
from ._validate import PetlabError, PetlabTypeError, PetlabValueError

__all__ = ["explore", "Explorer", "CONTROLS"]

#: The controls, in the order shown, and the Config field each sets (d sets the delays and their bound).
CONTROLS = {"eta": "eta", "sigma": "sigma", "b": "b", "h": "sampling_period", "d": "delay_bound",
            "strategy": "strategy", "horizon": "horizon", "seed": "seed"}
_MAX_POINTS = 1500  # per state line: the picture is ~450 px wide
_CERTIFIED = "#2e8b57"  # the certified bound's colour (band, line, verdict)


def explore(config_or_system=None, *, x0=None, sampling_period=None, eta=None, dpi: int = 80, certify: bool = True,
            certificates="auto", **values):
    """The explorer widget for a configuration or a system (default: the paper's example).

    Parameters
    ----------
    config_or_system : Config, str, os.PathLike or MultiAgentSystem, optional
        A :class:`petlab.Config`, a TOML file (``"paper"``: the paper's example), or a
        :class:`petlab.MultiAgentSystem` (then ``x0``, ``sampling_period`` and ``eta`` are needed; it starts
        without delays, with the ``theorem2`` rule unless ``strategy`` is given).
    x0 : (N, n) array_like, optional
        Initial states (for a system).
    sampling_period, eta : float, optional
        h and η (for a system; for a configuration they override its values).
    dpi : int, optional
        Resolution of the picture (80: about 880 × 420 pixels).
    certify : bool, optional
        Show the certificate of each setting (:func:`petlab.certify`, computed in a worker process) and the
        design from a target; False: the runs only.
    certificates : path, "auto" or None, optional
        A folder of ``make certify``'s tables (``data/certificates``) whose rows for the paper's example
        are known without a solve; ``"auto"``: that folder of the petlab checkout around the current
        folder, if there is one.
    **values
        Initial values of the controls (:data:`petlab.explore.CONTROLS`: ``eta``, ``sigma``, ``b``, ``h``, ``d``,
        ``strategy``, ``horizon``, ``seed``).

    Returns
    -------
    Explorer
        An ``ipywidgets.VBox``: display it (a notebook shows it as a cell's last value).

    Examples
    --------
    >>> import petlab
    >>> ex = petlab.explore(horizon=2.0)        # doctest: +SKIP
    >>> ex.controls["eta"].value = 5.0           # doctest: +SKIP
    """
    cfg = _as_config(config_or_system, x0=x0, sampling_period=sampling_period, eta=eta)
    if cfg.delay_bound == 0 and "strategy" not in values and cfg.source == "explore(system)":
        values["strategy"] = "theorem2"  # a system comes without delays: Theorem 2's rule is the paper's for them
    return Explorer(cfg, dpi=dpi, certify=certify, certificates=certificates, **values)


def _as_config(obj, *, x0=None, sampling_period=None, eta=None):
    from .config import Config, config_from_dict, load_config, load_paper_example
    from .consensus import MultiAgentSystem

    if obj is None or (isinstance(obj, str) and obj == "paper"):
        cfg = load_paper_example()
    elif isinstance(obj, (str, os.PathLike)):
        cfg = load_config(obj)
    elif isinstance(obj, Config):
        cfg = obj
    elif isinstance(obj, MultiAgentSystem):
        missing = [k for k, v in (("x0", x0), ("sampling_period", sampling_period), ("eta", eta)) if v is None]
        if missing:
            raise PetlabValueError(f"explore(system) needs {', '.join(missing)}: a system has no initial states, "
                                   "sampling period or η of its own")
        g = obj.graph
        raw = {"system": {"A": obj.dynamics.A.tolist(), "B": obj.dynamics.B.tolist()},
               "graph": {"agents": g.N, "edges": g.edge_list()},
               "design": {"P": obj.P.tolist(), "alpha": float(obj.alpha), "c": float(obj.c)},
               "trigger": {"sampling_period": sampling_period, "eta": eta},
               "initial": {"x0": np.asarray(x0, dtype=float).tolist()}}
        adj = g.adjacency
        weights = [float(adj[i - 1, j - 1]) for i, j in g.edge_list()]
        if any(wt != 1.0 for wt in weights):
            raw["graph"]["weights"] = weights
        return config_from_dict(raw, source="explore(system)")
    else:
        raise PetlabTypeError("config_or_system must be a petlab.Config, a TOML file path, 'paper' or a "
                              f"petlab.MultiAgentSystem; got {type(obj).__name__}")
    changes = {k: v for k, v in (("x0", x0), ("sampling_period", sampling_period), ("eta", eta)) if v is not None}
    return cfg.replace(**changes) if changes else cfg


def _grid_step(*values: float) -> float:
    """A slider step on whose grid every value lies (a slider snaps its value to min + k·step)."""
    step = 10.0 ** (np.floor(np.log10(max(abs(v) for v in values))) - 1)
    for _ in range(8):
        if all(abs(v / step - round(v / step)) < 1e-9 for v in values):
            return float(f"{step:.1g}")
        step /= 10
    return float(f"{step:.1g}")


def _options(values, current):
    """Sorted distinct options containing ``current`` (rounded so that 0.1 * 3 shows as 0.3)."""
    return sorted({float(f"{v:.6g}") for v in values} | {current})


def _nice_limits(lo: float, hi: float) -> tuple[float, float]:
    """``[lo, hi]`` widened to multiples of a round step (so that nearby runs share limits, ticks and background)."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return -1.0, 1.0
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        lo, hi = lo - 0.5, hi + 0.5
    step = 10.0 ** np.floor(np.log10(hi - lo)) / 2
    return float(np.floor(lo / step - 0.2) * step), float(np.ceil(hi / step + 0.2) * step)


def _decades(lo: float, hi: float) -> tuple[float, float]:
    """The decades around ``[lo, hi]`` (> 0), with a factor 2 of room for the labels."""
    lo, hi = max(lo, 1e-300), max(hi, 1e-300)
    return float(10.0 ** np.floor(np.log10(lo / 2))), float(10.0 ** np.ceil(np.log10(hi * 2)))


class _Picture:
    """One Figure on its own Agg canvas, redrawn by blitting.

    The axes, ticks and labels are the background, rendered only when the (rounded) limits change;
    the data (lines, event marks, trade-off points) and the texts that change with each run are
    animated artists, updated in place and drawn over a copy of the background.
    """

    def __init__(self, N: int, n: int, dpi: int):
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Polygon

        from .plotting import _STYLE

        dims = min(n, 3)
        live = dict(animated=True)
        with matplotlib.rc_context(_STYLE):
            fig = Figure(figsize=(11, 1.5 * max(dims, 2) + 1.3), dpi=dpi)
            FigureCanvasAgg(fig)
            gs = fig.add_gridspec(max(dims, 2), 2, width_ratios=(1.1, 1), hspace=0.3, wspace=0.22)
            self.state_axes = [fig.add_subplot(gs[d, 0]) for d in range(dims)]
            right = gs[:, 1].subgridspec(2, 1, hspace=0.6)
            self.ax_events, self.ax_trade = fig.add_subplot(right[0]), fig.add_subplot(right[1])
            colors = [f"C{i % 6}" for i in range(N)]
            self.lines = [[ax.plot([], [], color=colors[i], lw=1.0, label=f"agent {i + 1}", **live)[0]
                           for i in range(N)] for ax in self.state_axes]
            for d, ax in enumerate(self.state_axes):
                ax.set_ylabel(f"$x_{{i,{d + 1}}}(t)$")
                if d < dims - 1:
                    ax.tick_params(labelbottom=False)
            if N <= 8:
                self.state_axes[0].legend(handles=[ln for ln in self.lines[0]], ncol=min(N, 4), loc="upper right",
                                          fontsize=7)
            self.state_axes[-1].set_xlabel("t (s)", labelpad=1)
            self.state_axes[0].set_title(f"States of the {N} agents", loc="left")
            self.events = LineCollection([], linewidths=0.8, **live)
            self.ax_events.add_collection(self.events)
            self.ax_events.set_yticks(range(1, N + 1) if N <= 12 else [1, N],
                                      [f"agent {i + 1}" for i in (range(N) if N <= 12 else (0, N - 1))])
            self.ax_events.set_ylim(N + 0.6, 0.4)
            self.ax_events.grid(axis="y", visible=False)
            self.ax_events.set_xlabel("t (s)", labelpad=1)
            self.ax_events.set_title("Broadcast instants (the initial exchange at t = 0 included)")
            self.colors = colors
            ax = self.ax_trade
            ax.set_xscale("log")
            ax.set_yscale("log")
            self.point_run, = ax.plot([], [], "o", color="C0", ms=7, zorder=3, **live)
            self.point_periodic, = ax.plot([], [], "s", color="0.35", ms=6, **live)
            self.line_continuous, = ax.plot([0, 1], [1, 1], color="0.4", ls="--", lw=1,
                                            transform=ax.get_yaxis_transform(), **live)
            # the certified ultimate bound: on the trade-off panel a line at D, on the states a band around the mean
            self.line_bound, = ax.plot([0, 1], [1, 1], color=_CERTIFIED, lw=1.6, transform=ax.get_yaxis_transform(),
                                       visible=False, **live)
            ax.set_xlabel("broadcasts, all agents", labelpad=1)
            ax.set_ylabel("final max‖x_i − x_j‖")
            ax.set_title("Communication against disagreement")
            self.bands = [Polygon(np.zeros((4, 2)), closed=True, facecolor=_CERTIFIED, alpha=0.16, lw=0,
                                  visible=False, zorder=0.5, **live) for _ in self.state_axes]
            for band, sax in zip(self.bands, self.state_axes):
                sax.add_patch(band)
            # one short text (Agg renders glyph by glyph: a few ms for a short line): the certificate's verdict
            self.verdict = self.state_axes[0].text(1.0, 1.03, "", transform=self.state_axes[0].transAxes, va="bottom",
                                                   ha="right", fontsize=8.5, fontweight="bold", **live)
            fig.subplots_adjust(left=0.07, right=0.98, top=0.92, bottom=0.12)
        self.fig, self.N = fig, N
        # texts are not animated (but the verdict): Agg renders a text glyph by glyph, so the texts that
        # change (the legend naming the rule, the ticks) are in the background, drawn when they change
        self.animated = [*self.bands, *[ln for lines in self.lines for ln in lines], self.events, self.line_continuous,
                         self.line_bound, self.point_periodic, self.point_run, self.verdict]
        self._limits, self._background = None, None
        self._verdicts, self._verdicts_of = {}, None
        self._last_bound = None

    def update(self, r, periodic, continuous, verdict: str = "", bound: float | None = None) -> None:
        """Put run ``r`` (recorded at most :data:`_MAX_POINTS` instants), the baselines and the certificate in place.

        ``bound`` is the certified ultimate bound D on ``max_ij ‖x_i − x_j‖`` (None: none).  The band is the
        mean ± (N − 1)/N · D in each coordinate: ``‖x_i − x̄‖ ≤ (1/N) Σ_j ‖x_i − x_j‖ ≤ (N − 1)/N · D``, so every
        agent ends in it.
        """
        t = r.t
        t_end = float(t[-1])
        limits = [(0.0, t_end), (-0.01 * t_end, t_end)]
        half = None if bound is None else (self.N - 1) / self.N * bound
        for d, lines in enumerate(self.lines):
            xs = r.x[:, :, d]
            for i, line in enumerate(lines):
                line.set_data(t, xs[:, i])
            limits.append(_nice_limits(float(np.min(xs)), float(np.max(xs))))
            band = self.bands[d]
            band.set_visible(half is not None)
            if half is not None:
                mean = xs.mean(axis=1)
                band.set_xy(np.concatenate([np.c_[t, mean + half], np.c_[t[::-1], mean[::-1] - half]]))
        segments, colors = [], []
        for i in range(self.N):
            ev = r.event_times(i + 1)
            segments += [((e, i + 1 - 0.38), (e, i + 1 + 0.38)) for e in ev]
            colors += [self.colors[i]] * len(ev)
        self.events.set_segments(segments)
        self.events.set_color(colors)
        total, dis = int(r.broadcast_counts.sum()), float(r.disagreement[-1])
        p_total, p_dis = int(periodic.broadcast_counts.sum()), float(periodic.disagreement[-1])
        c_dis = float(continuous.disagreement[-1])
        self.point_run.set_data([total], [dis])
        self.point_periodic.set_data([p_total], [p_dis])
        self.line_continuous.set_ydata([c_dis, c_dis])
        self.line_bound.set_visible(bound is not None)
        if bound is not None:
            self.line_bound.set_ydata([bound, bound])
        self.verdict.set_text(verdict)
        self.verdict.set_color(_CERTIFIED if bound is not None else "0.25")
        # the limits keep the last bound while a certificate is computed (no background render for "certifying…")
        self._last_bound = bound if bound is not None else self._last_bound
        positive = [y for y in (dis, p_dis, c_dis, self._last_bound) if y is not None and y > 0] or [1.0]
        limits += [_decades(max(min(total, p_total), 1), max(total, p_total, 1)), _decades(min(positive), max(positive))]
        limits += [r.strategy]
        if limits != self._limits:  # new ticks or a new rule (the legend): render the background again
            shown = self.line_bound.get_visible()
            self.line_bound.set_visible(True)  # the legend's copy of a handle copies its visibility
            self.ax_trade.legend([self.point_run, self.point_periodic, self.line_continuous, self.line_bound],
                                 [r.strategy, "periodic", "continuous (ideal)", "certified ultimate bound (if any)"],
                                 loc="upper right", fontsize=7, framealpha=0.85)
            self.line_bound.set_visible(shown)
            for ax, lim in zip(self.state_axes, limits[2:]):
                ax.set_xlim(*limits[0])
                ax.set_ylim(*lim)
            self.ax_events.set_xlim(*limits[1])
            self.ax_trade.set_xlim(*limits[-3])
            self.ax_trade.set_ylim(*limits[-2])
            self.fig.canvas.draw()  # animated artists are left out
            self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
            self._limits = limits

    def png(self) -> bytes:
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for artist in self.animated:
            if artist is not self.verdict:
                self.fig.draw_artist(artist)
        self._draw_verdict()
        return _png(np.asarray(canvas.buffer_rgba()))

    def _draw_verdict(self) -> None:
        """The verdict over the states' title line, rendered once per text and background (Agg renders text glyph
        by glyph: ~5 ms for a line) and pasted back from then on (no animated artist reaches above the axes)."""
        text = self.verdict.get_text()
        if not text:
            return
        canvas = self.fig.canvas
        cache = self._verdicts if self._verdicts_of is self._background else {}
        self._verdicts, self._verdicts_of = cache, self._background
        if text not in cache:
            self.fig.draw_artist(self.verdict)
            box = self.verdict.get_window_extent(canvas.get_renderer()).expanded(1.05, 1.2)
            cache[text] = canvas.copy_from_bbox(box)
        else:
            canvas.restore_region(cache[text])


def _png(rgba: np.ndarray) -> bytes:
    """An RGBA PNG of an (h, w, 4) uint8 image: no row filter, zlib level 1.

    Pillow's encoder spends most of its time choosing row filters; on a plot (mostly white, flat
    colours) the unfiltered rows compress as well, at a third of the time.  The rows stay RGBA (the
    alpha channel is all 255 and costs zlib little): dropping it would be a strided copy of the whole
    image, slower than compressing it.
    """
    import struct
    import zlib

    h, w, _ = rgba.shape
    rows = np.empty((h, 1 + 4 * w), dtype=np.uint8)
    rows[:, 0] = 0  # filter type 0 (none) for every row
    rows[:, 1:] = rgba.reshape(h, 4 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows.tobytes(), 1)) + chunk(b"IEND", b""))


def _widget_base():
    try:
        import ipywidgets
    except ImportError:  # pragma: no cover - the notebooks extra is part of the lock
        raise PetlabValueError("petlab.explore needs ipywidgets: pip install 'petlab[notebooks]' "
                               "(or pip install ipywidgets)") from None
    return ipywidgets


class Explorer(_widget_base().VBox):
    """The explorer widget (see :func:`petlab.explore`): ``controls``, ``image``, ``status`` and the last run.

    Attributes
    ----------
    controls : dict of str to ipywidgets.Widget
        The controls, by the names of :data:`CONTROLS`.
    image : ipywidgets.Image
        The picture (PNG), redrawn in place.
    status : ipywidgets.HTML
        The run's broadcasts and disagreement, the values drawn, the redraw's times; under it the
        certificate of the setting drawn (status, bound, σ_max) and the design for the target
        (``certificate_html``).
    design_controls : dict of str to ipywidgets.Widget
        ``target`` (D on the ultimate ``max_ij ‖x_i − x_j‖``) and ``apply`` (moves σ and η to the design).
    certifier : Certifier or None
        The certificates (``petlab._certifier.Certifier``: cache, solver queue); None before the first
        certificate is asked for, and when the explorer was made with ``certify=False``.
    result : SimulationResult
        The run drawn last.
    timings : list of dict
        Per redraw: ``simulation_s`` (0 when the run was reused), ``baselines_s``, ``draw_s`` (the certificate's
        look-up, the artists, render, PNG), ``total_s`` (their sum: what the status line prints), ``sent_s``
        (until the texts and the picture were handed to the widgets), ``changed_at`` and ``sent_at`` (epoch
        seconds of the last change and of the hand-over).
    redraws : int
        How many pictures were drawn.
    """

    def __init__(self, cfg, *, dpi: int = 80, certify: bool = True, certificates="auto", **values):
        import ipywidgets as w

        unknown = sorted(set(values) - set(CONTROLS))
        if unknown:
            raise PetlabValueError(f"unknown explorer control(s) {unknown}; the controls are {list(CONTROLS)}")
        from .delays import seconds_to_steps
        from .strategies import STRATEGY_NAMES

        self.config = cfg
        self._delays0 = (cfg.delay_set, cfg.delay_fixed, cfg.delay_bound)
        h0, d0, eta0 = cfg.sampling_period, cfg.delay_bound, cfg.eta
        start = {"eta": eta0, "sigma": cfg.sigma, "b": cfg.b, "h": h0, "d": d0, "strategy": cfg.strategy,
                 "horizon": cfg.horizon, "seed": cfg.seed, **values}
        style = dict(style={"description_width": "6.5em"}, layout=w.Layout(width="27em"))
        slider = dict(continuous_update=False, **style)
        d_unit = d0 if d0 > 0 else 5 * h0
        eta_step = _grid_step(eta0, start["eta"])
        strategies = [s for s in STRATEGY_NAMES if s != "dfj"] if start["strategy"] != "dfj" else list(STRATEGY_NAMES)
        strategies.insert(strategies.index("relative") + 1, RELATIVE_MODELS)  # the relative rule with models: certifiable
        if d0 > 0:  # with delays the certificates need a dead time of the longest delay (eq:CondDelay): offered too
            p_max = int(seconds_to_steps(d0, h0))
            strategies += [f"{rule}:dead_time={p_max}" for rule in DEAD_TIME_RULES]
        if start["strategy"] not in strategies:
            strategies.append(start["strategy"])
        sigma_step = 0.05 if abs(start["sigma"] / 0.05 - round(start["sigma"] / 0.05)) < 1e-9 else _grid_step(
            0.05, start["sigma"])
        self.controls = {
            # η is a linear slider: a log one would snap the file's value (10.85)
            "eta": w.FloatSlider(value=start["eta"], min=eta_step * max(1, round(eta0 / 20 / eta_step)),
                                 max=eta_step * round(max(eta0, start["eta"]) * 5 / eta_step), step=eta_step,
                                 description="η", readout_format=_readout(eta_step), **slider),
            # σ past 1: the LMIs do not need σ < 1 (the paper's theorems do), and the certified σ_max of the paper's
            # rules is 1.5–3.3 at its h; a value beyond the range (typed, or the design's) widens it (_fit)
            "sigma": w.FloatSlider(value=start["sigma"], min=0.05, max=max(5.0, start["sigma"]), step=sigma_step,
                                   description="σ",
                                   readout_format=_readout(sigma_step), **slider),
            "b": w.SelectionSlider(options=_options([0.1, 0.3, 1.0, 3.0, 10.0], start["b"]), value=start["b"],
                                   description="b", **slider),
            "h": w.SelectionSlider(options=_options([h0 * f for f in (0.5, 1, 2.5, 5, 10)], start["h"]),
                                   value=start["h"], description="h (s)", **slider),
            "d": w.SelectionSlider(options=_options([0.0] + [d_unit * f for f in (10 / 14, 1, 10 / 7, 20 / 7, 40 / 7)],
                                                    start["d"]), value=start["d"], description="d (s)", **slider),
            "strategy": w.Dropdown(options=strategies, value=start["strategy"], description="strategy", **style),
            "horizon": w.FloatSlider(value=start["horizon"], min=1, max=max(40.0, start["horizon"]), step=1,
                                     description="horizon (s)", **slider),
            "seed": w.BoundedIntText(value=start["seed"], min=0, max=2**31 - 1, description="seed", **style),
        }
        self.image = w.Image(format="png", layout=w.Layout(width="auto"))
        self.status = w.HTML()
        self.image.add_class("petlab-explore-image")
        self.status.add_class("petlab-explore-status")
        self.design_controls = {
            "target": w.SelectionSlider(options=_DESIGN_TARGETS, value=1.0, description="target D", **slider),
            "apply": w.Button(description="move σ, η to the design", disabled=True, layout=w.Layout(width="16em"),
                              tooltip="set σ and η to the certified setting with the fewest broadcasts for D"),
        }
        self.design_controls["apply"].add_class("petlab-explore-apply")
        self._picture = _Picture(cfg.agents, cfg.A.shape[0], dpi)
        self._busy, self._pending, self._idle = threading.Lock(), threading.Event(), threading.Event()
        self._idle.set()
        self.timings, self.redraws, self.result, self.error = [], 0, None, None
        self._baseline_runs, self._run, self._design = {}, None, None
        self._certify, self._seeds, self.certifier = certify, certificates, None
        self._design_asked = False  # a design off the tables is computed once the reader moves the target
        column = list(self.controls.values())
        rows = [w.HBox([w.VBox(column[:4]), w.VBox(column[4:])]), self.status]
        if certify:
            rows.insert(1, w.HBox([self.design_controls["target"], self.design_controls["apply"]]))
        super().__init__([*rows, self.image])
        self.add_class("petlab-explore")
        self._draw()
        if self.error is not None:
            raise self.error
        for control in self.controls.values():
            control.observe(self._on_change, names="value")
        self.design_controls["target"].observe(self._on_target, names="value")
        self.design_controls["apply"].on_click(self.apply_design)
        if certify:  # the first picture is on its way: certificates from now on (the worker starts with the first solve)
            self._on_change()

    def _repr_mimebundle_(self, **kwargs):
        bundle = super()._repr_mimebundle_(**kwargs)
        if bundle:  # what a notebook shows where widgets do not render (a file viewer, before the notebook is run)
            bundle["text/plain"] = ("(the explorer's controls and picture appear when the notebook is run: "
                                    "η, σ, b, h, d, strategy, horizon, seed)")
        return bundle

    # -- what a redraw computes ---------------------------------------------------------------------
    def values(self) -> dict:
        """The controls' current values, by name."""
        return {k: c.value for k, c in self.controls.items()}

    def configure(self, values: dict | None = None):
        """The Config the controls describe: the delays are the file's scaled to the bound d (none if d = 0)."""
        v = self.values() if values is None else values
        delay_set, delay_fixed, d0 = self._delays0
        d = float(v["d"])
        if d == 0:
            delays = dict(delay_set=None, delay_fixed=None, delay_bound=0.0)
        elif delay_set is not None and d0 > 0:
            # rounded to 12 digits: the file's own set at d = d0 (not 0.014000000000000002), so that its
            # certificates (keyed by the delays) are the tables' ones
            delays = dict(delay_set=[float(f"{x * d / d0:.12g}") for x in delay_set], delay_bound=d)
        else:
            delays = dict(delay_fixed=d, delay_bound=d)
        return self.config.replace(eta=v["eta"], sigma=v["sigma"], b=v["b"], sampling_period=v["h"],
                                   strategy=_simulated(v["strategy"], v["eta"]), horizon=v["horizon"],
                                   seed=int(v["seed"]), **delays)

    def _baselines(self, h, d, b, horizon, seed):
        """The periodic and continuous runs at these h, d, b, horizon and seed (kept for the last few)."""
        from .config import run_config

        key = (h, d, b, horizon, seed)
        if key not in self._baseline_runs:
            c = self.configure({**self.values(), "h": h, "d": d, "b": b, "horizon": horizon, "seed": seed,
                                "strategy": "periodic", "eta": self.config.eta, "sigma": self.config.sigma})
            if len(self._baseline_runs) >= 8:
                self._baseline_runs.pop(next(iter(self._baseline_runs)))
            self._baseline_runs[key] = (run_config(c, **_recorded(c)), run_config(c, strategy="continuous"))
        return self._baseline_runs[key]

    def _simulated_run(self, v: dict):
        """The run of the controls ``v`` (the last one again when only a certificate changed)."""
        from .config import run_config

        key = tuple(sorted(v.items()))
        if self._run is not None and self._run[0] == key:
            return self._run[1], self._run[2], False
        cfg = self.configure(v)
        r = run_config(cfg, **_recorded(cfg))
        self._run = (key, r, cfg)
        return r, cfg, True

    def _draw(self) -> None:
        v = self.values()
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            r, cfg, fresh = self._simulated_run(v)
            t1 = time.perf_counter()
            periodic, continuous = self._baselines(v["h"], v["d"], v["b"], v["horizon"], int(v["seed"]))
            t2 = time.perf_counter()
            cert = self._certificate(v, cfg)
            t_cert = time.perf_counter()
            self._picture.update(r, periodic, continuous, *cert)
            t_art = time.perf_counter()
            png = self._picture.png()
        except PetlabError as exc:  # e.g. a sampling period at which the sampled loop diverges: say so
            self.error = exc
            self.status.value = f'<pre class="petlab-explore-error">{_html(exc)}</pre>'
            return
        self.error = None
        t3 = time.perf_counter()
        self.redraws += 1
        self.result = r
        sim = (t1 - t0) if fresh else 0.0
        text = "<pre>" + _html(
            f"{r.strategy}: broadcasts {r.broadcast_counts.tolist()}, min inter-event "
            f"{np.round(r.min_inter_event_time, 3).tolist()} s, final disagreement {r.disagreement[-1]:.2f}\n"
            f"[η = {v['eta']:g}, σ = {v['sigma']:g}, b = {v['b']:g}, h = {v['h']:g} s, d = {v['d']:g} s, "
            f"horizon = {v['horizon']:g} s, seed {v['seed']}; redraw {self.redraws} in {(t3 - t0) * 1e3:.0f} ms, "
            f"simulation {sim * 1e3:.0f} ms]") + "</pre>"
        # the picture first, then one message for the texts (the run's line and the certificate's)
        self.image.value = png
        self.status.value = text + (self._certificate_html if self._certify else "")
        self.timings.append({"simulation_s": sim, "baselines_s": t2 - t1, "draw_s": t3 - t2, "total_s": t3 - t0, "cpu_s": time.thread_time() - c0,
                             "certificate_s": t_cert - t2, "artists_s": t_art - t_cert, "render_png_s": t3 - t_art,
                             "sent_s": time.perf_counter() - t0, "changed_at": self._changed_at,
                             "sent_at": time.time()})

    # -- the certificate of the setting drawn --------------------------------------------------------
    def _request(self, v: dict, cfg):
        from ._certifier import with_delays

        return with_delays(cfg, v["strategy"], v["eta"], v["sigma"])  # cfg: the controls v (configure)

    def _certificate(self, v: dict, cfg) -> tuple:
        """(verdict text, bound or None) for the picture; the certificate line's HTML for the widget."""
        if not self._certify:
            return "", None
        if self.certifier is None:  # the first redraw (the picture first): the cache and the seeds come next
            if self.redraws == 0:
                self._certificate_html = _certificate_html(None, None, None, None, 0, None)
                return "", None
            from ._certifier import Certifier

            self.certifier = Certifier(self._system(), on_result=self._on_certificate, seeds=_seed_folder(self._seeds))
        c = self.certifier
        req = self._request(v, cfg)
        cert, smax = c.certificate(req), c.sigma_max(req)
        target = float(self.design_controls["target"].value)
        self._design = c.design(cfg, req, target, compute=self._design_asked)
        apply = self.design_controls["apply"]
        apply.disabled = not (self._design is not None and self._design.status == "found")
        self._certificate_html = _certificate_html(req, cert, smax, self._design, len(c.started), c.queue.running)
        if cert is None:
            return _CERTIFYING_TEXT, None
        bound = cert.ultimate
        if bound is not None:
            return f"certified: ultimately max‖x_i − x_j‖ ≤ {bound:.3g} (band)", bound
        return f"{cert.status}: no certified bound", None

    @property
    def certificate_html(self) -> str:
        """The certificate's part of ``status``: a ``div.petlab-cert`` whose ``data-status``, ``data-bound``
        (the certified ultimate bound, empty without one), ``data-source``, ``data-solves`` (jobs started) and
        ``data-running`` say it in machine-readable form."""
        return getattr(self, "_certificate_html", "")

    def _system(self):
        return self.config.system()

    def _on_certificate(self, kind, result) -> None:
        """A certificate, σ_max or design arrived for the setting shown: draw it (the run is reused)."""
        self._on_change()

    def _on_target(self, change=None) -> None:
        self._design_asked = True
        self._on_change()

    def apply_design(self, button=None) -> None:
        """Move σ and η to the design for the target (the certified setting with the fewest broadcasts)."""
        d = self._design
        if d is None or d.status != "found":
            return
        with self.hold_trait_notifications():
            _fit(self.controls["sigma"], d.sigma)
            _fit(self.controls["eta"], d.eta)
            if self.controls["strategy"].value != d.rule:
                self.controls["strategy"].value = d.rule

    def close(self) -> None:
        """Close the widget and stop the certificates' worker process."""
        if getattr(self, "certifier", None) is not None:  # (a widget closed before its __init__ ended has none)
            self.certifier.close()
        super().close()

    # -- one redraw at a time, the latest state wins --------------------------------------------------
    _changed_at = None

    def _on_change(self, change=None) -> None:
        self._changed_at = time.time()
        self._pending.set()
        if self._busy.acquire(blocking=False):
            self._idle.clear()
            threading.Thread(target=self._redraw_while_pending, daemon=True, name="petlab-explore").start()

    def _redraw_while_pending(self) -> None:
        try:
            while self._pending.is_set():
                self._pending.clear()
                self._draw()
        finally:
            self._busy.release()
        if self._pending.is_set():  # a change arrived between the last check and the release
            self._on_change()
        else:
            self._idle.set()

    def wait(self, timeout: float = 60.0, certificates: bool = False) -> bool:
        """Block until no redraw is running or pending; False if ``timeout`` seconds passed first.

        With ``certificates=True`` also until no solve runs or waits and the last answer is drawn.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self._idle.wait(timeout=0.05) and not self._pending.is_set() and not self._busy.locked():
                if not certificates or self.certifier is None:
                    return True
                if self.certifier.queue.wait(timeout=max(0.0, deadline - time.monotonic())):
                    time.sleep(0.02)  # the answer's redraw is scheduled by the dispatcher thread
                    if self._idle.is_set() and not self._pending.is_set() and self.certifier.queue.idle():
                        return True
        return False


_CERTIFYING_TEXT = "certifying…"
#: The targets offered on the ultimate disagreement (those of ``make certify``'s trade-off among them).
_DESIGN_TARGETS = (0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0)
_DOCS = "certify-own-system"


def _simulated(rule: str, eta: float) -> str:
    from ._certifier import RELATIVE_MODELS, rule_spec

    return rule_spec(rule, eta) if rule == RELATIVE_MODELS else rule


def _recorded(cfg) -> dict:
    """Record the run at most at :data:`_MAX_POINTS` instants (what the picture draws; events and counts are whole)."""
    steps = int(round(cfg.horizon / cfg.sampling_period)) + 1
    return {"record": "states", "decimate": max(1, int(np.ceil(steps / _MAX_POINTS)))}


def _seed_folder(certificates):
    if certificates != "auto":
        return certificates
    from .paths import checkout

    root = checkout()
    folder = None if root is None else root / "data" / "certificates"
    return folder if folder is not None and folder.is_dir() else None


def _readout(step: float) -> str:
    return f".{max(0, -int(np.floor(np.log10(step) + 1e-9)))}f"


def _fit(slider, value: float) -> None:
    """Set a FloatSlider to ``value`` exactly: its range widened and its step refined so that value is on its grid."""
    value = float(value)
    lo, hi = min(slider.min, value), max(slider.max, value)
    step = min(slider.step, _grid_step(value, lo, slider.step))
    lo = step * np.floor(lo / step + 1e-9)
    slider.min, slider.max = (float(f"{lo:.12g}") if lo > 0 else step), float(f"{hi:.12g}")
    slider.step, slider.readout_format = step, _readout(step)
    slider.value = value


def _certificate_html(req, cert, smax, design, started: int, running) -> str:
    """The certificate's line: status (``data-status``), bound (``data-bound``), σ_max, the design; the solves started."""

    if req is None:
        status, text = "certifying", f"<b>Certificate</b>: {_CERTIFYING_TEXT}"
        bound, source = "", ""
    else:
        where = "no delays" if req.delays is None else f"delays up to d = {req.d:g} s"
        what = f"{_html(req.spec)}, σ = {req.sigma:g}, η = {req.eta:g}, b = {req.b:g}, h = {req.h:g} s, {where}"
        if cert is None:
            status, bound, source, verdict = "certifying", "", "", _CERTIFYING_TEXT
        else:
            status, source = cert.status, cert.source
            bound = "" if cert.ultimate is None else f"{cert.ultimate:.6g}"
            verdict = (f"<b>{cert.status}</b>: ultimately max‖x<sub>i</sub> − x<sub>j</sub>‖ ≤ {cert.ultimate:.4g} "
                       "(the green band and line)" if cert.ultimate is not None else
                       f"<b>{cert.status}</b>: {_html(_without_status(cert))}")
            if source == "table":
                verdict += " [from data/certificates]"
            elif source == "rescaled" and cert.ultimate is not None:
                verdict += " [the certificate at another η, rescaled]"
            elif source == "rescaled" and cert.status in ("infeasible", "inconclusive"):
                verdict += " [solved at another η: the LMIs do not involve η]"
        text = f"<b>Certificate</b> ({what}): {verdict}"
        text += "<br>" + _sigma_html(smax, cert)
        text += "<br>" + _design_html(design)
    busy = "" if running is None else running[0]
    return (f'<div class="petlab-cert" data-status="{status}" data-bound="{bound}" data-source="{source}" '
            f'data-solves="{started}" data-running="{busy}" style="line-height:1.45">{text}</div>')


def _without_status(cert) -> str:
    """The certificate's message without a leading repetition of its status ("infeasible: …")."""
    msg = cert.message
    return msg[len(cert.status) + 1:].strip() if msg.startswith(cert.status + ":") else msg


def _sigma_html(smax, cert=None) -> str:
    if smax is None:
        return "σ<sub>max</sub> for this rule and h: searching…"
    if smax.status == "found":
        if smax.bracket_high is None:
            return (f"σ<sub>max</sub> = {smax.sigma_max:.4g} for this rule, h and delays"
                    f"{' [from data/certificates]' if smax.source == 'table' else ''}")
        if math.isinf(smax.bracket_high):
            return (f"σ<sub>max</sub> ≥ {smax.sigma_max:.4g}: every σ tried is certified (the search stops at "
                    f"{smax.sigma_max:.4g})")
        return (f"σ<sub>max</sub> = {smax.sigma_max:.4g} for this rule and h (none certified at "
                f"{smax.bracket_high:.4g})")
    if cert is not None and smax.message == cert.message:
        return f"σ<sub>max</sub>: {_html(smax.status)} (the same reason)"
    return f"σ<sub>max</sub>: {_html(smax.status)} ({_html(smax.message)})"


def _design_html(design) -> str:
    if design is None:
        return "<b>Design</b>: computing the certified (σ, η) with the fewest broadcasts…"
    if design.status == "found":
        return (f"<b>Design</b> for D = {design.target:g}: {_html(design.rule)} at σ = {design.sigma:.4g}, "
                f"η = {design.eta:.4g} is certified with ultimately max‖x<sub>i</sub> − x<sub>j</sub>‖ ≤ "
                f"{design.bound:.3g} for the loop without delays, {design.broadcasts:.0f} broadcasts (median over "
                f"the seeds of make certify){' [from data/certificates]' if design.source == 'table' else ''}")
    if design.status == "ask":
        return f"<b>Design</b> for D = {design.target:g}: {_html(design.message)}"
    return f"<b>Design</b> for D = {design.target:g}: {_html(design.status)} ({_html(design.message)})"


def _html(text) -> str:
    import html

    return html.escape(" ".join(str(text).split()) if not isinstance(text, str) else text)
