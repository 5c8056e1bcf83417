"""Exact k-nearest-neighbour search over stored feature rows, chunked and batched.

Three indexes, all exact:

- :class:`DenseIndex` keeps float32 rows and ranks them by squared Euclidean or
  cosine distance: one matrix product and one top-k per chunk of rows.
- :class:`SmallBinaryIndex` keeps the 0/1 rows of a small memory unpacked, as the
  columns of a (F, N) matrix, for the batches of environment steps: one
  contiguous product (a product with a transposed (N, F) matrix costs twice as
  much at these sizes). Batches of a few views multiply float32 columns; from
  INT8_BATCH views on, int8 columns holding -2 x are multiplied in int32
  (``torch._int_mm``: seven times float32's speed for 256 views of 539 features,
  where the CPU has int8 units; without it, float32). Where the encoder fixes the
  number of ones of a view (MiniGrid's one-hot cells: 49), it is added in with
  the rows' own counts rather than counted for each query.
- :class:`BinaryIndex` keeps 0/1 rows bit-packed (one bit per feature: 1/32 of
  float32) and ranks them by Hamming distance, which for 0/1 vectors equals the
  squared Euclidean distance. Each chunk of rows is unpacked through a 256-entry
  lookup table into bfloat16 and multiplied with the queries; bfloat16 holds every
  integer up to 256 exactly and the product accumulates in float32, so the dot
  products, and hence the distances, are exact while the product runs on the
  CPU's bfloat16 units (several times the float32 rate where AMX or AVX512-BF16
  exist). Rows with more than 256 ones would not be exact in bfloat16 and are
  refused; MiniGrid's one-hot views have 49 (147 with all channels).

The two binary indexes rank integer keys ``distance << ROW_BITS | row``, one per
stored row and all different, so the k smallest are the same whatever finds them,
in whatever blocks, and however a product orders its sums. Among rows at the same
distance the earlier-stored comes first: the neighbours of a view, ties included,
do not depend on the batch it comes in or on the index that serves it, and the
fear is the same bit for bit. (BinaryIndex ranks each block by int32 keys local
to the block, a third of the cost of int64 ones on large batches, and merges the
blocks' best by the int64 keys.) On the CPU the keys are ranked by numpy's
partition, which takes a third of torch.topk's time at a step's sizes, and
arithmetic on the few keys left runs in numpy too; elsewhere all of it is torch.
DenseIndex's float distances are ranked by torch.topk in chunks of CHUNK rows:
exact ties there (duplicate rows) fall in a deterministic but unspecified order.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import torch
from torch import Tensor

from fir_memory.backend import append_rows

CHUNK_BITS = 12
CHUNK = 1 << CHUNK_BITS
"""Stored rows per block of the search."""
INT8_BATCH = 32
"""Batches of at least this many queries search a SmallBinaryIndex through its int8 columns."""
ROW_BITS = 32
"""A binary search key holds the row index in its low ROW_BITS bits and the distance above them."""
ROW_MASK = (1 << ROW_BITS) - 1

ArrayT = TypeVar("ArrayT", Tensor, np.ndarray)
"""Numpy arrays or torch tensors, alike."""
_NUMPY_DTYPES = {torch.float16: np.float16, torch.float32: np.float32, torch.float64: np.float64}

_BF16_EXACT = 256
_LUT = torch.tensor(
    [[(byte >> (7 - bit)) & 1 for bit in range(8)] for byte in range(256)], dtype=torch.bfloat16
)


def pack_bits(features: Tensor) -> Tensor:
    """Pack 0/1 rows (N, F) into bytes (N, ceil(F / 8)), most significant bit first."""
    rows, width = features.shape
    padded = torch.nn.functional.pad(features.to(torch.uint8), (0, (-width) % 8))
    weights = torch.tensor([128, 64, 32, 16, 8, 4, 2, 1], dtype=torch.uint8)
    return (padded.view(rows, padded.shape[1] // 8, 8) * weights).sum(dim=2, dtype=torch.uint8)


def unpack_bits(packed: Tensor) -> Tensor:
    """Bytes (N, W) back to 0/1 rows (N, 8 W) in bfloat16."""
    return _LUT.index_select(0, packed.reshape(-1).to(torch.int32)).view(packed.shape[0], -1)


def _nearest_in_blocks(distance: Callable[[int, int], Tensor], rows: int, k: int) -> tuple[Tensor, Tensor]:
    """The k smallest of ``rows`` distances per query, nearest first, ranked in blocks of CHUNK rows.

    Args:
        distance: the (B, end - start) distances of the queries to stored rows start to end.
        rows: the number of stored rows.
        k: how many to keep (at most ``rows``).

    Returns:
        Distances and row indices, both (B, min(k, rows)): one top-k per block, then a merge.
    """
    if rows <= CHUNK:
        return torch.topk(distance(0, rows), min(k, rows), largest=False)
    best = []
    for start in range(0, rows, CHUNK):
        block = distance(start, min(start + CHUNK, rows))
        values, index = torch.topk(block, min(k, block.shape[1]), largest=False)
        best.append((values, index + start if start else index))
    return _merge(best, min(k, rows))


def _merge(best: list[tuple[Tensor, Tensor]], k: int) -> tuple[Tensor, Tensor]:
    if len(best) == 1:
        return best[0]
    values = torch.cat([v for v, _ in best], dim=1)
    index = torch.cat([i for _, i in best], dim=1)
    values, order = torch.topk(values, k, dim=1, largest=False)
    return values, torch.gather(index, 1, order)


class DenseIndex:
    """Float rows ranked by squared Euclidean ("l2") or cosine ("cosine") distance.

    Args:
        keys: stored rows (N, F), float32.
        metric: "l2" or "cosine".
    """

    def __init__(self, keys: Tensor, metric: str = "l2") -> None:
        self.metric = metric
        self.keys = torch.nn.functional.normalize(keys, dim=1) if metric == "cosine" else keys
        self.norms = (self.keys * self.keys).sum(dim=1)

    def __len__(self) -> int:
        return self.keys.shape[0]

    def extend(self, rows: Tensor, keys: Tensor | None = None) -> None:
        """Add stored rows at the end in amortised O(len(rows)): the index built on all rows.

        Args:
            rows: the new rows (K, F), float32.
            keys: for the "l2" metric, the whole stored rows after the append, ``rows``
                being their last K: the index then holds them as they are, without a
                copy. None, and always with "cosine" (whose index keeps normalised
                rows), makes the index keep rows of its own.
        """
        if self.metric == "cosine":
            rows = torch.nn.functional.normalize(rows, dim=1)
        if keys is not None and self.metric != "cosine":
            self.keys = keys
        else:
            append_rows(self, "keys", rows)
        append_rows(self, "norms", (rows * rows).sum(dim=1))

    def search(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor]:
        """Distances and indices (B, k) of the k nearest stored rows of each query (B, F), nearest first."""
        rows = self.keys.shape[0]
        if self.metric == "cosine":
            queries = torch.nn.functional.normalize(queries, dim=1)
        query_norms = (queries * queries).sum(dim=1, keepdim=True)

        def distance(start: int, end: int) -> Tensor:
            return self._distance(queries, query_norms, self.keys[start:end], self.norms[start:end])

        return _nearest_in_blocks(distance, rows, k)

    def _distance(self, queries: Tensor, query_norms: Tensor, keys: Tensor, norms: Tensor) -> Tensor:
        if self.metric == "cosine":
            return torch.addmm(torch.ones(()), queries, keys.T, alpha=-1.0)
        return torch.addmm(norms, queries, keys.T, alpha=-2.0).add_(query_norms).clamp_min_(0.0)


class _KeyedIndex:
    """What the two binary indexes share: searching through integer keys, in numpy on the CPU.

    A subclass fills in :meth:`_nearest`, which returns numpy arrays for queries on the
    CPU and tensors elsewhere (see :func:`_keys`).
    """

    def search(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor]:
        """Distances and indices (B, k) of the k nearest rows of each 0/1 query (B, F), nearest first."""
        distance, index = self._nearest(queries, k)
        if isinstance(distance, np.ndarray):
            return torch.from_numpy(distance.astype(_NUMPY_DTYPES[queries.dtype])), torch.from_numpy(index)
        return distance.to(queries.dtype), index

    def search_arrays(self, queries: Tensor, k: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`search` of queries on the CPU in numpy, the distances as integers (int64)."""
        distance, index = self._nearest(queries, k)
        assert isinstance(distance, np.ndarray) and isinstance(index, np.ndarray), "queries on the CPU"
        return distance, index

    def _nearest(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor] | tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class SmallBinaryIndex(_KeyedIndex):
    """0/1 rows as the columns of a (F, N) matrix, ranked by squared Euclidean distance.

    Args:
        rows: the stored 0/1 rows (N, F), float32 (or the memory's float dtype).
        query_ones: the number of ones of every query, where the encoder fixes it (a
            one-hot per cell); the search then adds it in with the rows' own counts
            instead of counting each query's. None counts them.
    """

    def __init__(self, rows: Tensor, query_ones: int | None = None) -> None:
        self.query_ones = query_ones
        self.columns = _scaled(rows.T).contiguous()
        self.row_keys = _row_keys(self._offsets(rows), 0)
        self.row_key_array = self.row_keys.numpy() if self.row_keys.is_cpu else None
        self.int8_columns: Tensor | None = None
        if _int8_product_works(rows.device):
            self.int8_columns = _as_int8(rows.T)

    def _offsets(self, rows: Tensor) -> Tensor:
        """|x| of each row (N,), plus |q| where every query has ``query_ones`` ones."""
        ones = rows.sum(dim=1)
        return ones if self.query_ones is None else ones.add_(self.query_ones)

    def __len__(self) -> int:
        return self.columns.shape[1]

    def extend(self, rows: Tensor) -> None:
        """Add stored rows (K, F) at the end in amortised O(len(rows))."""
        start = len(self)
        append_rows(self, "columns", _scaled(rows.T), dim=1)
        append_rows(self, "row_keys", _row_keys(self._offsets(rows), start))
        self.row_key_array = self.row_keys.numpy() if self.row_keys.is_cpu else None
        if self.int8_columns is not None:
            append_rows(self, "int8_columns", _as_int8(rows.T), dim=1)

    def _nearest(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor] | tuple[np.ndarray, np.ndarray]:
        if self.int8_columns is not None and queries.shape[0] >= INT8_BATCH:
            products = torch._int_mm(queries.to(torch.int8), self.int8_columns)  # -2 q.x
            keys = _keys(products, 1 << ROW_BITS, self.row_keys, self.row_key_array)
        else:
            keys = _keys(queries @ self.columns, 1, self.row_keys, self.row_key_array)
        ones = None if self.query_ones is not None else queries
        return _decoded(_smallest(keys, min(k, self.columns.shape[1])), ones)


