"""The explorer's certificates: is the setting on screen guaranteed, and how far may σ go?

For the explorer's current rule, σ, η, b, h, d and delays this module gives the certificate's status
(``certified``, ``infeasible``, ``inconclusive`` or ``not covered`` with the method's one-line reason),
the certified ultimate bound on ``max_ij ‖x_i − x_j‖`` and σ_max, without ever making a redraw wait:

- **One adapter.**  Every call into the certificate method goes through :class:`Method`
  (``petlab.certify``, ``petlab.max_sigma``, ``petlab.certificates.lifted_loop``,
  ``petlab.certificates.trigger_forms`` and the
  tables of ``make certify``, imported lazily in :func:`tables_module`); nothing here reaches a
  private name of the method.  A setting the method refuses (a ``PetlabValueError``: held values,
  delays beyond its size limit, a rule without the dead time the delays need) is ``not covered``.
- **η only scales the bound.**  Without linear terms the S-procedure's LMIs do not involve the
  constants κ_i of the rule (``ξᵀQ_iξ > κ_i``), and c is linear in κ (module notes of
  :mod:`petlab.certificates`): when the rule's own forms at the requested η and at η = 1 have the same
  ``Q`` and κ(η) = η·κ(1) (checked every time, :meth:`Method.scaling`), a certificate solved at one η
  is one at every η with c, V_inf and the squared bounds multiplied by the ratio, and no solve is
  started.  Otherwise η is part of the key and the setting is solved.
- **A cache** keyed by what determines the certificate: the system, h, the delays, the rule's dead
  time and its forms (``Q`` and κ(1)), so that two settings with the same forms (Theorem 2's rule at
  two values of d, which it does not read) share one entry; σ_max is keyed by (system, rule, b, h, d,
  delays, and η when κ is not proportional).  :func:`seed_rows` fills it from ``data/certificates/``.
- **A latest-wins solver** (:class:`LatestWins`): one solve at a time in one worker process started
  with ``spawn`` (a solve holds the GIL in cvxpy's compilation for seconds: in a thread it would
  slow every redraw; a forked child can hang on a lock of the parent's BLAS or numba threads); one
  pending request per kind (certificate, σ_max, design), a newer one replacing it.  A solve already
  running is one call into the solver and cannot be interrupted: it is abandoned, and its result,
  valid for its own setting, goes into the cache but is not shown (it arrives for a stale key).
- **Design from a target** (:meth:`Method.design`): the certified (σ, η) with the fewest broadcasts
  for a target on the ultimate disagreement, by the trade-off machinery of ``make certify``
  (``tradeoff_tables``) or read from its ``tradeoff.csv`` for the paper's example.
"""

from __future__ import annotations

import concurrent.futures
import csv
import hashlib
import importlib
import math
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ._validate import PetlabValueError

__all__ = ["NOT_COVERED", "CERTIFYING", "Request", "Outcome", "SigmaOutcome", "Design", "Method", "LatestWins",
           "Certifier", "seed_rows", "tables_module", "RELATIVE_MODELS", "with_delays"]

#: The status of a setting the certificate method refuses (its message says why).
NOT_COVERED = "not covered"
#: What the explorer says while the certificate of its setting is being computed.
CERTIFYING = "certifying…"
#: The relative rule with the paper's models, as the explorer offers it: the η control sets its ``eta`` option
#: (the table's rule ``relative``).
RELATIVE_MODELS = "relative:models=1"
#: κ(η) = η κ(1) is accepted within this relative round-off (the forms are built by the same code at both η).
KAPPA_RTOL = 1e-12
#: Kinds of job, in the order the solver takes them.
KINDS = ("certificate", "sigma_max", "design")


def tables_module():
    """The tables of ``make certify`` (:mod:`petlab.products.certificate_tables`: ``rule_strategy``,
    ``tradeoff_tables``, ``TARGETS``), imported lazily, and here only."""
    return importlib.import_module("petlab.products.certificate_tables")


