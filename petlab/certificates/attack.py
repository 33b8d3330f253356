"""The attack: simulations of the fast kernel that try to break a certificate's envelope and its pairwise bounds.

One scaffold serves every kind: the certificate supplies the storage of the first instant (whose worst
directions give the initial states) and the delay sequences it covers (:meth:`Certificate.attack_sequences`; without
delays one, with delays the longest, the shortest, alternating and random ones); every run is checked
against the envelope at every instant (:meth:`Certificate.storage_trace`) and every pairwise
``‖x_i − x_j‖²`` against the certified factor times the envelope, at the samples and between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import PetlabTypeError, as_int

__all__ = ["AttackReport", "attack_certificate", "attack_delayed"]

#: Runs simulated in one call of the kernel.
BATCH = 16


@dataclass(eq=False)
class AttackReport:
    """Simulations that try to break a certificate (:func:`attack_certificate`).

    Attributes
    ----------
    runs : int
        Simulated runs.
    steps : int
        Sampling periods per run.
    max_ratio : float
        Largest ``V(ξ_μ) / envelope`` over every run and instant μ ≥ 2 (≤ 1: the envelope held).
    max_pair_ratio : float
        Largest ``‖x_i − x_j‖² / (factor(τ)·envelope)`` over pairs, runs, instants and the
        points between samples.
    worst : dict
        The run and instant of ``max_ratio`` (delay sequence, initial state kind, size, μ).
    held : bool
        Both ratios ≤ 1 + 1e-9 (rounding).
    beam_ratio : float or None
        The largest ``V/envelope`` of the runs whose delay sequence the beam search chose (None: none).
    """

    runs: int
    steps: int
    max_ratio: float
    max_pair_ratio: float
    worst: dict
    held: bool
    beam_ratio: float | None = None


def _initial_states(cert, runs: int, seed: int) -> list:
    """(kind, x̃(0)) pairs: the eigenvectors of the first storage's disagreement block (both signs), then random."""
    nx = cert.loop.nx
    w, v = np.linalg.eigh(cert.start_storage()[:nx, :nx])
    rng = np.random.default_rng(seed)
    out = [(f"eig{k}", v[:, k]) for k in range(nx)] + [(f"-eig{k}", -v[:, k]) for k in range(nx)]
    while len(out) < runs:
        out.append(("random", rng.normal(size=nx)))
    return out[:runs]


def _pair_ratio(res, env, factor: float, flows, factors, steps: int) -> float:
    """Largest ``‖x_i − x_j‖² / (factor · envelope)`` at the samples and between them (exact flow)."""
    xprev, u = res.x[:-1], res.u[:steps]
    d = xprev[:, :, None, :] - xprev[:, None, :, :]
    pair = np.max(np.sum(d * d, axis=-1), axis=(-1, -2))
    out = float(np.max(pair / (factor * env)))
    for (Phi, Gt), f in zip(flows, factors):  # x(t_{μ−1} + τ) = e^{Aτ} x(t_{μ−1}) + Γ(τ) u(t_{μ−1})
        xs = xprev @ Phi.T + u @ Gt.T
        d = xs[:, :, None, :] - xs[:, None, :, :]
        pair = np.max(np.sum(d * d, axis=-1), axis=(-1, -2))
        out = max(out, float(np.max(pair / (f * env))))
    return out


