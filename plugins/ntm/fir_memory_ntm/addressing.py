"""The memory mathematics of the NTM-style memory, as small pure tensor functions.

Notation: a memory matrix ``M`` of ``S`` slots (rows) of width ``D``; a batch of
``B`` keys ``k`` (B, D) with key strengths ``beta`` (B,).

- Content addressing (Graves et al. 2014, eq. 5-6)::

      w[b, i] = softmax_i(beta[b] * cos(k[b], M[i]))

- Reading: ``r = w @ M`` (and ``w @ L`` for the label memory ``L``).
- Writing with erase and add vectors (Graves et al. 2014, eq. 3-4), for write
  weights ``w`` (S,), erase ``e`` in [0, 1]^D and add ``a`` (D,)::

      M[i] <- M[i] * (1 - w[i] * e) + w[i] * a

- Least-recently-used allocation with decaying usage (Santoro et al. 2016): each
  write first decays every slot's usage by ``gamma`` and then adds the write
  weights, ``u <- gamma * u + w``; a new item goes into the slot of least usage
  (ties go to the lowest index).

Nothing here holds state: every function returns new tensors and never changes
its arguments in place, so gradients flow through writes during training.
"""

from __future__ import annotations

import torch
from torch import Tensor

EPS = 1e-8
"""Added to norms so that an all-zero row has cosine 0 rather than NaN."""


def normalise_rows(matrix: Tensor, eps: float = EPS) -> Tensor:
    """Rows scaled to unit length: ``x / (|x| + eps)``; a zero row stays zero."""
    return matrix / (torch.linalg.vector_norm(matrix, dim=-1, keepdim=True) + eps)


def cosine_similarity(keys: Tensor, memory: Tensor, eps: float = EPS) -> Tensor:
    """Cosine of every key (B, D) with every memory row (S, D): (B, S)."""
    return normalise_rows(keys, eps) @ normalise_rows(memory, eps).transpose(-1, -2)


def content_weights(
    keys: Tensor,
    strengths: Tensor,
    memory: Tensor,
    mask: Tensor | None = None,
    *,
    memory_unit: Tensor | None = None,
) -> Tensor:
    """Content-based read weights ``softmax(beta * cos(k, M_i))`` over the slots.

    Args:
        keys: (B, D) keys.
        strengths: (B,) key strengths beta (sharpen the focus as they grow).
        memory: (S, D) memory matrix.
        mask: optional (S,) bool; False slots (never written) get weight 0.
        memory_unit: ``normalise_rows(memory)`` if already at hand (saves work at read time).

    Returns:
        (B, S) weights; each row sums to 1 over the allowed slots.
    """
    unit = normalise_rows(memory) if memory_unit is None else memory_unit
    logits = strengths.unsqueeze(-1) * (normalise_rows(keys) @ unit.transpose(-1, -2))
    if mask is not None:
        logits = logits.masked_fill(~mask, float("-inf"))
    return torch.softmax(logits, dim=-1)


def read(weights: Tensor, memory: Tensor) -> Tensor:
    """Read vectors ``w @ M``: (B, S) weights and (S, ...) memory give (B, ...)."""
    return weights @ memory


def erase_add(memory: Tensor, weights: Tensor, erase: Tensor, add: Tensor) -> Tensor:
    """One NTM write: ``M[i] * (1 - w[i] * e) + w[i] * a`` for every slot i.

    Args:
        memory: (S, D) memory before the write.
        weights: (S,) write weights (one-hot for a hard slot choice).
        erase: (D,) erase vector in [0, 1].
        add: (D,) add vector.

    Returns:
        The (S, D) memory after the write.
    """
    w = weights.unsqueeze(-1)
    return memory * (1.0 - w * erase) + w * add


def erase_add_slots(memory: Tensor, slots: Tensor, erase: Tensor, add: Tensor) -> Tensor:
    """Several one-hot writes into distinct slots at once.

    Equal to calling :func:`erase_add` once per row with one-hot weights on
    ``slots[j]`` (the writes touch different rows, so their order does not matter),
    in one indexed operation.

    Args:
        memory: (S, D) memory before the writes.
        slots: (K,) distinct slot indices.
        erase: (K, D) erase vectors in [0, 1].
        add: (K, D) add vectors.

    Returns:
        The (S, D) memory after the writes.
    """
    if len(torch.unique(slots)) != len(slots):
        raise ValueError("erase_add_slots writes each slot at most once; got repeated slots")
    rows = memory.index_select(0, slots) * (1.0 - erase) + add
    return memory.index_copy(0, slots, rows)


def least_used(usage: Tensor, count: int = 1) -> Tensor:
    """The ``count`` slots of least usage, least first; ties go to the lowest index.

    Args:
        usage: (S,) usage of each slot.
        count: how many slots to choose, at most S.

    Returns:
        (count,) int64 slot indices.
    """
    if not 0 <= count <= usage.shape[0]:
        raise ValueError(f"cannot choose {count} of {usage.shape[0]} slots")
    order = torch.sort(usage, stable=True).indices
    return order[:count]


def decay_usage(usage: Tensor, slots: Tensor, gamma: float) -> Tensor:
    """Usage after one-hot writes into ``slots``, in order: each does ``u <- gamma * u + onehot``.

    Args:
        usage: (S,) usage before the writes.
        slots: (K,) slots written, in the order of writing.
        gamma: usage decay per write, in [0, 1).

    Returns:
        The (S,) usage after the K writes (closed form, no loop).
    """
    count = slots.shape[0]
    powers = gamma ** torch.arange(count - 1, -1, -1, dtype=usage.dtype, device=usage.device)
    return usage * gamma**count + torch.zeros_like(usage).index_add(0, slots, powers)