def rule_spec(rule: str, eta: float) -> str:
    """The strategy the explorer simulates for its rule at η (the relative rule with models takes η as its option)."""
    if rule == RELATIVE_MODELS:
        return tables_module().rule_strategy("relative", eta)
    return rule


def delays_key(cfg) -> tuple | None:
    """The hashable description of a configuration's ``[delays]`` in a :class:`Request` (None: no delays)."""
    if cfg.delay_bound == 0:
        return None
    return (None if cfg.delay_set is None else tuple(cfg.delay_set), cfg.delay_fixed, cfg.delay_mode)


def with_delays(cfg, rule: str, eta: float, sigma: float) -> "Request":
    """The :class:`Request` of ``rule`` at σ and η on ``cfg``'s b, h, d and delays."""
    key = delays_key(cfg)
    return Request(rule, float(sigma), float(eta), float(cfg.b), float(cfg.sampling_period),
                   float(cfg.delay_bound), delays=key, model=None if key is None else cfg.delay_model())


def table_rule(rule: str) -> str | None:
    """The rule's name in the tables of ``make certify`` (None: they do not have it)."""
    name = "relative" if rule == RELATIVE_MODELS else rule
    return name if name in tables_module().RULES else None


@dataclass(frozen=True)
class Request:
    """A setting of the explorer to certify: the rule as simulated, σ, η, b, h, d and the delays.

    ``delays`` is None (no delays) or a hashable description ``(delay_set, delay_fixed, delay_mode)``
    of the configuration's ``[delays]``; ``model`` is the delay model passed to the method.
    """

    rule: str
    sigma: float
    eta: float
    b: float
    h: float
    d: float
    delays: tuple | None = None
    model: object = field(default=None, compare=False, hash=False, repr=False)

    @property
    def spec(self) -> str:
        return rule_spec(self.rule, self.eta)


@dataclass(frozen=True)
class Outcome:
    """A certificate's answer for one setting (plain numbers, from ``Certificate.summary()``).

    ``source`` is ``solved`` (by the method), ``table`` (seeded from ``data/certificates``) or
    ``rescaled`` (from another η, the same certificate with c scaled).
    """

    status: str
    message: str
    eta: float
    V_inf: float | None = None
    pair_bound: float | None = None
    intersample_bound: float | None = None
    rate: float | None = None
    solves: int = 0
    solve_s: float = 0.0
    source: str = "solved"

    @property
    def certified(self) -> bool:
        return self.status == "certified"

    @property
    def ultimate(self) -> float | None:
        """The certified ultimate bound on ``max_ij ‖x_i(t) − x_j(t)‖`` (between samples included), or None."""
        return math.sqrt(self.intersample_bound) if self.certified and self.intersample_bound is not None else None

    def at_eta(self, eta: float) -> "Outcome":
        """The same certificate at another η: V_inf and the squared bounds times η/η₀ (κ ∝ η, checked by the caller).

        The LMIs, P and the multipliers do not involve κ; ``c = max_S(Σ_{i∉S} τ_{S,i}κ_i − Σ_{i∈S} τ_{S,i}κ_i)``
        scales with κ, and ``V_inf = c/(1 − λ)`` and ``‖x_i − x_j‖² ≤ factor · V_inf`` with it.
        """
        if eta == self.eta:
            return self
        if not self.certified:
            return replace(self, eta=eta, source="rescaled")
        if self.eta == 0:
            raise PetlabValueError("a certificate at η = 0 cannot be rescaled to η > 0 (its c is 0 whatever the κ)")
        f = eta / self.eta
        return replace(self, eta=eta, V_inf=_times(self.V_inf, f), pair_bound=_times(self.pair_bound, f),
                       intersample_bound=self.intersample_bound * f, source="rescaled",
                       message=_rescaled_message(self, eta))


def _times(v, f):
    return None if v is None else v * f


