"""Message links, delays, losses and blackouts: what the stepping kernel is fed, in flat arrays.

``Links`` holds the graph as the kernel reads it: one row per directed edge (link) ``j → i``,
sorted by receiver then sender (:attr:`petlab.Graph.directed_edges`), with each receiver's
in-links contiguous (``in_ptr``) and each sender's out-links in increasing receiver order
(``out_ptr``/``out_lnk``), which is the order delays and losses are drawn in.

``DrawStreams`` are one run's seeded random streams: ``np.random.SeedSequence(seed).spawn(2)``
gives a delay stream and a loss stream.  The delay model is asked agent by agent in increasing
order within an instant, ``dmodel.draw_steps(i, receivers, μ, rng, h)`` (one delay per
broadcast in ``"same"`` mode, one per neighbour otherwise), and losses are one
``rng.random()`` per message.  For the built-in delay models the draws are made ahead in
blocks (``FixedDelay`` and ``NoDelay`` use no randomness; ``RandomDelay`` draws indices with
``integers``, whose block and one-by-one sequences are equal on this numpy: checked at run
time by :func:`block_draws_agree`); any other model is asked exactly when a broadcast needs it.
Either way a run's delays are the same sequence for the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._validate import PetlabValueError
from .delays import DelayModel, FixedDelay, NoDelay, RandomDelay, seconds_to_steps

__all__ = ["Links", "DrawStreams", "DrawBuffers", "blackout_arrays", "block_draws_agree"]

#: Draws made ahead per refill of a block-drawn stream.
BLOCK = 4096


@dataclass(frozen=True)
class Links:
    """The directed links of a graph in the kernel's layout (0-based agents)."""

    snd: np.ndarray  # (E2,) sender of each link
    rcv: np.ndarray  # (E2,) receiver
    w: np.ndarray  # (E2,) weight a_ij
    deg: np.ndarray  # (N,) weighted degree Σ_j a_ij
    in_ptr: np.ndarray  # (N+1,) in-links of receiver i: in_lnk[in_ptr[i]:in_ptr[i+1]]
    in_lnk: np.ndarray
    out_ptr: np.ndarray  # (N+1,) out-links of sender i, receivers ascending
    out_lnk: np.ndarray

    @classmethod
    def of(cls, graph) -> "Links":
        """The links of ``graph`` (kept on the graph: a Graph is immutable)."""
        links = graph.__dict__.get("_kernel_links")
        if links is None:
            links = graph.__dict__["_kernel_links"] = cls._build(graph)
        return links

    @classmethod
    def _build(cls, graph) -> "Links":
        snd, rcv = graph.directed_edges
        snd, rcv = np.asarray(snd, dtype=np.int64), np.asarray(rcv, dtype=np.int64)
        w = np.asarray(graph.edge_weights, dtype=float)
        N = graph.N
        in_ptr = np.r_[0, np.cumsum(np.bincount(rcv, minlength=N))].astype(np.int64)
        in_lnk = np.argsort(rcv, kind="stable").astype(np.int64)
        out_lnk = np.lexsort((rcv, snd)).astype(np.int64)
        out_ptr = np.r_[0, np.cumsum(np.bincount(snd, minlength=N))].astype(np.int64)
        deg = np.bincount(rcv, weights=w, minlength=N).astype(float)
        return cls(snd, rcv, w, deg, in_ptr, in_lnk, out_ptr, out_lnk)

    @property
    def E2(self) -> int:
        return len(self.snd)

    def out_degree(self, i: int) -> int:
        return int(self.out_ptr[i + 1] - self.out_ptr[i])

    def receivers(self, i: int) -> np.ndarray:
        """Receivers of sender ``i`` (0-based), in draw order."""
        return self.rcv[self.out_lnk[self.out_ptr[i]:self.out_ptr[i + 1]]]


@lru_cache(maxsize=None)
def block_draws_agree(k_values: int) -> bool:
    """Does one ``integers(0, K, size=a+b+…)`` call equal the sequence of calls of sizes a, b, …?

    numpy's bounded-integer sampler keeps its 32-bit buffer in the bit generator, so it does on
    the numpy versions we know; the check makes the block path safe on any other.
    """
    sizes = [1, 2, 1, 3, 1, 1, 5, 2, 1, 4] * 7
    g1, g2 = np.random.default_rng(20240611), np.random.default_rng(20240611)
    seq = np.concatenate([g1.integers(0, k_values, size=k) for k in sizes])
    one = g2.integers(0, k_values, size=sum(sizes))
    return bool(np.array_equal(seq, one) and g1.integers(0, k_values) == g2.integers(0, k_values))