def attack_certificate(cert, *, runs: int = 48, steps: int | None = None, seed: int = 0,
                       sizes=(1e-2, 1.0, 1e2), substeps: int = 8, seeds: int = 6, beam: int = 0) -> AttackReport:
    """Try to break a certificate by simulation: V under the envelope at every instant, pairs between samples.

    Runs of the fast kernel (:func:`petlab.simulate_batch`, the rule and parameters of the certificate;
    a certificate with η = 0 is simulated with η = 1e-300, as the simulator needs η > 0) from initial
    disagreements along the eigenvectors of the first storage's disagreement block (both signs) and random
    directions, each scaled to ``V(ξ_1) = size · V_inf`` (``size · 1`` when ``V_inf = 0``) for every size,
    under every delay sequence of :meth:`Certificate.attack_sequences`.  At every instant μ ≥ 1, ``V(ξ_μ)`` is compared
    with ``λ^{μ−1} V(ξ_1) + (1 − λ^{μ−1}) V_inf``, and at the samples and ``substeps`` points between them
    every pairwise ``‖x_i − x_j‖²`` with the certified factor times the envelope.

    Parameters
    ----------
    cert : Certificate
        A certified certificate.
    runs : int
        Initial directions (each simulated at every size and under every delay sequence).
    steps : int, optional
        Sampling periods per run; default ``min(cert.ATTACK_STEPS, ⌈3/(h·rate)⌉)``.
    seed : int
        Seed of the random directions.
    sizes : sequence of float
        ``V(ξ_1)/V_inf`` of the initial states.
    substeps : int
        Points per period of the between-samples check.
    seeds : int
        Random delay sequences (with delays).
    beam : int
        With delays: the first ``beam`` directions at every size also run the delay sequence the beam search over
        the arrivals chose for them (:mod:`petlab.certificates.beam`; 0: none).

    Returns
    -------
    AttackReport
    """
    from ..simulate import simulate_batch
    from ..system import intersample_matrices
    from .certificate import Certificate

    if not isinstance(cert, Certificate):
        raise PetlabTypeError(f"cert must be a petlab.certificates.Certificate; got {type(cert).__name__}")
    cert.require_certified()
    runs, seed, beam = as_int("runs", runs, low=1), as_int("seed", seed, low=0), as_int("beam", beam, low=0)
    substeps, seeds = as_int("substeps", substeps, low=1), as_int("seeds", seeds, low=0)
    loop, h = cert.loop, cert.sampling_period
    if steps is None:
        steps = int(min(cert.ATTACK_STEPS, math.ceil(3.0 / (h * cert.rate))))
    steps = as_int("steps", steps, low=2)
    N, n, nx = loop.N, loop.n, loop.nx
    Wn = np.kron(loop.W, np.eye(n))
    Pxx = cert.start_storage()[:nx, :nx]
    unit = cert.V_inf if cert.V_inf > 0 else 1.0
    x0s, kinds, xts = [], [], []
    for size in sizes:
        for kind, d in _initial_states(cert, runs, seed):
            xt = d * math.sqrt(size * unit / float(d @ Pxx @ d))
            xts.append(xt)
            x0s.append((Wn @ xt).reshape(N, n))
            kinds.append((kind, size))
    chosen = [k * runs + q for k in range(len(sizes)) for q in range(min(beam, runs))]  # the beam's starts
    taus = np.linspace(0.0, h, substeps + 1)[1:-1]
    flows = [intersample_matrices(loop.system.A, loop.system.B, t) for t in taus]
    factors = cert.intersample_factors(taus)
    worst, max_pair, count, beam_worst = {"ratio": -np.inf}, 0.0, 0, -np.inf
    for name, model, s, only in cert.attack_sequences(seeds, starts=[xts[k] for k in chosen], beam=len(chosen)):
        which = list(range(len(x0s))) if only is None else [chosen[k] for k in only]
        for start in range(0, len(which), BATCH):
            xs = np.array([x0s[k] for k in which[start:start + BATCH]])
            ens = simulate_batch(loop.system, xs, sampling_period=h, horizon=steps * h, strategy=cert.rule,
                                 eta=max(cert.eta, 1e-300), sigma=cert.sigma, b=cert.b, delays=model,
                                 delay_bound=cert.delay_bound, seeds=[s] * len(xs), record="full",
                                 record_models=True, allow_unstable=True)
            for r in range(len(xs)):
                res = ens[r]
                count += 1
                _, V, env = cert.storage_trace(res)
                ratio, mu = cert.largest_ratio(V, env)
                kind, size = kinds[which[start + r]]
                if ratio > worst["ratio"]:
                    worst = {"ratio": ratio, "delays": name, "start": kind, "size": size, "mu": mu}
                if name.startswith("beam"):
                    beam_worst = max(beam_worst, ratio)
                max_pair = max(max_pair, _pair_ratio(res, env, cert.pair_factor.max(), flows, factors, steps))
    held = worst["ratio"] <= 1 + 1e-9 and max_pair <= 1 + 1e-9
    return AttackReport(runs=count, steps=steps, max_ratio=worst["ratio"], max_pair_ratio=max_pair, worst=worst,
                        held=bool(held), beam_ratio=float(beam_worst) if np.isfinite(beam_worst) else None)


def attack_delayed(cert, *, starts: int = 8, seeds: int = 6, steps: int | None = None, sizes=(1e-2, 1.0, 1e2),
                   substeps: int = 4, beam: int = 2) -> AttackReport:
    """:func:`attack_certificate` with the defaults of a certificate with delays (``starts`` directions, 4 substeps).

    Parameters
    ----------
    cert : DelayedCertificate
        A certified certificate.
    starts : int
        Initial directions.
    seeds : int
        Random delay sequences per initial state.
    steps : int, optional
        Sampling periods per run; default ``min(3000, ⌈3/(h·rate)⌉)``.
    sizes : sequence of float
        ``V(ξ_1)/V_inf``.
    substeps : int
        Points per period of the between-samples check.
    beam : int
        Directions per size whose delay sequence the beam search chooses.

    Returns
    -------
    AttackReport
    """
    return attack_certificate(cert, runs=starts, steps=steps, sizes=sizes, substeps=substeps, seeds=seeds, beam=beam)
