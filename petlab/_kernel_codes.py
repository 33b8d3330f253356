"""The stepping kernel's status codes, constants and argument groups, in one place for :mod:`petlab.kernel` and
:mod:`petlab._jit` (the compiled functions), so that neither imports the other for them.

The compiled :func:`petlab._jit.run_one` takes its arrays in named groups (numba compiles a field of a
named tuple to a struct load: no cost per access); the driver (:mod:`petlab.simulate`) builds them.
"""

from collections import namedtuple

__all__ = ["DONE", "NEED_DRAWS", "NEED_SPACE", "NONFINITE_STATE", "NONFINITE_TRIGGER", "PAUSED",
           "EXACT_DISAGREEMENT_N", "REFRESH_EVERY", "RunLimits", "Model", "Topology", "Terms", "Rule", "Channels",
           "Draws", "State", "STATE_ORDER", "Record"]

#: Why a call of the kernel returned: finished, out of draws, out of buffer space, a non-finite state or
#: trigger value, paused by the driver.
DONE, NEED_DRAWS, NEED_SPACE, NONFINITE_STATE, NONFINITE_TRIGGER, PAUSED = 0, 1, 2, 3, 4, 5
#: Above this many agents the disagreement is evaluated every ``dis_every``-th instant only.
EXACT_DISAGREEMENT_N = 64
#: Every this many instants the kernel forms the sums Σ_j a_ij y_ji afresh from the models.
REFRESH_EVERY = 64

#: Fixed over a call: the last instant ``steps`` (instants 0 … steps), the first instant of the tail maximum,
#: and the stride of the disagreement's evaluation (1 up to :data:`EXACT_DISAGREEMENT_N` agents).
RunLimits = namedtuple("RunLimits", "steps tail_start dis_every")
#: The loop's matrices: ``G = e^{Ah}`` and ``Γ`` (eq:models), ``K = c₁F`` (eq:newinputs), the models' ``M`` (G, or
#: I for ZOH), the table ``Mpow[k] = M^k`` (eq:yij_prop), and whether M = I.
Model = namedtuple("Model", "G Gam K Mm Mpow model_identity")
#: The graph as arrays: each receiver's in-links (``in_ptr``/``in_lnk``, CSR), the links' weights a_ij, the
#: degrees, each sender's out-links (``out_ptr``/``out_lnk``), and each link's sender and receiver.
Topology = namedtuple("Topology", "in_ptr in_lnk w deg out_ptr out_lnk snd rcv")
#: One declared list of terms (:mod:`petlab.strategies`): kinds, vectors, matrices, coefficients per run and agent.
Terms = namedtuple("Terms", "kind vec mat coef")
#: The rule: δ_i, the threshold and the internal variable's forcing (each :data:`Terms`), the internal variable's
#: decay per run, whether every agent broadcasts at every instant, and the dead time (instants).
Rule = namedtuple("Rule", "delta threshold forcing xi_decay always dead")
#: The channels: one delay per broadcast (or one per receiver), the loss probability per run, the delay bound p
#: (instants), and the blackouts (0-based agent, first instant, first instant after).
Channels = namedtuple("Channels", "same_delay loss_q p_bound bo_agent bo_mu0 bo_mu1")
#: The per-run draw buffers the driver fills: delays (instants) and loss draws, each with its read position and length.
Draws = namedtuple("Draws", "dbuf dpos dlen lbuf lpos llen")
#: The kernel's state arrays, leading run axis (:func:`petlab.kernel.allocate_state`), in this order.
STATE_ORDER = ("x", "xprev", "ys", "ysprev", "yn", "aggprev", "aggbuf", "zbuf", "last_send", "bk_len", "bk_link",
               "bk_slot", "bk_sent", "bk_val", "inflight", "xi", "fire", "mus", "phases", "status", "info", "count",
               "last_ev", "min_gap", "n_lost", "n_above", "n_supp", "dfinal", "dmax", "dtail")
#: The state (:data:`STATE_ORDER`).
State = namedtuple("State", STATE_ORDER)
#: What a call records (:class:`petlab.results.Recording`): the stride ``every`` (0: none), the sampled states, V of
#: eq:LyapV and the disagreement, P of eq:LyapV, inputs, δ_i, thresholds, z_i, triggers, suppressed triggers, the
#: models, the event list and the message log (each with its length).
Record = namedtuple("Record", "every X VV DIS Pq U DEL THR Z TRIG SUPP YS YN ev ev_len msg msg_len")
