"""What a simulation returns: one run (:class:`SimulationResult`) or an ensemble of runs
(:class:`EnsembleResult`, the same fields with a leading run axis; ``ensemble[r]`` is a
:class:`SimulationResult`).

What is kept is chosen by ``record`` (see :data:`RECORD_MODES`):

``"full"``
    every sampled state, input, δ_i, threshold, z_i, trigger and the message log;
``"states"``
    the states every ``decimate``-th instant (and the last), the events and the summary;
``"summary"``
    the events and the summary numbers only: memory independent of the horizon, but for the
    event list.

Arrays over recorded instants have one row per entry of ``t``; agents are 0-based along axes
and 1-based in :attr:`SimulationResult.events`, :attr:`SimulationResult.messages` and files.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ._validate import PetlabValueError, as_int

__all__ = ["SimulationResult", "EnsembleResult", "RECORD_MODES", "recording_bytes", "Recording"]

RECORD_MODES = ("full", "states", "summary")
MESSAGE_FIELDS = ("sender", "receiver", "event_step", "delay_steps", "arrival_step")


def recording_bytes(*, runs: int, steps: int, N: int, n: int, m: int, links: int, record: str,
                    decimate: int = 1, record_models: bool = False, events_hint: int = 0) -> int:
    """Bytes the recorded arrays of a simulation will take (the state of the run itself excluded).

    ``events_hint`` is the expected number of broadcasts (the event list and, with ``"full"``,
    the message log grow with it; the driver grows them on demand).
    """
    s1 = steps + 1
    if record == "full":
        per_run = s1 * N * n * 8 * 2 + steps * N * m * 8 + s1 * N * (8 + 8 + 1 + 1)
        if record_models:
            per_run += s1 * (N + links) * n * 8
        per_run += events_hint * links // max(N, 1) * 32
    elif record == "states":
        per_run = (s1 // max(decimate, 1) + 2) * N * n * 8
    else:
        per_run = 0
    return int(runs * (per_run + events_hint * 16))


class Recording:
    """The arrays a kernel call records into (leading run axis), and the results made from them.

    The event list and the message log start small and are grown by the driver when the kernel
    stops with ``NEED_SPACE``; the other arrays have their final size from the start (the memory
    of :func:`recording_bytes`).
    """

    #: The recorded arrays in the kernel's argument order (after ``rec_every``).
    ORDER = ("X", "VV", "DIS", "P", "U", "DEL", "THR", "Z", "TRIG", "SUPP", "YS", "YN", "ev", "ev_len", "msg", "msg_len")

    def __init__(self, record: str, M: int, steps: int, N: int, n: int, m: int, E2: int, decimate: int,
                 record_models: bool, P: np.ndarray):
        self.record, self.steps = record, steps
        full = record == "full"
        self.every = 1 if full else (decimate if record == "states" else 0)
        R = len(self.recorded_steps()) if self.every else 0
        S1 = steps + 1 if full else 0
        S_models = S1 if record_models else 0
        z = np.zeros
        self.arrays = dict(
            X=z((M, R, N, n)), VV=z((M, R)), DIS=z((M, R)), P=np.ascontiguousarray(P, dtype=float),
            U=z((M, steps if full else 0, N, m)), DEL=z((M, S1, N)), THR=z((M, S1, N)), Z=z((M, S1, N, n)),
            TRIG=z((M, S1, N), dtype=np.uint8), SUPP=z((M, S1, N), dtype=np.uint8),
            YS=z((M, S_models, N, n)), YN=z((M, S_models, E2, n)),
            ev=z((M, 64 + 16 * N, 2), dtype=np.int64), ev_len=z(M, dtype=np.int64),
            msg=z((M, max(64, 4 * E2) if full else 0, 4), dtype=np.int64), msg_len=z(M, dtype=np.int64),
        )

    def recorded_steps(self) -> np.ndarray:
        """The instants kept: every ``every``-th one and the last."""
        s = np.arange(0, self.steps + 1, self.every)
        return s if s[-1] == self.steps else np.r_[s, self.steps]

    def kernel_args(self) -> tuple:
        return (self.every, *(self.arrays[k] for k in self.ORDER))

    def make_room(self, events: int, messages: int) -> None:
        """Grow the event list / message log so that every run can add ``events`` / ``messages``."""
        a = self.arrays
        for buf, length, need in (("ev", "ev_len", events), ("msg", "msg_len", messages)):
            old = a[buf]
            if old.shape[1] and np.any(a[length] + need > old.shape[1]):
                new = np.zeros((old.shape[0], max(2 * old.shape[1], int(a[length].max()) + need, 64)) + old.shape[2:],
                               dtype=old.dtype)
                new[:, : old.shape[1]] = old
                a[buf] = new

    def result(self, st: dict, links, *, h: float, strategy: str, params: dict, system, theorem3: list,
               wall_s: float) -> "EnsembleResult":
        """The :class:`EnsembleResult` of M finished runs (kernel state ``st``, recorded arrays)."""
        a, L = self.arrays, links
        M = st["x"].shape[0]
        full = self.record == "full"
        events = [a["ev"][r, : a["ev_len"][r]].copy() for r in range(M)]
        for e in events:
            e[:, 1] += 1
        mie = np.where(st["count"] > 1, st["min_gap"] * h, np.inf)
        kept = self.every > 0
        messages = None
        if full:
            messages = []
            order0 = L.out_lnk  # initial exchange: sender by sender, receivers ascending
            zeros = np.zeros(L.E2, dtype=int)
            for r in range(M):
                g = a["msg"][r, : a["msg_len"][r]]
                lnk = np.r_[order0, g[:, 1]]
                m = {"sender": L.snd[lnk] + 1, "receiver": L.rcv[lnk] + 1, "event_step": np.r_[zeros, g[:, 0]],
                     "delay_steps": np.r_[zeros, g[:, 2]], "arrival_step": np.r_[zeros, g[:, 3]]}
                messages.append({k: np.asarray(m[k], dtype=int) for k in MESSAGE_FIELDS})
        models = a["YS"].shape[1] > 0
        return EnsembleResult(
            t=self.recorded_steps() * h if kept else np.zeros(0), x=a["X"] if kept else None, events=events,
            broadcast_counts=st["count"].astype(int), min_inter_event_time=mie,
            final_disagreement=st["dfinal"].copy(), max_disagreement=st["dmax"].copy(),
            tail_disagreement=st["dtail"].copy(), messages_lost=st["n_lost"].astype(int),
            messages_above_bound=st["n_above"].astype(int), triggers_suppressed=st["n_supp"].astype(int),
            strategy=strategy, params=params, system=system, record=self.record,
            u=a["U"] if full else None, delta=a["DEL"] if full else None, threshold=a["THR"] if full else None,
            z=a["Z"] if full else None, triggered=a["TRIG"].astype(bool) if full else None,
            suppressed=a["SUPP"].astype(bool) if full else None, messages=messages,
            V=a["VV"] if kept else None, disagreement=a["DIS"] if kept else None,
            y_self=a["YS"] if models else None, y_neighbors=a["YN"] if models else None,
            neighbor_links=(L.snd, L.rcv) if models else None, theorem3=theorem3, wall_s=wall_s,
        )


@dataclass
class SimulationResult:
    """One run: recorded arrays, the event list and the summary numbers.

    Attributes
    ----------
    t : (R,) ndarray
        Instants with recorded states (every ``t_μ`` with ``record="full"``; empty with "summary").
    x : (R, N, n) ndarray or None
        States at ``t``.
    u : (steps, N, m) ndarray or None
        Inputs held on ``[t_μ, t_{μ+1})`` (``"full"``).
    delta, threshold : (steps+1, N) ndarray or None
        δ_i and its threshold at each t_μ (δ = 0 at μ = 0; ``"full"``).
    z : (steps+1, N, n) ndarray or None
        z_i used by the trigger (``"full"``).
    triggered, suppressed : (steps+1, N) bool ndarray or None
        Broadcast at t_μ (row 0: the initial exchange); trigger held during a blackout (``"full"``).
    messages : dict of ndarray or None
        ``sender``, ``receiver`` (1-based), ``event_step``, ``delay_steps``, ``arrival_step``
        (-1: lost), one entry per (broadcast, neighbour) (``"full"``).
    events : (K, 2) int ndarray
        ``(μ, agent)`` of every broadcast (agent 1-based), the initial exchange included,
        ordered by step then agent.
    broadcast_counts : (N,) int ndarray
        Broadcasts per agent, the initial exchange included.
    min_inter_event_time : (N,) ndarray
        ``min_k (t_{k_i+1} − t_{k_i})`` per agent (inf with fewer than two events).
    final_disagreement, max_disagreement, tail_disagreement : float
        ``max_{i,j} ‖x_i − x_j‖`` at the last instant, its maximum over the run and over its last
        10 % (for N > 64 over every ``params["disagreement_every"]``-th instant and the last).
    messages_lost, messages_above_bound, triggers_suppressed : int
        Counts of lost messages, of messages delayed beyond ``delay_bound``, and of (instant,
        agent) pairs whose trigger held during a blackout.
    V, disagreement : (R,) ndarray or None
        eq:LyapV (Q = P) and ``max_{i,j} ‖x_i − x_j‖`` at ``t``.
    strategy : str
    params : dict
        The resolved run parameters.
    system : MultiAgentSystem
    record : str
    y_self, y_neighbors : ndarray or None
        ``y_ii`` (steps+1, N, n) and ``y_ji`` (steps+1, 2|E|, n) after the updates at each t_μ
        (``record_models=True``).
    neighbor_links : (senders, receivers) tuple of (2|E|,) int ndarray, or None
        Sender and receiver (0-based) of each row of ``y_neighbors`` (``record_models=True``).
    theorem3 : Theorem3Constants or None
        Theorem 3's constants, for the rules that use them.
    """

    t: np.ndarray
    x: np.ndarray | None
    events: np.ndarray
    broadcast_counts: np.ndarray
    min_inter_event_time: np.ndarray
    final_disagreement: float
    max_disagreement: float
    tail_disagreement: float
    messages_lost: int
    messages_above_bound: int
    triggers_suppressed: int
    strategy: str
    params: dict
    system: Any = field(repr=False)
    record: str = "full"
    u: np.ndarray | None = field(default=None, repr=False)
    delta: np.ndarray | None = field(default=None, repr=False)
    threshold: np.ndarray | None = field(default=None, repr=False)
    z: np.ndarray | None = field(default=None, repr=False)
    triggered: np.ndarray | None = field(default=None, repr=False)
    suppressed: np.ndarray | None = field(default=None, repr=False)
    messages: dict | None = field(default=None, repr=False)
    V: np.ndarray | None = field(default=None, repr=False)
    disagreement: np.ndarray | None = field(default=None, repr=False)
    y_self: np.ndarray | None = field(default=None, repr=False)
    y_neighbors: np.ndarray | None = field(default=None, repr=False)
    neighbor_links: tuple | None = field(default=None, repr=False)
    theorem3: Any = field(default=None, repr=False)

    # -- basic quantities --------------------------------------------------------------------
    @property
    def h(self) -> float:
        """The sampling period."""
        return self.params["sampling_period"]

    @property
    def steps(self) -> int:
        """Number of sampling periods simulated."""
        return self.params["steps"]

    @property
    def N(self) -> int:
        """Number of agents."""
        return len(self.broadcast_counts)

    def _require(self, what: str, needed: str = "full"):
        if getattr(self, what) is None:
            raise PetlabValueError(f"{what} was not recorded (record={self.record!r}); simulate with record={needed!r}")
        return getattr(self, what)

    # -- events ----------------------------------------------------------------------------------
    def event_steps(self, agent: int) -> np.ndarray:
        """Sampling indices μ of agent ``agent``'s broadcasts (1-based agent, initial exchange included).

        Parameters
        ----------
        agent : int
            Agent number, 1 to N.

        Returns
        -------
        (K_i,) int ndarray
            The indices μ, increasing.
        """
        agent = as_int("agent", agent, low=1, high=self.N)
        return self.events[self.events[:, 1] == agent, 0]

    def event_times(self, agent: int) -> np.ndarray:
        """Broadcast instants t_{k_i} of agent ``agent`` (1-based).

        Parameters
        ----------
        agent : int
            Agent number, 1 to N.

        Returns
        -------
        (K_i,) ndarray
            ``μ h`` of each broadcast, in seconds, the initial exchange (t = 0) included.
        """
        return self.event_steps(agent) * self.h

    def events_frame(self):
        """One row per message, as a pandas DataFrame (``record="full"``).

        Returns
        -------
        pandas.DataFrame
            Columns ``sender``, ``receiver`` (1-based), ``event_time``, ``delay``,
            ``arrival_time`` (seconds; NaN when lost) and ``lost``.
        """
        import pandas as pd

        m = self._require("messages")
        h = self.h
        arrival = np.where(m["arrival_step"] >= 0, m["arrival_step"] * h, np.nan)
        return pd.DataFrame({
            "sender": m["sender"], "receiver": m["receiver"], "event_time": m["event_step"] * h,
            "delay": m["delay_steps"] * h, "arrival_time": arrival, "lost": m["arrival_step"] < 0,
        })

    def summary_frame(self):
        """One row per agent, as a pandas DataFrame.

        Returns
        -------
        pandas.DataFrame
            Columns ``agent`` (1-based), ``broadcasts``, ``min_inter_event_time``, and the run's
            ``final_disagreement``, ``max_disagreement`` and ``strategy`` repeated on every row.
        """
        import pandas as pd

        s = self.summary()
        return pd.DataFrame({
            "agent": np.arange(1, self.N + 1), "broadcasts": s["broadcasts"],
            "min_inter_event_time": s["min_inter_event_time"], "final_disagreement": s["final_disagreement"],
            "max_disagreement": s["max_disagreement"], "strategy": s["strategy"],
        })

    # -- exact states between samples -------------------------------------------------------------
    def state_at(self, times) -> np.ndarray:
        """Exact ``x(t)`` for arbitrary ``t`` in ``[0, t_steps]`` (shape (len(t), N, n); ``record="full"``).

        ``x(t_μ + τ) = e^{Aτ}x(t_μ) + Γ(τ)u(t_μ)`` with the augmented matrix exponential; for the
        continuous protocol the closed loop ``χ̇ = A_c χ`` (eq:ContInput) is integrated instead.

        Parameters
        ----------
        times : float or array_like
            Times in ``[0, t_steps]``.

        Returns
        -------
        (len(times), N, n) ndarray
            The states at ``times``.
        """
        from .system import intersample_matrices

        x = self._require("x")
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if np.any(times < 0) or np.any(times > self.t[-1] + 1e-12):
            raise PetlabValueError(f"times must lie in [0, {self.t[-1]:g}]")
        mu = np.minimum(np.floor(times / self.h + 1e-9).astype(int), self.steps)
        out = np.empty((len(times),) + x.shape[1:])
        if self.strategy == "continuous":
            import scipy.linalg as sla

            for k, (tk, m) in enumerate(zip(times, mu)):
                out[k] = (sla.expm(self.system.Ac * (tk - self.t[m])) @ x[m].ravel()).reshape(x.shape[1:])
            return out
        u = self._require("u")
        A, B = self.system.A, self.system.B
        for k, (tk, m) in enumerate(zip(times, mu)):
            tau = tk - self.t[m]
            if m == self.steps or abs(tau) < 1e-15:
                out[k] = x[m]
                continue
            Phi, Gam = intersample_matrices(A, B, tau)
            out[k] = x[m] @ Phi.T + u[m] @ Gam.T
        return out

    def dense(self, substeps: int = 10) -> tuple[np.ndarray, np.ndarray]:
        """Exact states on a grid of ``substeps`` points per sampling interval (``record="full"``).

        Parameters
        ----------
        substeps : int
            Points per sampling interval, ``≥ 1``.

        Returns
        -------
        t : (steps·substeps + 1,) ndarray
            The times.
        x : (steps·substeps + 1, N, n) ndarray
            The exact states at ``t``.
        """
        from .system import intersample_matrices

        substeps = as_int("substeps", substeps, low=1)
        x = self._require("x")
        taus = np.arange(substeps) * self.h / substeps
        if self.strategy == "continuous":
            t = np.r_[(self.t[:-1, None] + taus[None, :]).ravel(), self.t[-1]]
            return t, self.state_at(t)
        u = self._require("u")
        A, B = self.system.A, self.system.B
        mats = [intersample_matrices(A, B, tau) for tau in taus]
        Phi = np.stack([m[0] for m in mats])  # (s, n, n)
        Gam = np.stack([m[1] for m in mats])  # (s, n, m)
        xs = np.einsum("snk,tik->tsin", Phi, x[:-1]) + np.einsum("snk,tik->tsin", Gam, u)
        xs = xs.reshape(-1, *x.shape[1:])
        t = (self.t[:-1, None] + taus[None, :]).ravel()
        return np.r_[t, self.t[-1]], np.concatenate([xs, x[-1:]], axis=0)

    # -- bounds and summary --------------------------------------------------------------------------
    def disagreement_bound(self) -> float | None:
        """Ultimate bound of eq:disagreement, ``sqrt(N η / (β λ_min(P)))`` on ``‖x_i − x_j‖``.

        Theorems 2 and 3 claim ``lim_{t→∞} ‖x_i(t) − x_j(t)‖² ≤ Nη / (β λ_min(P))``.  ``None``
        when ``N·n > 1000`` (β needs the dense eigenvalues of L̄ of eq:Lbar, too costly for a summary).

        Returns
        -------
        float or None
            ``sqrt(Nη/(βλ_min(P)))``, a bound on the distance (not squared).
        """
        s = self.system
        if s.N * s.n > 1000:
            return None
        from .bounds import disagreement_bound

        return float(np.sqrt(disagreement_bound(s, self.params["eta"])))

    def summary(self) -> dict:
        """Counts, minimum inter-event times, disagreement and a consensus verdict, as plain numbers.

        ``consensus_kept``: the largest disagreement over the last 10 % of the samples is within
        :meth:`disagreement_bound` (eq:disagreement is a limit; the tail of a finite run stands in
        for it).  ``None`` when the bound is not computed.  ``messages_above_bound`` counts messages
        whose delay exceeds ``delay_bound`` (only with ``allow_delay_above_bound``);
        ``triggers_suppressed`` counts (instant, agent) pairs where the trigger condition held during
        a blackout, so no message was sent (the error is not reset, so it holds at almost every sample).

        Returns
        -------
        dict
            ``strategy``, ``broadcasts`` (list per agent), ``min_inter_event_time`` (list per
            agent), ``final_disagreement``, ``max_disagreement``, ``messages_lost``,
            ``messages_above_bound``, ``triggers_suppressed``, ``disagreement_bound`` and
            ``consensus_kept``.
        """
        bound = self.disagreement_bound()
        return {
            "strategy": self.strategy,
            "broadcasts": np.asarray(self.broadcast_counts).tolist(),
            "min_inter_event_time": [float(v) for v in self.min_inter_event_time],
            "final_disagreement": float(self.final_disagreement),
            "max_disagreement": float(self.max_disagreement),
            "messages_lost": int(self.messages_lost),
            "messages_above_bound": int(self.messages_above_bound),
            "triggers_suppressed": int(self.triggers_suppressed),
            "disagreement_bound": bound,
            "consensus_kept": None if bound is None else bool(self.tail_disagreement <= bound),
        }


#: Fields of SimulationResult that carry a leading run axis in an EnsembleResult.
_PER_RUN = ("x", "u", "delta", "threshold", "z", "triggered", "suppressed", "V", "disagreement", "y_self",
            "y_neighbors", "broadcast_counts", "min_inter_event_time", "final_disagreement", "max_disagreement",
            "tail_disagreement", "messages_lost", "messages_above_bound", "triggers_suppressed")
#: Fields that are one Python object per run (lists).
_PER_RUN_LISTS = ("events", "messages", "theorem3")


@dataclass
class EnsembleResult:
    """M runs of one system: the fields of :class:`SimulationResult` with a leading run axis.

    Arrays have shape ``(M, ...)``; ``events``, ``messages`` and ``theorem3`` are lists with one
    entry per run; ``params`` holds what the runs share plus per-run ``seed``, ``eta``, ``sigma``
    and ``b`` as lists.  ``ensemble[r]`` is run r as a :class:`SimulationResult`.

    Attributes
    ----------
    t : (R,) ndarray
        Instants with recorded states, shared by the runs.
    x : (M, R, N, n) ndarray or None
        States at ``t``.
    events : list of (K, 2) int ndarray
        Per run, ``(μ, agent)`` of every broadcast (agent 1-based).
    broadcast_counts : (M, N) int ndarray
        Broadcasts per run and agent, the initial exchange included.
    min_inter_event_time : (M, N) ndarray
        Minimum inter-event time per run and agent.
    final_disagreement, max_disagreement, tail_disagreement : (M,) ndarray
        As in :class:`SimulationResult`, one per run.
    messages_lost, messages_above_bound, triggers_suppressed : (M,) int ndarray
        As in :class:`SimulationResult`, one per run.
    strategy : str
        The rule's name.
    params : dict
        Shared parameters; ``seed``, ``eta``, ``sigma`` and ``b`` as one value per run.
    system : MultiAgentSystem
        The system every run simulates.
    record : str
        One of :data:`RECORD_MODES`.
    u, delta, threshold, z, triggered, suppressed : ndarray or None
        As in :class:`SimulationResult`, with a leading run axis (``record="full"``).
    messages : list of dict or None
        Per run, the message log of :class:`SimulationResult` (``record="full"``).
    V, disagreement : (M, R) ndarray or None
        eq:LyapV (Q = P) and ``max_{i,j} ‖x_i − x_j‖`` at ``t``.
    y_self, y_neighbors : ndarray or None
        The models, with a leading run axis (``record_models=True``).
    neighbor_links : (senders, receivers) tuple of (2|E|,) int ndarray, or None
        Sender and receiver (0-based) of each row of ``y_neighbors`` (``record_models=True``).
    theorem3 : list of Theorem3Constants or None
        Per run, Theorem 3's constants, for the rules that use them.
    wall_s : float
        Wall time of the simulation in seconds.
    """

    t: np.ndarray
    x: np.ndarray | None
    events: list
    broadcast_counts: np.ndarray
    min_inter_event_time: np.ndarray
    final_disagreement: np.ndarray
    max_disagreement: np.ndarray
    tail_disagreement: np.ndarray
    messages_lost: np.ndarray
    messages_above_bound: np.ndarray
    triggers_suppressed: np.ndarray
    strategy: str
    params: dict
    system: Any = field(repr=False)
    record: str = "summary"
    u: np.ndarray | None = field(default=None, repr=False)
    delta: np.ndarray | None = field(default=None, repr=False)
    threshold: np.ndarray | None = field(default=None, repr=False)
    z: np.ndarray | None = field(default=None, repr=False)
    triggered: np.ndarray | None = field(default=None, repr=False)
    suppressed: np.ndarray | None = field(default=None, repr=False)
    messages: list | None = field(default=None, repr=False)
    V: np.ndarray | None = field(default=None, repr=False)
    disagreement: np.ndarray | None = field(default=None, repr=False)
    y_self: np.ndarray | None = field(default=None, repr=False)
    y_neighbors: np.ndarray | None = field(default=None, repr=False)
    neighbor_links: tuple | None = field(default=None, repr=False)
    theorem3: list | None = field(default=None, repr=False)
    wall_s: float = 0.0

    @property
    def runs(self) -> int:
        """Number of runs M."""
        return len(self.broadcast_counts)

    def __len__(self) -> int:
        return self.runs

    @property
    def h(self) -> float:
        """The sampling period."""
        return self.params["sampling_period"]

    @property
    def steps(self) -> int:
        """Number of sampling periods simulated."""
        return self.params["steps"]

    @property
    def seeds(self) -> np.ndarray:
        """The seed of each run, shape (M,)."""
        return np.asarray(self.params["seed"])

    def __getitem__(self, r) -> SimulationResult:
        r = as_int("run", r, low=-self.runs, high=self.runs - 1) % self.runs
        kw = {}
        for f in fields(SimulationResult):
            v = getattr(self, f.name, None)
            if f.name in _PER_RUN:
                v = None if v is None else v[r]
            elif f.name in _PER_RUN_LISTS:
                v = None if v is None else v[r]
            elif f.name == "params":
                v = {k: (val[r] if k in ("seed", "eta", "sigma", "b") else val) for k, val in v.items()}
            kw[f.name] = v
        for k in ("final_disagreement", "max_disagreement", "tail_disagreement"):
            kw[k] = float(kw[k])
        for k in ("messages_lost", "messages_above_bound", "triggers_suppressed"):
            kw[k] = int(kw[k])
        return SimulationResult(**kw)

    def __iter__(self):
        return (self[r] for r in range(self.runs))

    def event_steps(self, run: int, agent: int) -> np.ndarray:
        """Sampling indices μ of one agent's broadcasts in one run (agent 1-based).

        Parameters
        ----------
        run : int
            Run index, 0 to M − 1.
        agent : int
            Agent number, 1 to N.

        Returns
        -------
        (K_i,) int ndarray
            The indices μ, increasing.
        """
        ev = self.events[as_int("run", run, low=0, high=self.runs - 1)]
        return ev[ev[:, 1] == as_int("agent", agent, low=1, high=self.broadcast_counts.shape[1]), 0]

    def summary(self, run: int = 0) -> dict:
        """:meth:`SimulationResult.summary` of one run.

        Parameters
        ----------
        run : int
            Run index (negative counts from the end).

        Returns
        -------
        dict
        """
        return self[run].summary()

    def summary_frame(self):
        """One row per (run, agent), as a pandas DataFrame.

        Returns
        -------
        pandas.DataFrame
            Columns ``run``, ``seed``, ``eta``, ``sigma``, ``b``, ``agent`` (1-based),
            ``broadcasts``, ``min_inter_event_time``, ``final_disagreement`` and
            ``max_disagreement``.
        """
        import pandas as pd

        M, N = self.broadcast_counts.shape
        rep = lambda v: np.repeat(np.asarray(v), N)  # noqa: E731
        return pd.DataFrame({
            "run": rep(np.arange(M)), "seed": rep(self.params["seed"]), "eta": rep(self.params["eta"]),
            "sigma": rep(self.params["sigma"]), "b": rep(self.params["b"]), "agent": np.tile(np.arange(1, N + 1), M),
            "broadcasts": self.broadcast_counts.ravel(), "min_inter_event_time": self.min_inter_event_time.ravel(),
            "final_disagreement": rep(self.final_disagreement), "max_disagreement": rep(self.max_disagreement),
        })

    def events_frame(self):
        """:meth:`SimulationResult.events_frame` of every run, with a ``run`` column.

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        return pd.concat([self[r].events_frame().assign(run=r) for r in range(self.runs)], ignore_index=True)