def _rescaled_message(o: Outcome, eta: float) -> str:
    f = eta / o.eta
    return (f"certified (the certificate at η = {o.eta:.4g}, c scaled by η: κ ∝ η): ultimate max ‖x_i − x_j‖ ≤ "
            f"{math.sqrt(o.intersample_bound * f):.4g} (between samples included)")


@dataclass(frozen=True)
class SigmaOutcome:
    """σ_max of a rule at h (:func:`petlab.max_sigma`): ``sigma_max`` (None: no σ certified), ``bracket_high``
    (the smallest σ found without a certificate, or the end of the range), or ``not covered``."""

    status: str
    message: str
    sigma_max: float | None = None
    bracket_high: float | None = None  # None: not known (a row of the tables, which keep σ_max only)
    solve_s: float = 0.0
    source: str = "solved"


@dataclass(frozen=True)
class Design:
    """The certified (σ, η) with the fewest broadcasts for a target D on the ultimate disagreement.

    ``status`` is ``found``, ``none`` (no certified candidate meets D) or ``not covered``; ``bound``
    the certified ultimate ``max_ij ‖x_i − x_j‖`` at (σ, η); ``broadcasts`` their median over the
    machinery's seeds, without delays (the certificate's loop).
    """

    status: str
    message: str
    target: float
    rule: str
    sigma: float | None = None
    eta: float | None = None
    bound: float | None = None
    broadcasts: float | None = None
    source: str = "solved"


def _fingerprint(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=float))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:24]


def system_fingerprint(system) -> str:
    """What identifies a system for the certificate: A, B, the graph's adjacency, P, α and c."""
    return _fingerprint(system.dynamics.A, system.dynamics.B, system.graph.adjacency, system.P,
                        [float(system.alpha), float(system.c)])


