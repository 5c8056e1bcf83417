"""A condition's forms of fear, put on a training vector env."""

from __future__ import annotations

from stable_baselines3.common.vec_env import VecEnv

from fir_eval.conditions import FearForms
from fir_eval.config import EvalConfig
from fir_memory.memory import FearMemory
from fir_memory.shield import ShieldCost, ShieldRule
from fir_memory.vec_experience import VecFearExperience
from fir_memory.vec_reward import VecFearReward
from fir_memory.vec_shield import VecFearShield
from fir_memory.vec_signal import VecFearSignal

MAX_EXTRINSIC_REWARD = 1.0
"""The most a MiniGrid episode pays (the goal, reached at once)."""


def fear_wrappers(
    venv: VecEnv, memory: FearMemory, forms: FearForms, config: EvalConfig, seed: int
) -> tuple[VecEnv, ShieldRule | None]:
    """Wrap ``venv`` with one fear signal and the forms on top of it.

    Order, bottom up: the signal (one memory call per vector step), the shield,
    experience (above the shield, to see its trials), the reward.

    Returns:
        The wrapped env, and the shield's rule (None without a shield).
    """
    venv = VecFearSignal(venv, memory)
    rule = None
    if forms.shield is not None:
        shield = forms.shield
        rule = ShieldRule(threshold=shield.threshold)
        cost = ShieldCost(cost=shield.cost, schedule=shield.schedule(), trial=shield.trial, end=shield.end)
        venv = VecFearShield(venv, rule=rule, cost=cost, seed=seed)
    if forms.experience is not None:
        venv = VecFearExperience(venv, settings=forms.experience.settings(), seed=seed)
    if forms.reward is not None:
        reward = forms.reward
        venv = VecFearReward(
            venv,
            scale=config.fear_scale if reward.scale is None else reward.scale,
            mode=config.fear_mode if reward.mode is None else reward.mode,  # type: ignore[arg-type]
            tau=config.fear_tau if reward.tau is None else reward.tau,
            gamma=config.gamma,
            death_price=reward.price,
            schedule=reward.schedule(),
        )
    return venv, rule


def find_wrapper(venv: VecEnv, kind: type) -> object | None:
    """The wrapper of type ``kind`` in a vector env's chain, or None."""
    while venv is not None:
        if isinstance(venv, kind):
            return venv
        venv = getattr(venv, "venv", None)
    return None