def in_numpy(tensor: Tensor) -> bool:
    """Whether the keys of a search on this tensor's device are ranked in numpy: on the CPU."""
    return tensor.is_cpu


def _keys(products: Tensor, scale: int, row_keys: Tensor, row_key_array: np.ndarray | None) -> ArrayT:
    """Search keys (B, N) of products with the stored rows: ``products * scale + row_keys``.

    The products and ``scale`` give -2 q.x << ROW_BITS, so that the keys hold each row's
    distance (less the query's own ones where the index does not fix them) above its
    index. On the CPU the keys, their ranking and decoding are numpy arrays: at a
    step's few views torch's few microseconds per call would be most of the search's
    time, and its top-k takes three times numpy's partition's (240 µs against 75 for
    256 views of 128 keys).

    Args:
        products: (B, N) on the memory's device.
        scale: what the products still need multiplying by.
        row_keys: (N,) the rows' parts of the keys (:func:`_row_keys`).
        row_key_array: their numpy view on the CPU (a view costs a microsecond each time).
    """
    if not in_numpy(products):
        return products.to(torch.int64).mul_(scale).add_(row_keys)
    keys = products.numpy().astype(np.int64, copy=False)
    if scale != 1:
        keys *= scale
    keys += row_keys.numpy() if row_key_array is None else row_key_array
    return keys