# ------------------------------------------------------------------------------------------------
# the adapter: the only calls into the certificate method
# ------------------------------------------------------------------------------------------------
class Method:
    """The certificate method for one system: forms, certify, max_sigma, design (the adapter).

    The calls that solve (:meth:`certify`, :meth:`max_sigma`, :meth:`design`) run in the worker
    process; :meth:`scaling` and :meth:`keys` run in the explorer's process (milliseconds).
    """

    def __init__(self, system):
        self.system = system
        self.fingerprint = system_fingerprint(system)
        self._loops = {}
        self._forms = {}

    def __getstate__(self):  # what the worker process needs (the loops are rebuilt there)
        return {"system": self.system, "fingerprint": self.fingerprint}

    def __setstate__(self, state):
        self.__dict__.update(state, _loops={}, _forms={})

    # -- in the explorer's process ---------------------------------------------------------------
    def _forms_at(self, req: Request, eta: float):
        import petlab

        key = (req.rule, req.sigma, eta, req.b, req.h, req.d)
        if key not in self._forms:
            if req.h not in self._loops:
                self._loops[req.h] = petlab.certificates.lifted_loop(self.system, req.h)
            if len(self._forms) > 512:
                self._forms.clear()
            self._forms[key] = petlab.certificates.trigger_forms(
                self._loops[req.h], rule_spec(req.rule, eta), sigma=req.sigma, eta=eta, b=req.b, delay_bound=req.d)
        return self._forms[key]

    def scaling(self, req: Request):
        """``(proportional, forms at η = 1)``: whether the rule's κ is η·κ(1) with the same Q (from its own forms).

        Raises PetlabValueError when the method does not cover the rule (held values, norms, …).
        """
        f = self._forms_at(req, req.eta)
        unit = self._forms_at(req, 1.0)
        same_q = f.Q.shape == unit.Q.shape and np.array_equal(f.Q, unit.Q)
        kappa_scaled = np.allclose(f.kappa, req.eta * unit.kappa, rtol=KAPPA_RTOL, atol=0.0)
        return bool(same_q and kappa_scaled), unit

    def certificate_key(self, req: Request) -> tuple:
        """``(key, proportional)``: what determines the certificate of ``req``, and whether κ ∝ η.

        Raises PetlabValueError when the method does not cover the rule.
        """
        proportional, unit = self.scaling(req)
        base = (self.fingerprint, req.h, req.delays, int(unit.rule.dead_time), _fingerprint(unit.Q))
        if proportional:
            return (*base, "κ(1)", _fingerprint(unit.kappa)), True
        return (*base, "η", req.eta, _fingerprint(self._forms_at(req, req.eta).kappa)), False

    def sigma_key(self, req: Request, proportional: bool) -> tuple:
        """What determines σ_max: the rule, b, h, d, the delays (and η unless κ ∝ η)."""
        return (self.fingerprint, req.rule, req.b, req.h, req.d, req.delays) + (() if proportional else (req.eta,))

    # -- in the worker process --------------------------------------------------------------------
    def certify(self, req: Request) -> Outcome:
        """``petlab.certify`` at the request's setting, as an :class:`Outcome` (``not covered``: the method's reason)."""
        import petlab

        try:
            cert = petlab.certify(self.system, req.spec, sampling_period=req.h, sigma=req.sigma, eta=req.eta, b=req.b,
                                  delay_bound=req.d, delays=req.model)
        except PetlabValueError as exc:
            return Outcome(NOT_COVERED, _one_line(exc), eta=req.eta)
        s = cert.summary()
        return Outcome(s["status"], s["message"], eta=req.eta, V_inf=s["V_inf"], pair_bound=s["pair_bound"],
                       intersample_bound=s["intersample_bound"], rate=s["rate"], solves=s["solves"],
                       solve_s=s["solve_s"])

    def max_sigma(self, req: Request, sigma_hi: float | None = None, tol: float = 1e-2) -> SigmaOutcome:
        """``petlab.max_sigma`` for the request's rule at h: σ in (0, ``sigma_hi``), by default with no upper end
        (the bracket grows from 0.5, as in ``make certify``; the LMIs do not need σ < 1)."""
        import petlab

        try:
            s = petlab.max_sigma(self.system, req.spec, sampling_period=req.h, eta=req.eta, b=req.b,
                                 delay_bound=req.d, delays=req.model, sigma_hi=sigma_hi, tol=tol)
        except PetlabValueError as exc:
            return SigmaOutcome(NOT_COVERED, _one_line(exc))
        if s.sigma_max is None:
            where = f"in (0, {sigma_hi:g})" if sigma_hi is not None else f"down to {s.bracket[1]:.4g}"
            return SigmaOutcome("none", f"no σ {where} has a certificate ({s.certificate.status})",
                                bracket_high=float(s.bracket[1]), solve_s=s.solve_s)
        return SigmaOutcome("found", f"σ_max {s.sigma_max:.4g} (no certificate at {s.bracket[1]:.4g})",
                            sigma_max=float(s.sigma_max), bracket_high=float(s.bracket[1]), solve_s=s.solve_s)

    def design(self, cfg, req: Request, target: float, sigma_max: float | None) -> Design:
        """The certified (σ, η) with the fewest broadcasts for ``target``: ``tradeoff_tables`` of ``make certify``.

        The machinery takes σ on fractions of σ_max (solved here when not given), certifies η for the
        target and simulates every candidate on ``cfg`` (its x0, horizon and delays) over its seeds.
        """
        import pandas as pd

        tables = tables_module()
        rule, name = req.rule, table_rule(req.rule)
        if name is None:
            return Design(NOT_COVERED, _NO_TRADEOFF, target=target, rule=rule)
        if sigma_max is None:
            s = self.max_sigma(replace(req, delays=None, model=None))  # the trade-off's loop has no delays
            if s.status != "found":
                return Design("none", f"no σ has a certificate: {s.message}", target=target, rule=rule)
            sigma_max = s.sigma_max
        table = pd.DataFrame([{"rule": name, "case": "sigma_max", "status": "certified", "delays": "none",
                               "sigma_max": sigma_max}])
        _, best = tables.tradeoff_tables(table, cfg, rules=(name,), targets=(float(target),))
        if best.empty:
            return Design("none", f"no certified (σ, η) meets D = {target:g}", target=target, rule=rule)
        return _design_of(best.iloc[0], rule, target)