class DrawStreams:
    """One run's delay and loss streams, and how the kernel's buffers are filled from them."""

    def __init__(self, dmodel: DelayModel, seed: int, h: float, loss_probability: float):
        self.dmodel = dmodel
        self.h = h
        self.q = float(loss_probability)
        self.delay_rng, self.loss_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        self.same = dmodel.mode == "same"
        if isinstance(dmodel, (NoDelay, FixedDelay)):
            self.block = "constant"
            self.const_steps = int(seconds_to_steps(dmodel.max_seconds, h))
        elif type(dmodel) is RandomDelay and block_draws_agree(len(dmodel.values)):
            self.block = "random"
            self.value_steps = seconds_to_steps(dmodel.values, h).astype(np.int64)
        else:
            self.block = None  # asked broadcast by broadcast

    def delays_ahead(self, k: int) -> np.ndarray:
        """``k`` delay draws (in steps) made ahead (block-drawn models only)."""
        if self.block == "constant":
            return np.full(k, self.const_steps, dtype=np.int64)
        return self.value_steps[self.delay_rng.integers(0, len(self.value_steps), size=k)]

    def delays_for(self, sender: int, receivers: np.ndarray, step: int, p_bound: int, allow_above: bool,
                   d: float) -> np.ndarray:
        """The delay model asked for one broadcast (the model's own draw; 1 value in "same" mode)."""
        p = self.dmodel.draw_steps(sender, receivers, step, self.delay_rng, self.h).astype(np.int64)
        if not allow_above and np.any(p > p_bound):
            raise PetlabValueError(
                f"the delay model gave {p.max() * self.h:g} s at step {step} for agent {sender + 1}, above "
                f"delay_bound = {d:g} s; set allow_delay_above_bound to test a violated assumption"
            )
        return p[:1] if self.same else p

    def losses_ahead(self, k: int) -> np.ndarray:
        """``k`` uniform loss draws (a message is lost when its draw is below the loss probability)."""
        return self.loss_rng.random(k)


class DrawBuffers:
    """The kernel's per-run buffers of delay and loss draws, filled from each run's :class:`DrawStreams`.

    Row r of ``delays`` / ``losses`` holds run r's draws not yet consumed, from ``pos[r]`` to
    ``length[r]``; the kernel consumes them in broadcast order and stops (``NEED_DRAWS``) when a
    broadcast needs more than a row holds.
    """

    def __init__(self, streams: list, block: int = BLOCK):
        M = len(streams)
        self.streams = streams
        self.block = int(block)
        self.delays, self.delay_pos, self.delay_len = np.zeros((M, 0), dtype=np.int64), np.zeros(M, np.int64), np.zeros(M, np.int64)
        self.losses, self.loss_pos, self.loss_len = np.zeros((M, 0)), np.zeros(M, np.int64), np.zeros(M, np.int64)
        for r, stream in enumerate(streams):  # block-drawn streams start with a block in hand
            if stream.block is not None:
                self._add_delays(r, stream.delays_ahead(self.block))
            if stream.q > 0:
                self._add_losses(r, stream.losses_ahead(self.block))

    def arrays(self) -> tuple:
        """``(delays, delay_pos, delay_len, losses, loss_pos, loss_len)`` in the kernel's argument order."""
        return self.delays, self.delay_pos, self.delay_len, self.losses, self.loss_pos, self.loss_len

    def refill(self, r: int, links: Links, fired: np.ndarray, mu: int, p_bound: int, allow_above: bool,
               delay_bound: float) -> int:
        """Top up run r's buffers for the broadcasts of the agents ``fired`` at instant ``mu``.

        Returns the largest delay (steps) among draws asked broadcast by broadcast (0 otherwise), so
        that the caller can make room for its arrival.
        """
        s = self.streams[r]
        outdeg = np.diff(links.out_ptr)[fired]
        need_d = len(fired) if s.same else int(outdeg.sum())
        need_l = int(outdeg.sum()) if s.q > 0 else 0
        longest = 0
        if s.block is not None:
            if self.delay_len[r] - self.delay_pos[r] < need_d:
                self._add_delays(r, s.delays_ahead(max(self.block, need_d)))
        else:
            parts = [s.delays_for(i, links.receivers(i), mu, p_bound, allow_above, delay_bound) for i in fired]
            new = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
            longest = int(new.max()) if len(new) else 0
            self._add_delays(r, new)
        if need_l and self.loss_len[r] - self.loss_pos[r] < need_l:
            self._add_losses(r, s.losses_ahead(max(self.block, need_l)))
        return longest

    def _add_delays(self, r: int, values: np.ndarray):
        self.delays = _append_row(self.delays, self.delay_pos, self.delay_len, r, values)

    def _add_losses(self, r: int, values: np.ndarray):
        self.losses = _append_row(self.losses, self.loss_pos, self.loss_len, r, values)


def _append_row(buf: np.ndarray, pos: np.ndarray, length: np.ndarray, r: int, values: np.ndarray) -> np.ndarray:
    """Drop row r's consumed draws and append ``values`` (other rows are kept); returns the buffer,
    grown when the row no longer fits."""
    row = np.concatenate([buf[r, pos[r]:length[r]], values.astype(buf.dtype)])
    if len(row) > buf.shape[1]:
        new = np.zeros((buf.shape[0], max(len(row), 2 * buf.shape[1])), dtype=buf.dtype)
        new[:, : buf.shape[1]] = buf
        buf = new
    buf[r, : len(row)] = row
    pos[r], length[r] = 0, len(row)
    return buf


def blackout_arrays(blackouts, h: float, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blackouts ``(agent, t_start, t_end)`` (1-based agent, seconds) as 0-based agents and
    sample ranges ``[μ₀, μ₁)`` with ``μ = ⌈t/h⌉`` (clipped to the run)."""
    end = (steps + 1) * h

    def mu(t):
        return int(seconds_to_steps(min(t, end), h))

    agent = np.array([a - 1 for a, _, _ in blackouts], dtype=np.int64)
    mu0 = np.array([mu(t0) for _, t0, _ in blackouts], dtype=np.int64)
    mu1 = np.array([mu(t1) for _, _, t1 in blackouts], dtype=np.int64)
    return agent, mu0, mu1