def _smallest(keys: ArrayT, k: int) -> ArrayT:
    """The k smallest keys of each row (B, N), ascending; a numpy array is partitioned in place."""
    if isinstance(keys, np.ndarray):
        if k < keys.shape[1]:
            keys.partition(k - 1, axis=1)
            keys = keys[:, :k]
        keys.sort(axis=1)
        return keys
    return torch.topk(keys, k, largest=False).values


def _decoded(keys: ArrayT, ones: Tensor | None) -> tuple[ArrayT, ArrayT]:
    """The integer distances and the row indices that search keys hold.

    Args:
        keys: the nearest keys (B, k), as :func:`_smallest` gives them.
        ones: the queries (B, F) where the keys hold distances less their own ones, else None.
    """
    distance, index = keys >> ROW_BITS, keys & ROW_MASK
    if ones is not None and isinstance(distance, np.ndarray):
        distance += ones.numpy().sum(1).astype(np.int64)[:, None]
    elif ones is not None:
        distance += ones.sum(1).long()[:, None]
    return distance, index


def _block_keys(popcounts: Tensor, start: int) -> Tensor:
    """Each row's part of its keys within its block: ``popcount << CHUNK_BITS | row % CHUNK``."""
    rows = torch.arange(start, start + len(popcounts), device=popcounts.device, dtype=torch.int32)
    return (popcounts.to(torch.int32) << CHUNK_BITS).add_(rows & (CHUNK - 1))