def _design_of(row, rule: str, target: float, source: str = "solved") -> Design:
    sigma, eta, bound, n = (float(row[k]) for k in ("sigma", "eta", "ultimate_disagreement", "broadcasts_median"))
    return Design("found", f"σ = {sigma:.4g}, η = {eta:.4g}: certified ultimate max ‖x_i − x_j‖ ≤ {bound:.3g}, "
                  f"{n:.0f} broadcasts (median over the seeds, without delays)", target=target, rule=rule,
                  sigma=sigma, eta=eta, bound=bound, broadcasts=n, source=source)


_NO_TRADEOFF = ("the trade-off of make certify covers the rules relative (with the paper's models), theorem2 and "
                "theorem3-state")


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def _run_job(job):
    """A job in the worker process: ``(kind, method, args)`` → the method's answer."""
    kind, method, args = job
    return {"certificate": method.certify, "sigma_max": method.max_sigma, "design": method.design}[kind](*args)


# ------------------------------------------------------------------------------------------------
# seeds: the committed tables of make certify
# ------------------------------------------------------------------------------------------------
def seed_rows(folder) -> dict:
    """The rows of ``certificates.csv``, ``tradeoff.csv`` and ``certificates_delays.csv`` in ``folder``
    (``data/certificates/``), as dicts.

    The one function that reads them for the explorer (``csv``, no pandas: it runs before the first
    solve).  A row's rule is its ``rule`` column at the row's η (:func:`rule_spec`; the ``strategy``
    column holds the same spec, with the dead time in the rows with delays).  Missing files give empty lists.  The wall times
    live apart from the results, in ``timings.csv`` (``table, row, solve_s, attack_s``); they are joined
    back here, as :func:`petlab.products.certificate_tables.read_certificates` does (empty when absent).
    """
    def rows(name):
        path = Path(folder) / f"{name}.csv"
        if not path.is_file():
            return []
        with open(path, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))

    times = {}
    for t in rows("timings"):
        times[(t["table"], t["row"])] = t
    out = {}
    for name in ("certificates", "tradeoff", "certificates_delays"):
        out[name] = [{"solve_s": "", "attack_s": "", **r, **{k: v for k, v in times.get((name, str(i)), {}).items()
                                                            if k in ("solve_s", "attack_s")}}
                     for i, r in enumerate(rows(name))]
    return out


