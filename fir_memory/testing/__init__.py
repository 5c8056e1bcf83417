"""Testing tools for backend authors: the conformance check and the standard data.

``check_backend(name_or_class)`` runs the whole FearMemory contract on a backend
and raises :class:`ContractError` (an ``AssertionError``) naming the first point
it breaks, so a third-party package's test suite needs one test::

    from fir_memory.testing import check_backend

    def test_the_backend_keeps_the_contract():
        check_backend("centroid")

:mod:`fir_memory.testing.fixtures` holds the pytest fixtures the suites share
(``phobia``: the standard phobia data); it needs pytest, this module does not.
"""

from __future__ import annotations

from fir_memory.testing.contract import CONTRACT_POINTS, ContractError, check_backend
from fir_memory.testing.data import as_vectors, standard_phobia

__all__ = ["CONTRACT_POINTS", "ContractError", "as_vectors", "check_backend", "standard_phobia"]
