"""Modern Hopfield retrieval (Ramsauer et al. 2020, "Hopfield Networks is All You Need").

The stored patterns ``K`` (N, D) are the memory, the queries ``Q`` (B, D) the
state patterns, ``V`` (N, C) the value carried by each stored pattern (here a
one-hot class label). With inverse temperature ``beta``, one update of a state
pattern is

    q <- softmax(beta * q K^T) K

and the read-out after ``update_steps`` such updates is

    association = softmax(beta * q K^T)        (B, N)
    retrieved   = association V                (B, C)

This is the static form of the model: no learned projections, no normalisation,
no output projection. Every step handles the whole batch with one matrix
product, so the cost is one (B, D) x (D, N) product per update plus the
read-out.

The optional ``bias`` (N,) is added to every logit, in the updates and in the
read-out: ``softmax(beta * q K^T + bias)``. It is a per-pattern log-weight; the
fear memory uses it for the log-prior class correction (see
:mod:`fir_memory_hopfield.memory`). Without it the function is exactly the
reference semantics.
"""

from __future__ import annotations

import torch
from torch import Tensor


def retrieve(
    stored: Tensor,
    queries: Tensor,
    values: Tensor,
    *,
    beta: float | Tensor,
    update_steps: int = 0,
    bias: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Retrieve from a modern Hopfield memory, all queries at once.

    Args:
        stored: stored patterns K, shape (N, D).
        queries: state patterns Q, shape (B, D).
        values: value of each stored pattern V, shape (N, C).
        beta: inverse temperature (a positive number, or a 0-dim tensor when it is learned).
        update_steps: updates ``q <- softmax(beta q K^T + bias) K`` before the read-out; 0
            reads out the queries as given.
        bias: optional log-weight of each stored pattern, shape (N,), added to the logits.

    Returns:
        ``(association, retrieved)``: the final association weights (B, N), each row a
        distribution over the stored patterns, and the retrieved values (B, C).
    """
    if stored.ndim != 2 or queries.ndim != 2 or values.ndim != 2:
        raise ValueError(
            f"expected stored (N, D), queries (B, D) and values (N, C); got shapes "
            f"{tuple(stored.shape)}, {tuple(queries.shape)} and {tuple(values.shape)}"
        )
    if stored.shape[1] != queries.shape[1] or stored.shape[0] != values.shape[0]:
        raise ValueError(
            f"shapes do not match: stored {tuple(stored.shape)}, queries {tuple(queries.shape)}, "
            f"values {tuple(values.shape)}"
        )
    if bias is not None and bias.shape != (stored.shape[0],):
        raise ValueError(f"bias must have shape ({stored.shape[0]},), got {tuple(bias.shape)}")
    if update_steps < 0:
        raise ValueError(f"update_steps must be >= 0, got {update_steps}")
    state = queries
    for _ in range(update_steps):
        state = _association(stored, state, beta, bias) @ stored
    association = _association(stored, state, beta, bias)
    return association, association @ values


def _association(stored: Tensor, state: Tensor, beta: float | Tensor, bias: Tensor | None) -> Tensor:
    logits = beta * (state @ stored.T)
    if bias is not None:
        logits = logits + bias
    return torch.softmax(logits, dim=-1)