def _num(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(x) else x


def _explorer_rule(table_name: str) -> str:
    return RELATIVE_MODELS if table_name == "relative" else table_name


# ------------------------------------------------------------------------------------------------
# the latest-wins solver
# ------------------------------------------------------------------------------------------------
class LatestWins:
    """One job at a time, one pending job per kind (a newer one replaces it), results to a callback.

    Parameters
    ----------
    start : callable
        ``start(job) -> concurrent.futures.Future`` (the worker process's ``submit``).
    done : callable
        ``done(kind, key, result_or_exception)``, called from the dispatcher thread.

    ``started`` lists ``(kind, key)`` of every job given to the worker, ``replaced`` counts pending
    jobs a newer request replaced, ``running`` is the ``(kind, key)`` in the worker (None: idle).
    """

    def __init__(self, start, done):
        self._start, self._done = start, done
        self._pending = {}
        self._cv = threading.Condition()
        self.started, self.replaced, self.running = [], 0, None
        self._delivering = None  # the (kind, key) whose result is being handed over (no longer running)
        self._closed = False
        self._thread = threading.Thread(target=self._loop, daemon=True, name="petlab-certifier")
        self._thread.start()

    def submit(self, kind: str, key, job) -> None:
        """Ask for ``job`` (its result is for ``key``); a pending job of the same kind is replaced."""
        with self._cv:
            if (kind, key) in (self.running, self._delivering) or self._pending.get(kind, (None,))[0] == key:
                return
            if kind in self._pending:
                self.replaced += 1
            self._pending[kind] = (key, job)
            self._cv.notify_all()

    def cancel(self, kind: str | None = None) -> None:
        """Drop the pending job (of ``kind``, or all); a running one finishes and is cached, not shown."""
        with self._cv:
            for k in [kind] if kind else list(self._pending):
                self._pending.pop(k, None)

    def pending(self, kind: str):
        with self._cv:
            return self._pending.get(kind, (None,))[0]

    def _idle(self) -> bool:
        return self.running is None and self._delivering is None and not self._pending

    def idle(self) -> bool:
        with self._cv:
            return self._idle()

    def wait(self, timeout: float = 120.0) -> bool:
        """Block until no job runs, waits or is being handed over (True), or ``timeout`` seconds passed (False)."""
        with self._cv:
            return self._cv.wait_for(self._idle, timeout)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._pending.clear()
            self._cv.notify_all()

    def _loop(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._closed or self._pending)
                if self._closed:
                    return
                kind = next(k for k in KINDS if k in self._pending) if any(k in self._pending for k in KINDS) \
                    else next(iter(self._pending))
                key, job = self._pending.pop(kind)
                self.running = (kind, key)
                self.started.append((kind, key))
            try:
                result = self._start(job).result()
            except Exception as exc:  # the worker died or the job raised: reported to the callback
                result = exc
            # no longer running before the callback: the redraw it asks for reads ``running`` (a page that said
            # "running" after its answer was drawn waited for a redraw that never came)
            with self._cv:
                self.running, self._delivering = None, (kind, key)
            try:
                self._done(kind, key, result)
            finally:
                with self._cv:
                    self._delivering = None
                    self._cv.notify_all()


def _spawned_worker():
    """One worker process, spawned by :func:`petlab.parallel.process_pool` (never forked: this process has BLAS and
    numba threads)."""
    from .parallel import process_pool

    return process_pool(1, initializer=_ignore_interrupts)


def _ignore_interrupts() -> None:
    """The worker ignores SIGINT: interrupting a Jupyter kernel signals its process group, and a background solve
    is not what the reader interrupted (it is abandoned by the latest-wins queue instead)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ------------------------------------------------------------------------------------------------
# what the explorer holds
# ------------------------------------------------------------------------------------------------
class Certifier:
    """The explorer's certificates: lookups that never wait, solves in the background, the cache, the seeds.

    Parameters
    ----------
    system : MultiAgentSystem
    on_result : callable, optional
        Called (from the dispatcher thread) when a result arrives for the current setting.
    seeds : path or None
        A ``data/certificates`` folder; its rows enter the cache when the system is the paper's example.
    executor : concurrent.futures.Executor, optional
        Where jobs run (default: one spawned process, started at the first job).
    """

    def __init__(self, system, *, on_result=None, seeds=None, executor=None):
        self.method = Method(system)
        self.on_result = on_result
        self.certificates, self.sigmas, self.designs = {}, {}, {}
        self._executor = executor
        self._lock = threading.Lock()
        self._current = {}
        self.queue = LatestWins(self._start, self._arrived)
        self.seeded = self._seed(seeds) if seeds is not None else 0

    @property
    def started(self) -> list:
        """``(kind, key)`` of every job given to the worker (what a test counts)."""
        return self.queue.started

    def _start(self, job):
        if self._executor is None:
            self._executor = _spawned_worker()
        return self._executor.submit(_run_job, job)

    def close(self) -> None:
        self.queue.close()
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)

    # -- lookups (the redraw's side: never a solve) ---------------------------------------------
    def certificate(self, req: Request) -> Outcome | None:
        """The outcome for ``req`` now (None: not known yet; a solve is then asked for, latest wins)."""
        try:
            key, proportional = self.method.certificate_key(req)
        except PetlabValueError as exc:  # the rule itself is outside the method: no solve needed
            self._current["certificate"] = None
            return Outcome(NOT_COVERED, _one_line(exc), eta=req.eta)
        self._current["certificate"] = key
        hit = self.certificates.get(key)
        if hit is not None and proportional and hit.certified and hit.eta == 0 and req.eta != 0:
            hit = None  # c = 0 at η = 0 scales to nothing: solve at this η (the new answer replaces the entry)
        if hit is not None:
            return hit.at_eta(req.eta) if proportional else hit
        self.queue.submit("certificate", key, ("certificate", self.method, (req,)))
        return None

    def sigma_max(self, req: Request) -> SigmaOutcome | None:
        """σ_max for the rule of ``req`` at its h, b, d and delays (None: being searched)."""
        try:
            proportional, _ = self.method.scaling(req)
        except PetlabValueError as exc:
            self._current["sigma_max"] = None
            return SigmaOutcome(NOT_COVERED, _one_line(exc))
        key = self.method.sigma_key(req, proportional)
        self._current["sigma_max"] = key
        hit = self.sigmas.get(key)
        if hit is None:
            self.queue.submit("sigma_max", key, ("sigma_max", self.method, (req,)))
        return hit

    def design(self, cfg, req: Request, target: float, compute: bool = True) -> Design | None:
        """The design for ``target`` at the rule, h, b and d of ``req`` (None: being computed).

        With ``compute=False`` a design that is neither cached nor in the tables is not started (it costs
        a σ_max search and a dozen solves and simulations): its status is then ``ask``.
        """
        key = (self.method.fingerprint, req.rule, req.b, req.h, req.d, float(target))
        self._current["design"] = key
        hit = self.designs.get(key)
        if hit is None:
            hit = self._table_design(req, target)
        if hit is not None:
            return hit
        if table_rule(req.rule) is None:
            return Design(NOT_COVERED, _NO_TRADEOFF, target=target, rule=req.rule)
        free = replace(req, delays=None, model=None)  # the trade-off certifies the loop without delays
        try:
            proportional, _ = self.method.scaling(free)
        except PetlabValueError as exc:
            return Design(NOT_COVERED, _one_line(exc), target=target, rule=req.rule)
        if not compute:
            return Design("ask", "move the target to compute it (a σ_max search, a dozen solves and simulations)",
                          target=target, rule=req.rule)
        smax = self.sigmas.get(self.method.sigma_key(free, proportional))
        smax = smax.sigma_max if smax is not None and smax.status == "found" else None
        self.queue.submit("design", key, ("design", self.method, (cfg, free, float(target), smax)))
        return None

    def _arrived(self, kind: str, key, result) -> None:
        if isinstance(result, concurrent.futures.BrokenExecutor):
            self._executor = None  # the worker died (killed, out of memory): the next job starts a new one
        if isinstance(result, Exception):
            result = _failed(kind, key, result)
        store = {"certificate": self.certificates, "sigma_max": self.sigmas, "design": self.designs}[kind]
        store[key] = result
        if self._current.get(kind) == key and self.on_result is not None:  # a stale key is cached, not shown
            self.on_result(kind, result)

    # -- seeds -----------------------------------------------------------------------------------
    def _seed(self, folder) -> int:
        """Enter the rows of ``folder`` for the paper's example (its system, the table's h, b, d and η)."""
        from .config import load_paper_example

        paper = load_paper_example()
        if system_fingerprint(paper.system()) != self.method.fingerprint:
            return 0
        rows = seed_rows(folder)
        self._tradeoff = [r for r in rows["tradeoff"] if r.get("delays") == "none"]
        self._paper = paper
        n = 0
        for r in self._tradeoff:  # the trade-off's chosen certificates (no pair bound at the samples in that table)
            req = Request(_explorer_rule(r["rule"]), float(r["sigma"]), float(r["eta"]), paper.b,
                          paper.sampling_period, paper.delay_bound)
            ud = _num(r["ultimate_disagreement"])
            try:
                key, _ = self.method.certificate_key(req)
            except PetlabValueError:
                continue
            self.certificates[key] = Outcome(r["status"], f"{r['status']} (make certify's trade-off)", eta=req.eta,
                                             V_inf=_num(r["V_inf"]), intersample_bound=None if ud is None else ud * ud,
                                             rate=_num(r["rate"]), solve_s=float(r["solve_s"] or 0), source="table")
            n += 1
        for r in rows["certificates"]:
            if r.get("delays") != "none" or r.get("case") != "paper":
                continue  # the σ_max rows are searched at the table's d; the delayed rows use a dead time
            req = Request(_explorer_rule(r["rule"]), float(r["sigma"]), float(r["eta"]), float(r["b"]),
                          float(r["sampling_period"]), float(r["delay_bound"]))
            try:
                key, _ = self.method.certificate_key(req)
            except PetlabValueError:
                continue
            self.certificates[key] = _row_outcome(r, req.eta)
            n += 1
        n += self._seed_delayed(rows["certificates_delays"], paper)
        return n

    def _seed_delayed(self, rows, paper) -> int:
        """The four agents with the paper's delays (``certificates_delays.csv``, delays ``paper``): the certificate
        of each rule with its dead time at the table's σ and η, and its σ_max with these delays."""
        n = 0
        for r in rows:
            if r.get("delays") != "paper" or r["rule"] == "relative":
                continue  # the relative rule's spec carries η (the explorer's relative:models=1 takes it from η)
            req = with_delays(paper, r["strategy"], float(r["eta"]), float(r["sigma"]))
            try:
                key, proportional = self.method.certificate_key(req)
            except PetlabValueError:
                continue
            self.certificates[key] = _row_outcome(r, req.eta)
            smax = _num(r.get("sigma_max_with_delays"))
            if smax is not None:
                self.sigmas[self.method.sigma_key(req, proportional)] = SigmaOutcome(
                    "found", f"σ_max {smax:.4g} with these delays (make certify's search)", sigma_max=smax,
                    source="table")
            n += 1
        return n

    def _table_design(self, req: Request, target: float) -> Design | None:
        """The row of ``tradeoff.csv`` for the rule and target, when its certificate is the one at the current h, b, d."""
        name = table_rule(req.rule)
        for r in getattr(self, "_tradeoff", ()):
            if r["rule"] != name or float(r["target"]) != float(target):
                continue
            paper = self._paper
            sigma, eta = float(r["sigma"]), float(r["eta"])
            at_table = Request(req.rule, sigma, eta, paper.b, paper.sampling_period, paper.delay_bound)
            here = Request(req.rule, sigma, eta, req.b, req.h, req.d)
            try:  # the same forms at the table's d and the current one (and the same h, b): the same certificate
                same = self.method.certificate_key(at_table)[0] == self.method.certificate_key(here)[0]
            except PetlabValueError:
                return None
            return _design_of(r, req.rule, target, source="table") if same else None
        return None


def _row_outcome(r: dict, eta: float) -> Outcome:
    """A row of ``certificates.csv`` or ``certificates_delays.csv`` as an :class:`Outcome` (source ``table``)."""
    return Outcome(r["status"], r["message"], eta=eta, V_inf=_num(r["V_inf"]), pair_bound=_num(r["pair_bound"]),
                   intersample_bound=_num(r["intersample_bound"]), rate=_num(r["rate"]),
                   solves=int(float(r["solves"] or 0)), solve_s=float(r["solve_s"] or 0), source="table")


def _failed(kind: str, key, exc: Exception):
    msg = f"the {kind.replace('_', ' ')} job failed: {type(exc).__name__}: {_one_line(exc)}"
    if kind == "certificate":
        return Outcome("inconclusive", msg, eta=float("nan"))
    if kind == "sigma_max":
        return SigmaOutcome("inconclusive", msg)
    return Design("inconclusive", msg, target=float("nan"), rule="")
