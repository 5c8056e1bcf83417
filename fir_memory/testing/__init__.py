"""Testing tools for backend authors: the conformance check and the standard data.

``check_backend(name_or_class)`` runs the whole FearMemory contract on a backend
and raises :class:`ContractError` (an ``AssertionError``) naming the first point
it breaks, so a third-party package's test suite needs one test::

    from fir_memory.testing import check_backend

    def test_the_backend_keeps_the_contract():
        check_backend("centroid")

or one test per contract point (ids such as ``centroid-fear of a batch``), with the
points it is known to break declared as expected failures (strict xfails)::

    from fir_memory.testing import parametrize_backend_checks

    @parametrize_backend_checks("centroid", configs=[{}, {"temperature": 0.5}])
    def test_the_backend_keeps_the_contract(check):
        check()

(``parametrize_backend_checks`` needs pytest; :func:`backend_checks` gives the same
per-point checks to any runner.)

``check_fear_wrappers()`` checks that the three flavours of fear wrappers
(:mod:`fir_memory.wrappers`) act alike and refuse calls out of order; pass a
flavour of one's own to check it against the others.

:mod:`fir_memory.testing.fixtures` holds the pytest fixtures the suites share
(``phobia``: the standard phobia data); it needs pytest, this module does not.
"""

from __future__ import annotations

from fir_memory.testing.contract import (
    CONTRACT_POINTS,
    BackendCheck,
    ContractError,
    ContractReport,
    PointSkipped,
    UnexpectedPassError,
    backend_checks,
    check_backend,
    parametrize_backend_checks,
)
from fir_memory.testing.data import as_vectors, standard_phobia
from fir_memory.testing.wrappers import WRAPPER_POINTS, WrapperContractError, check_fear_wrappers

__all__ = [
    "CONTRACT_POINTS",
    "BackendCheck",
    "ContractError",
    "ContractReport",
    "PointSkipped",
    "UnexpectedPassError",
    "WRAPPER_POINTS",
    "WrapperContractError",
    "as_vectors",
    "backend_checks",
    "check_backend",
    "check_fear_wrappers",
    "parametrize_backend_checks",
    "standard_phobia",
]
