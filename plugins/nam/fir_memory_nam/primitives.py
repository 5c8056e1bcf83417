"""Neural attention memory primitives (Nam & Seo 2023): pure, batched tensor functions.

The memory is a matrix ``M`` of shape (..., value_dim, key_dim); any leading
dimensions are a batch of independent memories. With unit-norm keys ``k``:

- write: ``M <- M + p_w * v k^T - p_e * (M k) k^T``. With ``p_w = p_e = 1`` the
  write replaces whatever was stored under ``k``: afterwards ``M k = v`` exactly.
- read: ``r = M q`` for a unit-norm query ``q``.

Keys and queries are normalised here (``x / max(|x|, eps)``), so callers may pass
raw projections. Write and erase probabilities are a float (fixed, e.g. by the
config) or a tensor with one value per write (e.g. from a controller).

Writing N examples one after another is a recurrence. :func:`write_sequence` runs
it step by step (the reference); :func:`write_parallel` computes the same result
without a loop over the writes:

- without erase the writes do not interact: ``M_N = M_0 + V^T diag(p_w) K``, one
  matrix product;
- with erase, write t adds ``u_t k_t^T`` where ``u_t = p_w v_t - p_e (M_{t-1} k_t)``
  and ``M_{t-1} k_t = M_0 k_t + sum_{s<t} (k_s . k_t) u_s``. Stacking the ``u_t``
  gives the unit lower-triangular system ``(I + diag(p_e) tril(K K^T, -1)) U =
  diag(p_w) V - diag(p_e) K M_0^T``, solved by one triangular solve, then
  ``M_N = M_0 + U^T K`` (the WY/UT form used for delta-rule networks). This is
  exact in exact arithmetic, not an approximation; in floating point it differs
  from the loop only by rounding. Writes go in blocks of ``BLOCK``, each block
  solved this way from the memory the previous one left, so the cost is
  O(N * BLOCK * (key_dim + value_dim)) time and O(BLOCK^2) memory instead of N
  sequential steps (a single block of 65,536 writes would need a 17 GB system);
  it is differentiable.
"""

from __future__ import annotations

import torch
from torch import Tensor

EPS = 1e-8
"""Norm below which a key or query is treated as zero when normalising."""

BLOCK = 1024
"""Writes solved together by :func:`write_parallel`."""

Probability = float | Tensor


def unit(x: Tensor, eps: float = EPS) -> Tensor:
    """``x`` scaled to unit Euclidean norm along its last axis (a zero vector stays zero)."""
    return x / x.norm(dim=-1, keepdim=True).clamp_min(eps)


def _per_write(p: Probability, like: Tensor) -> Tensor:
    """A probability as a tensor broadcastable to ``like``'s leading (..., N) shape."""
    return torch.as_tensor(p, dtype=like.dtype, device=like.device)


def write(
    memory: Tensor, key: Tensor, value: Tensor, p_w: Probability = 1.0, p_e: Probability = 0.0
) -> Tensor:
    """One write: ``M + p_w v k^T - p_e (M k) k^T`` with ``k`` normalised.

    Args:
        memory: (..., value_dim, key_dim).
        key: (..., key_dim).
        value: (..., value_dim).
        p_w: write probability, a float or a (...,) tensor.
        p_e: erase probability, a float or a (...,) tensor.

    Returns:
        The new memory, same shape as ``memory`` (the input is not modified).
    """
    k = unit(key)
    p_w = _per_write(p_w, k)
    p_e = _per_write(p_e, k)
    stored = (memory @ k.unsqueeze(-1)).squeeze(-1)  # M k, (..., value_dim)
    delta = p_w.unsqueeze(-1) * value - p_e.unsqueeze(-1) * stored
    return memory + delta.unsqueeze(-1) * k.unsqueeze(-2)


def read(memory: Tensor, query: Tensor) -> Tensor:
    """Read ``M q`` for each query, ``q`` normalised.

    Args:
        memory: (..., value_dim, key_dim).
        query: (..., B, key_dim), B queries per memory.

    Returns:
        (..., B, value_dim).
    """
    return unit(query) @ memory.transpose(-1, -2)


def write_sequence(
    memory: Tensor, keys: Tensor, values: Tensor, p_w: Probability = 1.0, p_e: Probability = 0.0
) -> Tensor:
    """Write N key/value pairs one after another (the exact recurrence, a loop of N steps).

    Args:
        memory: (..., value_dim, key_dim), the memory before the first write.
        keys: (..., N, key_dim).
        values: (..., N, value_dim).
        p_w: write probability, a float or an (..., N) tensor.
        p_e: erase probability, a float or an (..., N) tensor.

    Returns:
        The memory after the N writes.
    """
    n = keys.shape[-2]
    p_w = _per_write(p_w, keys).expand(keys.shape[:-1])
    p_e = _per_write(p_e, keys).expand(keys.shape[:-1])
    for t in range(n):
        memory = write(memory, keys[..., t, :], values[..., t, :], p_w[..., t], p_e[..., t])
    return memory


def write_parallel(
    memory: Tensor, keys: Tensor, values: Tensor, p_w: Probability = 1.0, p_e: Probability = 0.0
) -> Tensor:
    """The same result as :func:`write_sequence`, without a loop over the writes.

    No erase: one matrix product. With erase: one triangular solve (see the module
    docstring); exact up to floating-point rounding.

    Args:
        memory: (..., value_dim, key_dim), the memory before the first write.
        keys: (..., N, key_dim).
        values: (..., N, value_dim).
        p_w: write probability, a float or an (..., N) tensor.
        p_e: erase probability, a float or an (..., N) tensor.

    Returns:
        The memory after the N writes, in order.
    """
    k = unit(keys)
    p_w = _per_write(p_w, k).expand(k.shape[:-1]).unsqueeze(-1)  # (..., N, 1)
    no_erase = isinstance(p_e, (int, float)) and p_e == 0
    if no_erase:
        return memory + (p_w * values).transpose(-1, -2) @ k
    p_e = _per_write(p_e, k).expand(k.shape[:-1]).unsqueeze(-1)
    for start in range(0, k.shape[-2], BLOCK):
        stop = start + BLOCK
        memory = _solve_block(memory, k[..., start:stop, :], values[..., start:stop, :],
                              p_w[..., start:stop, :], p_e[..., start:stop, :])  # fmt: skip
    return memory


def _solve_block(memory: Tensor, k: Tensor, values: Tensor, p_w: Tensor, p_e: Tensor) -> Tensor:
    """One block of erasing writes as a unit lower-triangular solve (unit keys, (..., n, 1) probabilities)."""
    n = k.shape[-2]
    gram = torch.tril(k @ k.transpose(-1, -2), diagonal=-1)  # (k_t . k_s) for s < t
    system = torch.eye(n, dtype=k.dtype, device=k.device) + p_e * gram
    stored = k @ memory.transpose(-1, -2)  # M_0 k_t, (..., N, value_dim)
    rhs = p_w * values - p_e * stored
    updates = torch.linalg.solve_triangular(system, rhs, upper=False, unitriangular=True)
    return memory + updates.transpose(-1, -2) @ k
