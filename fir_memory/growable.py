"""Tensors that grow by appending rows, in amortised O(1) per row (capacity doubling).

A fear memory that keeps learning while an agent trains appends a few examples at
a time to contents of any size. Concatenating would copy all N stored rows on
every append; a :class:`Growable` keeps a storage with spare capacity along one
axis and writes new rows into it, reallocating (to twice the needed size) only
when it is full, so that n single-row appends cost O(n) copies in all and
``log2(n)`` reallocations.

The filled part is exposed as :attr:`Growable.data`, a view of the storage (no
copy). A backend keeps that view as its registered buffer, so the module's
``state_dict`` (and hence a checkpoint, which saves ``.contiguous().clone()`` of
each tensor) holds the filled rows only, never the spare capacity.

:func:`append_rows` does this for a module's buffer (or any tensor attribute) by name. The buffer stays
the single source of truth: when it is no longer the view the helper handed out
(it was replaced by a write, a checkpoint load, ``.to()``), the next append adopts
the buffer as it is (one O(N) copy on the first reallocation) and goes on from
there. Appends never change rows that were already filled, so a view handed out
earlier keeps showing the same rows.
"""

from __future__ import annotations

from torch import Tensor

from fir_memory.errors import InvalidArgumentError

MIN_CAPACITY = 16
"""Smallest capacity a reallocation makes room for."""


class Growable:
    """A tensor growing along one axis by appends, with capacity doubling.

    Args:
        initial: the rows it starts with; it becomes the storage as it is (no copy),
            with no spare capacity, so the first append reallocates.
        dim: the axis that grows (0 for rows; 1 for the columns of a (D, N) layout).
    """

    def __init__(self, initial: Tensor, *, dim: int = 0) -> None:
        if not 0 <= dim < initial.ndim:
            raise InvalidArgumentError(
                f"dim must be an axis of the {initial.ndim}-d initial tensor, got {dim}"
            )
        self.dim = dim
        self._storage = initial
        self._length = initial.shape[dim]
        self._view = initial
        self.reallocations = 0
        """How many times the storage was reallocated (O(log n) for n appends)."""

    def __len__(self) -> int:
        return self._length

    @property
    def capacity(self) -> int:
        """Rows the storage holds before the next reallocation."""
        return self._storage.shape[self.dim]

    @property
    def data(self) -> Tensor:
        """The filled rows: a view of the storage (the same tensor object until the next append)."""
        return self._view

    def holds(self, tensor: Tensor) -> bool:
        """Whether ``tensor`` is the current :attr:`data` view (so appends may go on in place)."""
        return tensor is self._view

    def append(self, rows: Tensor) -> Tensor:
        """Add ``rows`` at the end of the growing axis, in amortised O(len(rows)).

        Args:
            rows: a tensor shaped like :attr:`data` except along the growing axis.

        Returns:
            The new :attr:`data` view, the old rows followed by ``rows``.
        """
        expected = self._storage.shape[: self.dim] + self._storage.shape[self.dim + 1 :]
        shape = rows.shape[: self.dim] + rows.shape[self.dim + 1 :]
        if rows.ndim != self._storage.ndim or shape != expected:
            raise InvalidArgumentError(
                f"cannot append rows of shape {tuple(rows.shape)} to a tensor of shape "
                f"{tuple(self._view.shape)} along axis {self.dim}"
            )
        added = rows.shape[self.dim]
        needed = self._length + added
        if needed > self.capacity:
            size = list(self._storage.shape)
            size[self.dim] = max(2 * needed, MIN_CAPACITY)
            storage = self._storage.new_empty(size)
            storage.narrow(self.dim, 0, self._length).copy_(self._view)
            self._storage = storage
            self.reallocations += 1
        self._storage.narrow(self.dim, self._length, added).copy_(rows)
        self._length = needed
        self._view = self._storage.narrow(self.dim, 0, needed)
        return self._view


def append_rows(owner: object, name: str, rows: Tensor, *, dim: int = 0) -> Tensor:
    """Append ``rows`` to the tensor attribute ``name`` of ``owner`` in amortised O(len(rows)).

    ``owner`` is typically a module and ``name`` one of its buffers: the buffer is
    replaced by the grown view and stays a registered buffer. Any other object with
    a tensor attribute works too. The :class:`Growable` behind the attribute lives in
    ``owner.__dict__["_growables"]``; if the attribute is not its current view any
    more (it was replaced), it is adopted afresh.

    Args:
        owner: the object (module) that holds the tensor.
        name: the attribute's name.
        rows: the rows to add, shaped like the tensor except along ``dim``.
        dim: the axis that grows.

    Returns:
        The new tensor, also set as ``owner.<name>``.
    """
    stores: dict[str, Growable] = owner.__dict__.setdefault("_growables", {})
    current = getattr(owner, name)
    store = stores.get(name)
    if store is None or store.dim != dim or not store.holds(current):
        store = stores[name] = Growable(current, dim=dim)
    grown = store.append(rows.to(dtype=current.dtype, device=current.device))
    buffers = owner.__dict__.get("_buffers")
    if buffers is not None and name in buffers:  # a module's buffer: what setattr would do, faster
        buffers[name] = grown
    else:
        setattr(owner, name, grown)
    return grown
