"""Certificates of practical consensus for the sampled, event-triggered scheme: S-procedure LMIs, verified and attacked.

The method (Heemels, Donkers & Teel 2013, extended to N agents, η > 0 and delays), one part a module:

* :mod:`~petlab.certificates.loops` — the exact sampled loop at the sampling instants, one linear map per
  transition, without delays (:func:`lifted_loop`) and with messages in flight (:func:`delayed_loop`);
* :mod:`~petlab.certificates.forms` — the rule's trigger as quadratic forms in the lifted state
  (:func:`trigger_forms`, from the same declared terms the kernel runs);
* :mod:`~petlab.certificates.modes` — the delays covered (:func:`delay_set`) and the modes and transitions
  of the loop with messages in flight (:func:`problem_size`);
* :mod:`~petlab.certificates.problems` and :mod:`~petlab.certificates.reduced` — the SDPs, one class per
  kind (one LMI per firing set, the reduced per-agent and local LMIs, one storage per mode with delays);
* :mod:`~petlab.certificates.decomposed` — with delays for N agents: a common disagreement storage plus per-agent
  clock-dependent terms, per-agent LMIs that imply every transition's (:mod:`~petlab.certificates.agents` cuts the
  loop into the agents' pieces, :mod:`~petlab.certificates.product` enumerates the network as the product of their
  automata for the re-check, :mod:`~petlab.certificates.lmi` builds and solves it with SDPA or Clarabel);
* :mod:`~petlab.certificates.verify` — the floating-point re-check of every inequality
  (:func:`verify_certificate`);
* :mod:`~petlab.certificates.search` — the rate search and the σ search (:func:`certify`, :func:`max_sigma`);
* :mod:`~petlab.certificates.attack` — simulations that try to break a certificate (:func:`attack_certificate`),
  with delays also under the sequences a beam search over the arrivals chooses (:mod:`~petlab.certificates.beam`);
* :mod:`~petlab.certificates.edge` — the empirical stability edge in σ beside σ_max (:func:`stability_edge`);
* :mod:`~petlab.certificates.symmetry` — the mirror symmetry of a path or a ring;
* :mod:`~petlab.certificates.certificate` — the outcome (:class:`Certificate`, :class:`DelayedCertificate`);
* :mod:`~petlab.certificates.sdp` — the margins and the one solve-and-status helper.

``petlab.certify`` and ``petlab.max_sigma`` are the entry points; the rest is here.  "Infeasible" means the
LMIs have no solution for any rate ≥ :data:`RATE_FLOOR` (this method cannot certify the rule; it is not a
proof of divergence); "inconclusive" means the solver failed or its answer did not pass the re-check.

Examples
--------
>>> import petlab
>>> system = petlab.load_paper_example().system()
>>> cert = petlab.certify(system, "theorem2", sampling_period=0.002, sigma=0.05, eta=1.0, rate=0.1)
>>> cert.certified, petlab.certificates.verify_certificate(cert).ok
(True, True)
"""

from .attack import AttackReport, attack_certificate, attack_delayed
from .beam import BEAM_STEPS, BEAM_WIDTH, BeamPath, beam_search, path_delays
from .certificate import Certificate, DelayedCertificate, intersample_factor
from .decomposed import GLOBAL_LIMIT, SAMPLED_TRANSITIONS, Decomposed, DecomposedCertificate
from .edge import EDGE_CAP, EDGE_FLOOR, EDGE_GROWTH, StabilityEdge, is_bounded, stability_edge, steady_disagreement
from .forms import LIFTED_VECTORS, TriggerForms, delayed_trigger_forms, trigger_forms
from .lmi import LMI_BACKENDS, lmi_backend, sdpa_available
from .loops import DelayedLoop, LiftedLoop, Loop, LoopTrace, Replay, delayed_loop, lifted_loop
from .modes import AgentModes, DelaySet, LocalTransition, Transition, agent_modes, delay_set, problem_size
from .problems import MAX_LMIS, Delayed, FiringSets, Problem
from .reduced import LOCAL_BANDWIDTH, LOCAL_SOLVER_MARGIN, VERIFY_ALL_MAX_N, Local, PerAgent
from .sdp import (
                  C_ROUND_UP,
                  INTERSAMPLE_POINTS,
                  RATE_FLOOR,
                  RATE_START,
                  SEARCH_RTOL,
                  SIGMA_FLOOR,
                  SOLVER_MARGIN,
                  SOLVER_OPTIONS,
                  SOLVERS,
                  STATUSES,
                  VERIFY_RTOL,
)
from .search import (
                  DECOMPOSED_LOCAL_MAX_N,
                  METHODS,
                  REGIONS,
                  SIGMA_CAP,
                  SIGMA_GROWTH,
                  WALK_STEP,
                  SigmaSearch,
                  certify,
                  certify_delayed,
                  max_sigma,
                  search_rate,
                  sigma_search,
)
from .verify import Verification, verify_certificate

__all__ = [
    # entry points and outcomes
    "certify", "max_sigma", "certify_delayed", "Certificate", "DelayedCertificate", "SigmaSearch",
    "verify_certificate", "Verification", "attack_certificate", "attack_delayed", "AttackReport",
    # the loop and the rule
    "Loop", "LiftedLoop", "DelayedLoop", "lifted_loop", "delayed_loop", "LoopTrace", "Replay", "TriggerForms",
    "trigger_forms", "delayed_trigger_forms", "DelaySet", "delay_set", "problem_size", "Transition",
    # the problem kinds and the searches
    "Problem", "FiringSets", "PerAgent", "Local", "Delayed", "Decomposed", "DecomposedCertificate", "search_rate",
    "sigma_search", "intersample_factor", "AgentModes", "LocalTransition", "agent_modes", "lmi_backend",
    "sdpa_available",
    # the attack's optimised delay sequences and the empirical edge
    "beam_search", "BeamPath", "path_delays", "stability_edge", "StabilityEdge", "is_bounded", "steady_disagreement",
    # numbers
    "RATE_FLOOR", "RATE_START", "SEARCH_RTOL", "SIGMA_FLOOR", "SOLVER_MARGIN", "SOLVER_OPTIONS", "SOLVERS",
    "VERIFY_RTOL", "C_ROUND_UP", "INTERSAMPLE_POINTS", "STATUSES", "REGIONS", "MAX_LMIS", "VERIFY_ALL_MAX_N",
    "LOCAL_BANDWIDTH", "LOCAL_SOLVER_MARGIN", "LIFTED_VECTORS", "METHODS", "LMI_BACKENDS", "GLOBAL_LIMIT",
    "SAMPLED_TRANSITIONS", "DECOMPOSED_LOCAL_MAX_N", "SIGMA_GROWTH", "SIGMA_CAP", "WALK_STEP", "BEAM_STEPS", "BEAM_WIDTH",
    "EDGE_GROWTH", "EDGE_FLOOR", "EDGE_CAP",
]
