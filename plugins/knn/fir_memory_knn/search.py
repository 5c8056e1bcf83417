"""Exact k-nearest-neighbour search over stored feature rows, chunked and batched.

Three indexes, all exact:

- :class:`DenseIndex` keeps float32 rows and ranks them by squared Euclidean or
  cosine distance: one matrix product and one top-k per chunk of rows.
- :class:`SmallBinaryIndex` keeps the 0/1 rows of a small memory unpacked, as the
  columns of a (F, N) matrix, for the batches of environment steps: one
  contiguous product and one top-k per chunk (a product with a transposed (N, F)
  matrix costs twice as much at these sizes). Batches of a few views multiply
  float32 columns; from INT8_BATCH views on, int8 columns holding -2 x are
  multiplied in int32 (``torch._int_mm``: seven times float32's speed for 256
  views of 539 features, where the CPU has int8 units; without it, float32).
  Where the encoder fixes the number of ones of a view (MiniGrid's one-hot
  cells: 49), it is added in with the rows' own counts rather than counted
  for each query. Its distances are integers below 2^24, exact in float32
  whatever the order of the product's sums, so they are the other two's; fed to
  the same top-k in the same chunks as DenseIndex's, they break ties as
  DenseIndex does over the same rows.
- :class:`BinaryIndex` keeps 0/1 rows bit-packed (one bit per feature: 1/32 of
  float32) and ranks them by Hamming distance, which for 0/1 vectors equals the
  squared Euclidean distance. Each chunk of rows is unpacked through a 256-entry
  lookup table into bfloat16 and multiplied with the queries; bfloat16 holds every
  integer up to 256 exactly and the product accumulates in float32, so the dot
  products, and hence the distances, are exact while the product runs on the
  CPU's bfloat16 units (several times the float32 rate where AMX or AVX512-BF16
  exist). Rows with more than 256 ones would not be exact in bfloat16 and are
  refused; MiniGrid's one-hot views have 49 (147 with all channels).

Chunks of 4096 rows keep the unpacked block in cache. Ties at the k-th distance
are broken in a deterministic but unspecified order (torch.topk's within a chunk,
chunk order across chunks).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import torch
from torch import Tensor

from fir_memory.backend import append_rows

CHUNK = 4096
"""Stored rows per block of the search."""
INT8_BATCH = 32
"""Batches of at least this many queries search a SmallBinaryIndex through its int8 columns."""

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
    return _merge(best, min(k, rows), largest=False)


def _merge(best: list[tuple[Tensor, Tensor]], k: int, largest: bool) -> tuple[Tensor, Tensor]:
    if len(best) == 1:
        return best[0]
    values = torch.cat([v for v, _ in best], dim=1)
    index = torch.cat([i for _, i in best], dim=1)
    values, order = torch.topk(values, k, dim=1, largest=largest)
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


class SmallBinaryIndex:
    """0/1 rows as the columns of a (F, N) matrix, ranked by squared Euclidean distance.

    Args:
        rows: the stored 0/1 rows (N, F), float32 (or the memory's float dtype).
        query_ones: the number of ones of every query, where the encoder fixes it (a
            one-hot per cell); the search then adds it in with the rows' own counts
            instead of counting each query's. None counts them.
    """

    def __init__(self, rows: Tensor, query_ones: int | None = None) -> None:
        self.query_ones = query_ones
        self.columns = rows.T.contiguous()
        self.offsets = self._offsets(rows)
        self.int8_columns: Tensor | None = None
        if _int8_product_works(rows.device):
            self.int8_columns, self.int_offsets = _as_int8(self.columns, self.offsets)

    def _offsets(self, rows: Tensor) -> Tensor:
        """|x| of each row (N,), plus |q| where every query has ``query_ones`` ones."""
        ones = rows.sum(dim=1)
        return ones if self.query_ones is None else ones.add_(self.query_ones)

    def __len__(self) -> int:
        return self.columns.shape[1]

    def extend(self, rows: Tensor) -> None:
        """Add stored rows (K, F) at the end in amortised O(len(rows))."""
        append_rows(self, "columns", rows.T, dim=1)
        offsets = self._offsets(rows)
        append_rows(self, "offsets", offsets)
        if self.int8_columns is not None:
            columns, int_offsets = _as_int8(rows.T, offsets)
            append_rows(self, "int8_columns", columns, dim=1)
            append_rows(self, "int_offsets", int_offsets)

    def search(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor]:
        """Distances and indices (B, k) of the k nearest rows of each 0/1 query (B, F), nearest first."""
        # |q - x|^2 = |q| + |x| - 2 q.x for 0/1 vectors, every term an exact integer; ranked in
        # the blocks DenseIndex ranks in, so that ties fall alike.
        if self.int8_columns is not None and len(queries) >= INT8_BATCH:
            return self._search_int8(queries, k)
        counted = None if self.query_ones is not None else queries.sum(dim=1, keepdim=True)

        def distance(start: int, end: int) -> Tensor:
            products = torch.addmm(self.offsets[start:end], queries, self.columns[:, start:end], alpha=-2.0)
            return products if counted is None else products.add_(counted)

        return _nearest_in_blocks(distance, len(self), k)

    def _search_int8(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor]:
        # Without a fixed |q|, ranked by |x| - 2 q.x, each query's distances less its own |q|:
        # the same comparisons between exact integers, so the same top-k, ties included.
        assert self.int8_columns is not None
        query_bits = queries.to(torch.int8)

        def distance(start: int, end: int) -> Tensor:
            products = torch._int_mm(query_bits, self.int8_columns[:, start:end])
            return products.add_(self.int_offsets[start:end])

        values, index = _nearest_in_blocks(distance, len(self), k)
        distances = values.to(queries.dtype)
        if self.query_ones is None:
            distances.add_(queries.sum(dim=1, keepdim=True))
        return distances, index


def _as_int8(columns: Tensor, offsets: Tensor) -> tuple[Tensor, Tensor]:
    """The int8 copy of 0/1 columns (-2 x, so that the product gives -2 q.x) and int32 offsets."""
    return columns.mul(-2).to(torch.int8), offsets.to(torch.int32)


@functools.cache
def _int8_product_works(device: torch.device) -> bool:
    """Whether ``torch._int_mm`` (int8 x int8 -> int32) runs on ``device``: it is not in every build."""
    try:
        ones = torch.ones(1, 8, dtype=torch.int8, device=device)
        return int(torch._int_mm(ones, ones.T.contiguous())[0, 0]) == 8
    except (AttributeError, RuntimeError, NotImplementedError):
        return False


class BinaryIndex:
    """Bit-packed 0/1 rows ranked by Hamming distance (the squared Euclidean distance of 0/1 vectors).

    Args:
        packed: the rows, bit-packed by :func:`pack_bits`, (N, ceil(F / 8)) uint8.
        popcounts: the number of ones of each row, (N,) int32.
    """

    def __init__(self, packed: Tensor, popcounts: Tensor) -> None:
        self.packed = packed
        self.popcounts = popcounts
        self.uniform = bool(len(popcounts) == 0 or (popcounts == popcounts[0]).all())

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
        old = len(self.popcounts)
        new = popcounts[old:]
        if len(new):
            first = popcounts[0]
            self.uniform = self.uniform and bool((new == first).all())
        self.packed, self.popcounts = packed, popcounts

    @property
    def width(self) -> int:
        """Feature width, padded to a whole byte."""
        return self.packed.shape[1] * 8

    def search(self, queries: Tensor, k: int) -> tuple[Tensor, Tensor]:
        """Hamming distances and indices (B, k) of the k nearest rows of each 0/1 query, nearest first."""
        k = min(k, len(self.packed))
        query_bits = torch.nn.functional.pad(queries, (0, self.width - queries.shape[1]))
        query_ones = query_bits.sum(dim=1, keepdim=True)
        query_bits = query_bits.to(torch.bfloat16)
        best = []
        for start in range(0, len(self.packed), CHUNK):
            block = unpack_bits(self.packed[start : start + CHUNK])
            dots = query_bits @ block.T
            if self.uniform:  # equal popcounts: the largest dot product is the nearest
                values, index = torch.topk(dots, min(k, len(block)), dim=1)
                values = values.float()
            else:  # rank by popcount - 2 dot, the Hamming distance less the query's own ones
                score = self.popcounts[start : start + CHUNK].float() - 2.0 * dots.float()
                values, index = torch.topk(score, min(k, len(block)), dim=1, largest=False)
            best.append((values, index + start))
        values, index = _merge(best, k, largest=self.uniform)
        if self.uniform:
            distance = query_ones + self.popcounts[index].float() - 2.0 * values
        else:
            distance = query_ones + values
        return distance, index
