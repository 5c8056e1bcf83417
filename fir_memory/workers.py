"""One torch and one BLAS thread per worker process, for vector envs that score fear in each worker.

torch starts as many intra-op threads as the machine has cores, in every process,
and so does numpy's BLAS (which the NTM memory reads through on the CPU).
A ``SubprocVecEnv`` or ``AsyncVectorEnv`` whose sub-environments carry a fear
wrapper (a per-env :class:`fir_memory.wrappers.env.FearReward`) scores fear in each
worker, so 8 workers on an 8-core machine run 64 threads that fight over the
cores, and the training process's own threads with them. The harness runs each
cell with one thread; :func:`single_threaded` does the same for one's own
workers::

    from fir_memory.workers import single_threaded
    venv = make_vec_env(single_threaded(make_env), n_envs=8, vec_env_cls=SubprocVecEnv)
    envs = gymnasium.vector.AsyncVectorEnv([single_threaded(make_env)] * 8)

The batched wrappers (:class:`fir_memory.wrappers.sb3.FearReward`,
:class:`fir_memory.wrappers.vector.FearReward`) score fear in the training
process, once per vector step, and need none of this.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TypeVar

import torch
from threadpoolctl import threadpool_limits

EnvT = TypeVar("EnvT")


def use_one_thread() -> None:
    """Set torch to one intra-op thread in this process (and one inter-op thread where still
    allowed), and the BLAS libraries loaded in it (numpy's) to one thread."""
    torch.set_num_threads(1)
    threadpool_limits(1, user_api="blas")
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # only allowed before any inter-op work has started
        pass


def _make_single_threaded(make_env: Callable[[], EnvT]) -> EnvT:
    use_one_thread()
    return make_env()


def single_threaded(make_env: Callable[[], EnvT]) -> Callable[[], EnvT]:
    """An env factory that first sets torch and BLAS to one thread in the process that calls it.

    Picklable whenever ``make_env`` is (a module-level function or a ``functools.partial``
    of one), so it works with every start method of ``SubprocVecEnv`` and
    ``AsyncVectorEnv``. In the main process (``DummyVecEnv``, ``SyncVectorEnv``) it
    sets the main process to one thread too: use it only for worker processes.

    Args:
        make_env: builds one environment, taking no arguments.

    Returns:
        A factory that calls :func:`use_one_thread`, then ``make_env()``.
    """
    return partial(_make_single_threaded, make_env)