def _row_keys(offsets: Tensor, start: int) -> Tensor:
    """Each row's part of its search keys: its distance offset and its index, ``offset << ROW_BITS | row``."""
    rows = torch.arange(start, start + len(offsets), device=offsets.device)
    return (offsets.to(torch.int64) << ROW_BITS).add_(rows)


def _scaled(columns: Tensor) -> Tensor:
    """0/1 columns times -2 << ROW_BITS, so that the product with a query is its part of the keys.

    Exact in float32: every product and partial sum is a multiple of 2^33 by an integer
    below 2^24.
    """
    return columns * float(-2 << ROW_BITS)


def _as_int8(columns: Tensor) -> Tensor:
    """The int8 copy of 0/1 columns, holding -2 x, so that the product with a query gives -2 q.x."""
    return columns.mul(-2).to(torch.int8)


@functools.cache
def _int8_product_works(device: torch.device) -> bool:
    """Whether ``torch._int_mm`` (int8 x int8 -> int32) runs on ``device``: it is not in every build."""
    try:
        ones = torch.ones(1, 8, dtype=torch.int8, device=device)
        return int(torch._int_mm(ones, ones.T.contiguous())[0, 0]) == 8
    except (AttributeError, RuntimeError, NotImplementedError):
        return False


class BinaryIndex(_KeyedIndex):
    """Bit-packed 0/1 rows ranked by Hamming distance (the squared Euclidean distance of 0/1 vectors).

    Args:
        packed: the rows, bit-packed by :func:`pack_bits`, (N, ceil(F / 8)) uint8.
        popcounts: the number of ones of each row, (N,) int32.
    """

    def __init__(self, packed: Tensor, popcounts: Tensor) -> None:
        self.packed = packed
        self.popcounts = popcounts
        self.block_keys = _block_keys(popcounts, 0)

    @classmethod
    def from_features(cls, features: Tensor) -> BinaryIndex:
        """Pack 0/1 feature rows; refuses rows that are not 0/1 or have more than 256 ones."""
        if features.numel() and not bool(((features == 0) | (features == 1)).all()):
            raise ValueError("a BinaryIndex stores 0/1 features only")
        popcounts = features.sum(dim=1).to(torch.int32)
        if len(popcounts) and int(popcounts.max()) > _BF16_EXACT:
            raise ValueError(f"rows with more than {_BF16_EXACT} ones are not exact in bfloat16")
        return cls(pack_bits(features), popcounts)

    def __len__(self) -> int:
        return len(self.packed)

    def extend(self, packed: Tensor, popcounts: Tensor) -> None:
        """Take the stored rows after an append, of which only the last ones are new: O(new rows).

        Args:
            packed: all stored rows, bit-packed, the old ones first and unchanged.
            popcounts: the number of ones of each of them.
        """
        old = len(self.block_keys)
        append_rows(self, "block_keys", _block_keys(popcounts[old:], old))
        self.packed, self.popcounts = packed, popcounts

    @property
    def width(self) -> int:
        """Feature width, padded to a whole byte."""
        return self.packed.shape[1] * 8

    def _nearest(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor] | tuple[np.ndarray, np.ndarray]:
        # Keyed by popcount - 2 dot, the Hamming distance less the query's own ones. Within a
        # block the keys are int32, ``popcount - 2 dot << CHUNK_BITS | row in the block``: a
        # third of int64 keys' cost on blocks of 4096 views, whose conversions are most of it.
        k = min(k, len(self.packed))
        query_bits = torch.nn.functional.pad(queries, (0, self.width - queries.shape[1])).to(torch.bfloat16)
        best, starts = [], []
        for start in range(0, len(self.packed), CHUNK):
            dots = query_bits @ unpack_bits(self.packed[start : start + CHUNK]).T
            keys = dots.to(torch.int32).mul_(-2 << CHUNK_BITS).add_(self.block_keys[start : start + CHUNK])
            best.append(torch.topk(keys, min(k, keys.shape[1]), largest=False).values)
            starts.append(start)
        block = torch.cat(best, dim=1) if len(best) > 1 else best[0]
        kept = torch.tensor([b.shape[1] for b in best], device=block.device)
        first = torch.tensor(starts, device=block.device).repeat_interleave(kept)
        row = (block & (CHUNK - 1)).long().add_(first)
        keys = _keys((block >> CHUNK_BITS).long(), 1 << ROW_BITS, row, None)
        return _decoded(_smallest(keys, k), queries)
