"""The fitted NTM memory's fear read in numpy, for scoring on the CPU.

A fear call on an environment step reads a handful of observations, and the read
takes some twenty operations (the controller, the key and its strength, the content
addressing, the fear head). At those sizes each torch operation costs a few
microseconds of dispatch whatever its size, numpy's a fraction of that, so on the CPU
a memory of up to ``NUMPY_SLOTS`` slots reads through the numpy views of its own
tensors that :class:`ArrayReader` holds. It is the arithmetic of
:meth:`fir_memory_ntm.memory.NTMMemory.score_tensors` in another library: the two agree
to float32 rounding, not bit for bit (tested).

The read runs numpy's BLAS on one thread (for the read only, restoring the count after):
with more, OpenBLAS splits products of 16 views or more across threads, which rounds
them differently (the fear would depend on the machine's cores), and its threads then
wait spinning for the next product while torch's want the same cores.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from threadpoolctl import ThreadpoolController
from torch import Tensor

from fir_memory_ntm import addressing

if TYPE_CHECKING:
    from fir_memory_ntm.memory import NTMMemory


class ArrayReader(NamedTuple):
    """Numpy views (no copies) of what a fitted NTM memory's fear read uses.

    The views share storage with the memory's tensors, so training steps and loads
    that change those tensors in place are seen; tensors that are replaced (a new
    read-out, an append, a cast) need a new reader: see :meth:`reads_from`.
    """

    controller: np.ndarray
    """(F, H) the controller's weight, transposed."""
    controller_bias: np.ndarray
    """(H,)"""
    query: np.ndarray
    """(H, D + 1 + Hh) the query head's weight, transposed: key, strength, head part."""
    query_bias: np.ndarray
    """(D + 1 + Hh,)"""
    slot_keys: np.ndarray
    """(D, N) ``slot_keys`` transposed: max_strength * M_i / |M_i| per written slot."""
    slot_readout: np.ndarray
    """(N, Hh + 1) ``slot_readout``: the head's read weights applied to each slot, and 2 L_i - 1."""
    out_weight: np.ndarray
    """(Hh,) the fear head's output weight."""
    out_bias: np.ndarray
    """(1,)"""
    sources: tuple[Tensor, Tensor]
    """The ``slot_keys`` and ``slot_readout`` tensors the views were taken of."""
    width: int
    tanh: bool
    gated: bool

    @classmethod
    def of(cls, memory: NTMMemory) -> ArrayReader:
        """Views of ``memory``'s tensors (on the CPU)."""
        cfg = memory.config
        slot_keys, slot_readout = memory.slot_keys, memory.slot_readout
        return cls(
            controller=memory.controller.weight.detach().numpy().T,
            controller_bias=memory.controller.bias.detach().numpy(),
            query=memory.query_head.weight.detach().numpy().T,
            query_bias=memory.query_head.bias.detach().numpy(),
            slot_keys=slot_keys.numpy().T,
            slot_readout=slot_readout.numpy(),
            out_weight=memory.head_out.weight.detach().numpy()[0],
            out_bias=memory.head_out.bias.detach().numpy(),
            sources=(slot_keys, slot_readout),
            width=cfg.width,
            tanh=cfg.activation == "tanh",
            gated=cfg.head == "gated",
        )

    def reads_from(self, slot_keys: Tensor, slot_readout: Tensor) -> bool:
        """Whether these views are of the read-out tensors the memory holds now.

        Every change that replaces the layers' tensors (a fit builds new ones, a cast
        converts them) replaces the read-out's too, so checking these two suffices.
        """
        return self.sources[0] is slot_keys and self.sources[1] is slot_readout

    def fear(self, features: np.ndarray) -> np.ndarray:
        """Fear (B,) of encoded observations (B, F), in their dtype, on one BLAS thread."""
        libraries = _blas_libraries()
        threads = [library.get_num_threads() for library in libraries]
        for library, count in zip(libraries, threads, strict=True):
            if count != 1:
                library.set_num_threads(1)
        try:
            return self._read(features)
        finally:
            for library, count in zip(libraries, threads, strict=True):
                if count != 1:
                    library.set_num_threads(count)

    def _read(self, features: np.ndarray) -> np.ndarray:
        hidden = features @ self.controller
        hidden += self.controller_bias
        self._activate(hidden)
        out = hidden @ self.query
        out += self.query_bias
        width = self.width
        keys, head = out[:, :width], out[:, width + 1 :]
        norms = np.sqrt(np.square(keys).sum(axis=1))
        scale = _sigmoid(out[:, width]) / np.maximum(norms, addressing.EPS)
        logits = keys @ self.slot_keys
        logits *= scale[:, None]
        weights = _softmax_rows(logits)
        read = weights @ self.slot_readout
        head += read[:, :-1]
        self._activate(head)
        confidence = head @ self.out_weight
        confidence += self.out_bias
        if not self.gated:
            return _sigmoid(confidence)
        return _sigmoid(np.logaddexp(0.0, confidence) * read[:, -1])

    def _activate(self, values: np.ndarray) -> None:
        if self.tanh:
            np.tanh(values, out=values)
        else:
            np.maximum(values, 0.0, out=values)


@functools.cache
def _blas_libraries() -> list[Any]:
    """The BLAS libraries loaded (numpy's), as threadpoolctl controls them: found once."""
    return [library for library in ThreadpoolController().lib_controllers if library.user_api == "blas"]


def _sigmoid(values: np.ndarray) -> np.ndarray:
    # exp(-log(1 + exp(-x))): no overflow for large negative x, unlike 1 / (1 + exp(-x)).
    return np.exp(-np.logaddexp(0.0, -values))


def _softmax_rows(logits: np.ndarray) -> np.ndarray:
    """Softmax of each row, computed in place in ``logits``."""
    logits -= logits.max(axis=1, keepdims=True)
    np.exp(logits, out=logits)
    logits /= logits.sum(axis=1, keepdims=True)
    return logits
