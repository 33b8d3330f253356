"""The mirror symmetry of a path or a ring: the relabelling i → N−1−i as an orthogonal involution of ξ.

When the graph (and, with delays, the channels) map to themselves under the relabelling π(i) = N−1−i,
``T`` (the relabelling on x̃, e⁺ and the channels) satisfies ``M_{π(t)} = T M_t T`` and
``Q_{π(i)} = T Q_i T`` for every transition t whose forms are invariant.  Averaging any solution over
T gives one that commutes with it (the LMIs are convex), so a search loses nothing by asking for it and
solving one LMI of each mirrored pair; the re-check is always on every transition.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mirror", "forms_invariant", "permuted"]


def mirror(loop, *, same_order: bool = True):
    """The relabelling i → N−1−i of a loop, if its graph and channels are invariant under it.

    Parameters
    ----------
    loop : Loop
        A lifted loop (without or with delays).
    same_order : bool
        With delays: also ask that each agent's channels keep their order
        (:meth:`~petlab.certificates.Loop.channel_permutation`).

    Returns
    -------
    (T, agents, channels) or None
        ``T`` the (dim, dim) orthogonal involution of ξ, ``agents[i] = N−1−i``, and ``channels[c]`` the
        image of channel c; None when there is no such symmetry.
    """
    N, n, nx = loop.N, loop.n, loop.nx
    R = np.eye(N)[::-1]
    agents = list(range(N))[::-1]
    Adj = loop.system.graph.adjacency
    if not np.array_equal(R @ Adj @ R, Adj):
        return None
    channels = loop.channel_permutation(agents, same_order=same_order)
    if channels is None:
        return None
    T = np.zeros((loop.dim, loop.dim))
    T[:nx, :nx] = np.kron(loop.W.T @ R @ loop.W, np.eye(n))
    T[nx:nx + N * n, nx:nx + N * n] = np.kron(R, np.eye(n))
    core = nx + N * n
    for c, c2 in enumerate(channels):
        T[core + c2 * n:core + (c2 + 1) * n, core + c * n:core + (c + 1) * n] = np.eye(n)
    return T, agents, channels


def forms_invariant(T, agents, forms, image) -> bool:
    """Whether ``T Q_i T = Q'_{π(i)}`` (to 1e-12 of the largest entry) and ``κ_i = κ'_{π(i)}`` for every agent.

    Parameters
    ----------
    T : (dim, dim) ndarray
        The relabelling of :func:`mirror`.
    agents : list of int
        ``π``.
    forms, image : (Q, kappa)
        The forms of a transition and of its mirror image.

    Returns
    -------
    bool
    """
    Q, kappa = forms
    Q2, kappa2 = image
    scale = max(1.0, float(np.abs(Q).max()))
    return all(np.abs(T @ Q[i] @ T - Q2[agents[i]]).max() <= 1e-12 * scale and kappa[i] == kappa2[agents[i]]
               for i in range(len(agents)))


def permuted(flags, channels) -> tuple:
    """Per-channel flags after the relabelling (``out[channels[c]] = flags[c]``).

    Parameters
    ----------
    flags : sequence of bool
        One per channel.
    channels : list of int
        The channels' images (:func:`mirror`).

    Returns
    -------
    tuple of bool
    """
    return tuple(bool(flags[channels.index(c2)]) for c2 in range(len(channels)))
