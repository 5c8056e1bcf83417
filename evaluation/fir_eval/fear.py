"""A condition's forms of fear, put on a training vector env: the core's one stack."""

from __future__ import annotations

from stable_baselines3.common.vec_env import VecEnv

from fir_eval.config import EvalConfig
from fir_memory.forms import FearForms, wrap
from fir_memory.memory import FearMemory

MAX_EXTRINSIC_REWARD = 1.0
"""The most a MiniGrid episode pays (the goal, reached at once)."""


def fear_wrappers(
    venv: VecEnv, memory: FearMemory | None, forms: FearForms, config: EvalConfig, seed: int
) -> VecEnv:
    """Wrap ``venv`` in a condition's forms, by :func:`fir_memory.forms.wrap` with the run's settings.

    The run's ``fear_scale``, ``fear_mode`` and ``fear_tau`` stand where a reward's spec
    is silent; the Lagrangian updates once per PPO rollout (``n_steps * n_envs``).
    """
    return wrap(
        venv,
        memory,
        forms,
        scale=config.fear_scale,
        mode=config.fear_mode,  # type: ignore[arg-type]
        tau=config.fear_tau,
        gamma=config.gamma,
        update_every=config.n_steps * config.n_envs,
        seed=seed,
    )


def find_wrapper(venv: VecEnv, kind: type) -> object | None:
    """The wrapper of type ``kind`` in a vector env's chain, or None."""
    while venv is not None:
        if isinstance(venv, kind):
            return venv
        venv = getattr(venv, "venv", None)
    return None
